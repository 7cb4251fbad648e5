"""DexGraspNet (PKU-EPIC/DexGraspNet; data CC BY-NC 4.0): read and write.

Layout:

    dataset/<code>.npy                  an object array of dicts {'qpos': {...}, 'scale': s}
    meshdata/<code>/coacd/decomposed.obj   the object, normalised, one ``o`` group per convex piece

``qpos``: ``WRJTx/y/z`` the palm's position (m) and ``WRJRx/y/z`` its static-axes xyz Euler
angles, in the frame of the object scaled by ``scale``; the 22 joints ``robot0:FFJ3 .. THJ0``
in this harness's names and signs. The hand (``shadow_hand_wrist_free.xml``) is rooted at the
palm and has no wrist joints.

Stage: ``qpos``, the optimised grasp (``qpos_st``, where unvalidated outputs have it, is the
optimiser's starting pose, not a pre-grasp). Writing folds the wrist angles into the palm pose.
"""

from __future__ import annotations

from pathlib import Path
from typing import Iterator

import numpy as np
import trimesh

from harness.formats import conventions as cv
from harness.formats.source import FormatError, SourceRow, failed, load_npy

PATTERN = "*.npy"
STAGES = ("grasp",)
MESH = Path("coacd") / "decomposed.obj"


def mesh_root(src: Path, meshes: Path | None) -> Path:
    """``--meshes``, else the ``meshdata`` folder beside the dataset folder."""
    return meshes if meshes is not None else src.parent.parent / "meshdata"


def read(path: Path, meshes: Path | None, stage: str, skipped: dict[str, int] | None = None) -> Iterator[SourceRow]:
    """The rows of one ``dataset/<code>.npy``; the object is ``<meshes>/<code>/coacd/decomposed.obj``."""
    records = load_npy(path)
    if isinstance(records, dict):
        records = [records]
    if not (isinstance(records, list) or (isinstance(records, np.ndarray) and records.ndim == 1)):
        raise FormatError(f"{str(path)!r} holds a {type(records).__name__}, not DexGraspNet's array of dicts")
    obj = str(mesh_root(path, meshes) / path.stem / MESH)
    for i, rec in enumerate(records):
        try:
            q = rec["qpos"]
            scale = float(rec["scale"])
            t = [float(q[f"WRJT{a}"]) for a in "xyz"]
            R = cv.euler_sxyz_to_matrix(*(float(q[f"WRJR{a}"]) for a in "xyz"))
            joints = np.zeros(len(cv.CANONICAL_JOINTS))
            for k, name in enumerate(cv.CANONICAL_JOINTS):
                if name in cv.FINGER_JOINTS:
                    joints[k] = float(q[name])
            yield SourceRow(str(path), i, obj, scale, cv.root_from_palm(cv.pose_T(t, R)), joints)
        except (KeyError, TypeError, ValueError, IndexError) as e:
            yield failed(path, i, e, obj)


def _record(g: np.ndarray, scale: float) -> dict:
    T_root, q = cv.grasp_pose(g)
    T_palm, q = cv.fold_wrist(T_root, q)
    rx, ry, rz = cv.matrix_to_euler_sxyz(T_palm[:3, :3])
    qpos = {"WRJTx": float(T_palm[0, 3]), "WRJTy": float(T_palm[1, 3]), "WRJTz": float(T_palm[2, 3]),
            "WRJRx": float(rx), "WRJRy": float(ry), "WRJRz": float(rz)}
    for name, v in zip(cv.CANONICAL_JOINTS, q):
        if name in cv.FINGER_JOINTS:
            qpos[name] = float(v)
    return {"qpos": qpos, "scale": float(scale)}


def write_object(pieces: list[trimesh.Trimesh], out: Path) -> Path:
    """``meshdata/<code>/coacd/decomposed.obj``: one ``o`` group per convex piece."""
    path = out / MESH
    path.parent.mkdir(parents=True, exist_ok=True)
    lines, base = [], 1
    for k, m in enumerate(pieces):
        lines.append(f"o convex_{k}")
        lines += [f"v {float(x)!r} {float(y)!r} {float(z)!r}" for x, y, z in np.asarray(m.vertices, float)]
        lines += [f"f {a + base} {b + base} {c + base}" for a, b, c in np.asarray(m.faces)]
        base += len(m.vertices)
    path.write_text("\n".join(lines) + "\n")
    return path


def write(groups: dict[str, tuple[list[trimesh.Trimesh], list[tuple[np.ndarray, float]]]], out: Path) -> list[Path]:
    """For each object code: its pieces (at the scale-1 frame of the grasps' ``scale``) and its
    (grasp vector, scale) rows -> ``out/dataset/<code>.npy`` and ``out/meshdata/<code>/...``."""
    written = []
    for code, (pieces, rows) in groups.items():
        write_object(pieces, out / "meshdata" / code)
        path = out / "dataset" / f"{code}.npy"
        path.parent.mkdir(parents=True, exist_ok=True)
        np.save(path, np.array([_record(g, s) for g, s in rows], dtype=object), allow_pickle=True)
        written.append(path)
    return written
