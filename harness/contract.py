"""The public contract between the harness, its users and ``policies``.

Grasp file (``.npz``)
    ``qpos``    (N, 9 + J) float: the hand root pose in the object frame as
                translation (3, metres) and rot6d (6, the first two columns of R),
                then the J joint angles in the hand's ``joint_names`` order.
    ``object``  (N,) str: a built-in object name or a path to an OBJ/STL/PLY mesh.
    ``hand``    optional str: ``shadow`` (J = 24) or ``panda-gripper`` (J = 2).
    ``object_scale`` optional (N,) or scalar float: scale applied to mesh objects.
    ``clamped_rad`` optional (N,) float: how far ``harness grasp-import`` moved the row's
                joints onto their limits (the largest single move); carried into the rows.
    ``import_error`` optional (N,) str: why a source row could not be converted ('' when it
                was); such a row is ``invalid`` with this error.
    ``source_file``, ``source_index``, ``source_format``, ``stage``: where an imported row came
                from (``harness.formats``); grasp-eval ignores them.

TensorDict keys (``harness.envs``; batch dims first; a policy reads these and writes ``action``)
    GraspEnv          reads  cloud (N, 6) float32 [points | normals], object_id, episode, hand,
                             object (the object's name or mesh path)
                      writes action (9 + J,) float64, the grasp vector above
    FrankaClutterEnv  reads  cloud (4096, 3) float32, q (7,), q_goal (7,), goal_pose (7,)
                             [position | quaternion w x y z], history (H, 7), step (1,) int64,
                             scene_id, problem_id
                      writes action (7,) float64, the next joint target, inside the limits
    NavEnv            reads  cloud (32768, 3) float32, position (2,), target (2,), history (H, 2),
                             step (1,) int64, scene_id, problem_id
                      writes action (2,) float64, the next waypoint, at most 0.08 m away

Results directory
    ``grasps.jsonl``  one row per grasp, keyed by ``index``; rows are appended as
                      they finish and rewritten in index order when a run completes.
    ``summary.json``  derived only from the rows.
    ``run.json``      what produced the rows (input hash, hand, protocol); a rerun
                      into the same directory resumes only when it matches.
    ``.lock``         locked while a run writes the directory (it names the writer's
                      pid); a second writer is refused.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from harness.errors import HarnessError
from harness.sim.hands import HandSpec
from harness.sim.transforms import rot6d_error

GRASP_OBS_KEYS = ("cloud", "object_id", "episode", "hand", "object")
ARM_OBS_KEYS = ("cloud", "q", "q_goal", "goal_pose", "history", "step")
NAV_OBS_KEYS = ("cloud", "position", "target", "history", "step")
ROT6D_TOL = 1e-3
LIMIT_TOL = 1e-6


class InputError(HarnessError):
    """An input that cannot be used at all (the CLI exits with code 2)."""


@dataclass
class GraspFile:
    qpos: list[np.ndarray]
    objects: list[str]
    scales: list[float]
    hand: str | None
    clamped_rad: list[float] | None = None
    import_errors: list[str] | None = None


def load_grasp_file(path: str | Path) -> GraspFile:
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
    except Exception as e:  # noqa: BLE001 - any unreadable file (or member) is the same user error
        raise InputError(f"cannot read grasp file {str(path)!r}: {e}") from None
    for key in ("qpos", "object"):
        if key not in arrays:
            raise InputError(f"grasp file {str(path)!r} has no {key!r} array (keys: {sorted(arrays)})")
    qpos, objects = arrays["qpos"], arrays["object"]
    if qpos.ndim != 2:
        raise InputError(f"grasp file {str(path)!r}: qpos must be 2-D (N, D), got shape {qpos.shape}")
    if not np.issubdtype(qpos.dtype, np.number):
        raise InputError(f"grasp file {str(path)!r}: qpos must be numeric, got {qpos.dtype}")
    objects = np.atleast_1d(objects)
    if objects.shape != (len(qpos),):
        raise InputError(
            f"grasp file {str(path)!r}: object has shape {objects.shape}, expected ({len(qpos)},)"
        )
    hand = str(arrays["hand"]) if "hand" in arrays else None
    scales = arrays.get("object_scale", np.ones(len(qpos)))
    try:
        scales = np.broadcast_to(scales, (len(qpos),)).astype(float)
    except (ValueError, TypeError):
        raise InputError(f"grasp file {str(path)!r}: object_scale of shape {np.shape(scales)} "
                         f"does not fit {len(qpos)} rows") from None
    optional = {}
    for key, kind in (("clamped_rad", float), ("import_error", str)):
        if key in arrays:
            v = np.atleast_1d(arrays[key])
            if v.shape != (len(qpos),):
                raise InputError(f"grasp file {str(path)!r}: {key} has shape {v.shape}, expected ({len(qpos)},)")
            try:
                optional[key] = [kind(x) for x in v]
            except (ValueError, TypeError):
                raise InputError(f"grasp file {str(path)!r}: {key} must hold {kind.__name__} values") from None
    return GraspFile(
        qpos=[np.asarray(r, float) for r in qpos], objects=[str(o) for o in objects],
        scales=[float(s) for s in scales], hand=hand, clamped_rad=optional.get("clamped_rad"),
        import_errors=optional.get("import_error"),
    )


def validate_grasp(hand: HandSpec, q: np.ndarray) -> str | None:
    """Return why ``q`` is not a valid grasp vector for ``hand``, or None."""
    if q.shape != (hand.dim,):
        return f"qpos has width {q.shape[0]}, expected {hand.dim} for hand {hand.name} (3 + 6 + {hand.n_joints})"
    if not np.isfinite(q).all():
        bad = np.flatnonzero(~np.isfinite(q))
        return f"qpos has non-finite values (NaN or inf) at columns {bad.tolist()}"
    err = rot6d_error(q[3:9])
    if err > ROT6D_TOL:
        return f"rot6d is not orthonormal (error {err:.3g} > {ROT6D_TOL}): columns 3:9 must be two orthonormal vectors"
    lim = hand.joint_limits
    joints = q[9:]
    out = np.flatnonzero((joints < lim[:, 0] - LIMIT_TOL) | (joints > lim[:, 1] + LIMIT_TOL))
    if len(out):
        k = int(out[0])
        return (f"joint {hand.joint_names[k]} = {joints[k]:.6g} is outside its limits "
                f"[{lim[k, 0]:.6g}, {lim[k, 1]:.6g}]" + (f" (and {len(out) - 1} more)" if len(out) > 1 else ""))
    return None


def sigma_level(joints: np.ndarray, mean: np.ndarray, std: np.ndarray) -> float:
    """max_j |q_j - mu_j| / sigma_j: the grasp lies within k sigma iff this is <= k."""
    dev = np.abs(joints - mean)
    with np.errstate(divide="ignore", invalid="ignore"):
        z = np.where(std > 0, dev / np.where(std > 0, std, 1), np.where(dev > 1e-9, np.inf, 0.0))
    return float(z.max())
