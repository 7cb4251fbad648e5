"""The MuJoCo warnings that mean a simulation has blown up."""

from __future__ import annotations

import mujoco

BAD_STATE_WARNINGS = tuple(int(w) for w in (mujoco.mjtWarning.mjWARN_BADQACC,
                                            mujoco.mjtWarning.mjWARN_BADQPOS,
                                            mujoco.mjtWarning.mjWARN_BADQVEL))


def bad_state_warning(data: mujoco.MjData) -> str | None:
    """The name of the first bad-state warning MuJoCo has raised in ``data``, or None."""
    counts = data.warning.number
    for w in BAD_STATE_WARNINGS:
        if counts[w]:
            return mujoco.mjtWarning(w).name
    return None
