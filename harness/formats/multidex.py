"""MultiDex (GenDexGrasp's Shadow Hand data) and SceneDiffuser's "UR" copy of it: read only.

    multidex      ``torch.save`` of {'info': ..., 'metadata': [(qpos33, object_name, robot_name), ...]},
                  the hand already in the object frame; rows of other robots are skipped
    multidex-ur   SceneDiffuser's ``shadowhand_downsample.pt`` / ``shadowhand.pt``:
                  {'info': ..., 'metadata': [(qpos33, object_rot_mat (3, 3), object_name), ...]}.
                  SceneDiffuser rotates the object's cloud by M = object_rot_mat and takes the
                  hand's rotation as the identity, so in the object's own frame the hand is at
                  R = M^T, t = M^T t_stored (DexGrasp-Anything's README states the same).

qpos33 = [t (3) | rot6d (6) | 24 joints ``rh_WRJ2 WRJ1 FFJ4..1 MFJ4..1 RFJ4..1 LFJ5..1 THJ5..1``],
the pose of the forearm of sr_grasp_description's ``shadowhand.urdf`` (its WRJ2 sits at
(0, -0.010, 0.213) in the forearm). The rot6d's columns need not be unit or orthogonal: it goes
through SceneDiffuser's own symmetric orthonormalisation, not Gram-Schmidt.

Objects: ``object_name`` 'contactdb+apple' is the mesh ``<--meshes>/contactdb/apple/apple.stl``,
in metres. There is one stage, the grasp.
"""

from __future__ import annotations

from pathlib import Path
from typing import Iterator

import numpy as np

from harness.formats import conventions as cv
from harness.formats.source import FormatError, SourceRow, as_array, failed, load_torch

PATTERN = "*.pt"
STAGES = ("grasp",)
ROBOT = "shadowhand"
NEEDS_MESHES = "MultiDex names objects, not files: give --meshes DIR, the folder holding contactdb/ and ycb/"
JOINTS = cv.rh_names("FF MF RF LF TH", wrist=True)


def mesh_path(meshes: Path, name: str) -> str:
    if "+" not in name:
        raise ValueError(f"object name {name!r} is not of the form 'dataset+object' (e.g. 'contactdb+apple')")
    dataset, obj = name.split("+", 1)
    return str(meshes / dataset / obj / f"{obj}.stl")


def _metadata(path: Path) -> list:
    data = load_torch(path)
    meta = data.get("metadata") if isinstance(data, dict) else None
    if not isinstance(meta, (list, tuple)):
        held = f"keys {[str(k) for k in list(data)[:8]]}" if isinstance(data, dict) else f"a {type(data).__name__}"
        raise FormatError(f"{str(path)!r} has no 'metadata' list (it holds {held})")
    return list(meta)


def _row(path: Path, i: int, qpos, obj: str, M: np.ndarray | None) -> SourceRow:
    q = as_array(qpos, (33,), "qpos")
    if M is None:
        R = cv.scenediffuser_rot6d_to_matrix(q[3:9])
        t = q[:3]
    else:  # the hand's rotation is the identity in the frame of the object rotated by M
        if np.abs(M.T @ M - np.eye(3)).max() > 1e-3 or np.linalg.det(M) < 0:
            raise ValueError(f"object_rot_mat is not a rotation (det {np.linalg.det(M):.3g})")
        U, _, Vt = np.linalg.svd(M)
        Mt = (U @ Vt).T  # float32 storage: the nearest rotation
        R, t = Mt, Mt @ q[:3]
    T_root = cv.root_from_forearm(cv.pose_T(t, R))
    return SourceRow(str(path), i, obj, 1.0, T_root, cv.joints_from_rh(JOINTS, q[9:]))


def read(path: Path, meshes: Path | None, stage: str, skipped: dict[str, int] | None = None,
         rotated: bool = False) -> Iterator[SourceRow]:
    """GenDexGrasp's file (``rotated``: SceneDiffuser's); other robots' rows are counted in ``skipped``."""
    for i, entry in enumerate(_metadata(path)):
        obj = ""
        try:
            if not isinstance(entry, (list, tuple)) or len(entry) != 3:
                raise ValueError("metadata entry is not a tuple of 3 items")
            if rotated:
                qpos, M, name = entry
                M = as_array(M, (3, 3), "object_rot_mat")
            else:
                qpos, name, robot = entry
                M = None
                if str(robot) != ROBOT:
                    if skipped is not None:
                        skipped[f"rows of robot {robot}"] = skipped.get(f"rows of robot {robot}", 0) + 1
                    continue
            obj = mesh_path(meshes, str(name))
            yield _row(path, i, qpos, obj, M)
        except (KeyError, TypeError, ValueError, IndexError) as e:
            yield failed(path, i, e, obj, 1.0)


def read_ur(path: Path, meshes: Path | None, stage: str, skipped: dict[str, int] | None = None) -> Iterator[SourceRow]:
    """SceneDiffuser's rotated file (see the module)."""
    return read(path, meshes, stage, skipped, rotated=True)
