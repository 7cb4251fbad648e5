"""The joint-limit policy of imported grasps.

Optimisers that penalise joint limits softly leave joints past them: DexGraspNet's ``E_joints``
term lets its public sample exceed the Shadow Hand's limits by up to 0.25 rad (90th percentile
0.09 rad). Its own validator, IsaacGym, sets those values as joint states and targets, and PhysX's
limit constraint pushes the joints back onto their limits, so the grasps it accepted were
tested clamped. With [lo_j, hi_j] joint j's range and ``tolerance_rad`` the policy:

    lo_j <= q_j <= hi_j                 kept (as is a joint within grasp-eval's own 1e-6 rad)
    outside by at most tolerance_rad    clamped onto the range; the row records
                                        clamped_rad = max_j |clamped q_j - q_j|
    outside by more                     the row keeps its values, so grasp-eval reports it
                                        invalid with the joint named

``DEFAULT_TOLERANCE_RAD`` (0.3) covers every violation of DexGraspNet's sample, so its rows are
tested as its own validator tested them; values farther out are more likely a wrong convention
than an optimiser's slack (a sign-flipped rh_THJ1 lands up to 1.57 rad outside THJ0's range).
"""

from __future__ import annotations

import numpy as np

from harness.contract import LIMIT_TOL

DEFAULT_TOLERANCE_RAD = 0.3


def apply_limits(q: np.ndarray, limits: np.ndarray, names: tuple[str, ...],
                 tolerance_rad: float) -> tuple[np.ndarray, float, str | None]:
    """(joints, clamped_rad, problem): ``q`` clamped where it lies within ``tolerance_rad`` of
    ``limits`` (J, 2), how far it moved, and, where a joint lies farther out, ``q`` unchanged
    with the first such joint named."""
    q = np.asarray(q, float)
    lo, hi = limits[:, 0], limits[:, 1]
    excess = np.maximum(lo - q, q - hi)
    far = np.flatnonzero(excess > max(tolerance_rad, LIMIT_TOL))
    if len(far):
        k = int(far[0])
        more = f" (and {len(far) - 1} more)" if len(far) > 1 else ""
        return q, 0.0, (f"joint {names[k]} = {q[k]:.4g} is {excess[k]:.3g} rad outside its limits "
                        f"[{lo[k]:.4g}, {hi[k]:.4g}], beyond --limit-tolerance {tolerance_rad:g}{more}")
    out = np.where(excess > LIMIT_TOL, np.clip(q, lo, hi), q)
    return out, float(np.max(np.abs(out - q), initial=0.0)), None
