"""BODex (JYChen18/BODex; NVIDIA licence for the cuRobo parts, CC BY-NC 4.0 otherwise): read only.

Layout: one ``.npy`` per object holding a dict, written by cuRobo's save helper:

    robot_pose    (1, B, 3, 29): for each of B seeds the pregrasp, grasp and squeeze, each the
                  pose of ``rh_palm`` (x y z qw qx qy qz) and 22 joints in the order
                  ``rh_THJ5..1 FFJ4..1 MFJ4..1 RFJ4..1 LFJ5..1`` (``joint_names`` where given)
    world_cfg     [{'mesh': {key: {'file_path', 'scale', 'pose' (x y z qw qx qy qz), ...}}}]
                  (older files also carry ``obj_path``, ``obj_scale``, ``obj_pose``)

The root is the palm (DexGraspBench's converter subtracts R (0, 0, 0.034) to reach the wrist,
as this reader does), the joints are in ``rh_`` signs, and the squeeze repeats the grasp's pose.
Objects: ``file_path`` is ``<object>/mesh/<name>.obj``; where ``<object>/urdf/meshes`` holds
convex pieces (MeshProcess's layout, DexGraspBench's too) those are used, else the mesh itself.
``--meshes DIR`` re-roots ``<object>`` at ``DIR/<its last name>``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Iterator

import numpy as np

from harness.formats import conventions as cv
from harness.formats.source import FormatError, SourceRow, as_array, failed, joint_names, load_npy
from harness.sim.meshes import is_pieces_dir
from harness.sim.transforms import inv_T

PATTERN = "**/*.npy"
STAGES = ("grasp", "pregrasp", "squeeze")
STAGE_INDEX = {"pregrasp": 0, "grasp": 1, "squeeze": 2}
JOINTS = cv.rh_names("TH FF MF RF LF")


def _object(rec: dict, meshes: Path | None) -> tuple[str, float, np.ndarray]:
    """The object's mesh (its pieces where they exist), scale and pose (7,)."""
    if "world_cfg" in rec:
        cfg = rec["world_cfg"]
        cfg = cfg[0] if isinstance(cfg, (list, tuple, np.ndarray)) and len(cfg) else cfg
        if not isinstance(cfg, dict) or not isinstance(cfg.get("mesh"), dict) or not cfg["mesh"]:
            raise ValueError("world_cfg names no mesh")
        entry = next(iter(cfg["mesh"].values()))
        file_path, scale, pose = entry["file_path"], entry["scale"], entry.get("pose", [0, 0, 0, 1, 0, 0, 0])
    else:
        file_path, scale, pose = rec["obj_path"], rec["obj_scale"], rec.get("obj_pose", [0, 0, 0, 1, 0, 0, 0])
    s = as_array(scale, None, "object scale").reshape(-1)
    if len(s) == 0 or not np.allclose(s, s[0]):
        raise ValueError(f"object scale {s.tolist()} is not uniform")
    mesh = Path(str(file_path))
    folder = mesh.parent.parent
    if meshes is not None:
        folder = meshes / folder.name
        mesh = folder / mesh.parent.name / mesh.name
    pieces = folder / "urdf" / "meshes"
    obj = str(pieces) if is_pieces_dir(pieces) else str(mesh)
    return obj, float(s[0]), as_array(pose, (7,), "object pose").reshape(7)


def read(path: Path, meshes: Path | None, stage: str, skipped: dict[str, int] | None = None) -> Iterator[SourceRow]:
    """One row per seed of a BODex file, at ``stage``, in its object's frame."""
    rec = load_npy(path)
    if not isinstance(rec, dict) or "robot_pose" not in rec:
        raise FormatError(f"{str(path)!r} is not a BODex grasp file (no 'robot_pose')")
    try:
        obj, scale, pose = _object(rec, meshes)
        names = joint_names(rec.get("joint_names"), JOINTS)
        poses = as_array(rec["robot_pose"], None, "robot_pose")
        if poses.ndim < 3 or poses.shape[-2:] != (3, 7 + len(names)):
            raise ValueError(f"robot_pose has shape {poses.shape}, expected (1, B, 3, {7 + len(names)})")
        poses = poses.reshape(-1, 3, 7 + len(names))  # (B, stages, 7 + J)
        T_obj_world = inv_T(cv.pose_T(pose[:3], cv.quat_wxyz_to_matrix(pose[3:])))
    except (KeyError, TypeError, ValueError, IndexError, AttributeError) as e:
        msg = f"missing key {e}" if isinstance(e, KeyError) else f"{type(e).__name__}: {e}"
        raise FormatError(f"{str(path)!r}: {msg}") from None
    for i, p in enumerate(poses[:, STAGE_INDEX[stage]]):
        try:
            T_palm = T_obj_world @ cv.pose_T(p[:3], cv.quat_wxyz_to_matrix(p[3:7]))
            yield SourceRow(str(path), i, obj, scale, cv.root_from_palm(T_palm), cv.joints_from_rh(names, p[7:]))
        except (TypeError, ValueError) as e:
            yield failed(path, i, e, obj, scale)
