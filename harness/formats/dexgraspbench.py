"""DexGraspBench (JYChen18/DexGraspBench): read and write.

Layout: one ``.npy`` per grasp holding a dict, e.g. ``graspdata/<code>/scale006_pose000/0.npy``:

    obj_pose        (7,) the object's pose, x y z qw qx qy qz
    obj_scale       the scale of its pieces
    obj_path        the object's folder: its pieces are ``obj_path/urdf/meshes/convex_piece_*.obj``
    pregrasp_qpos, grasp_qpos, squeeze_qpos
                    (29,) each: the hand root's pose x y z qw qx qy qz, then 22 joints
                    ``rh_FFJ4..1 MFJ4..1 RFJ4..1 LFJ5..1 THJ5..1`` (``joint_names`` where given)

The root is Menagerie's ``rh_wrist`` frame (the palm at (0, 0, 0.034) in it), this harness's root
up to the ``rh_`` joint signs; the hand has no wrist joints. A relative ``obj_path`` is relative
to DexGraspBench's folder, so without ``--meshes`` it is read relative to the current directory
(run the import from that folder); with ``--meshes DIR`` it is ``DIR/<its last name>``.

Stage: ``grasp`` by default, the pose this harness's presets build their own pre-grasp and
squeeze from; ``--stage pregrasp`` or ``squeeze`` imports those instead. Writing gives the
stages of the ``dexgraspbench`` preset: the pre-grasp and squeeze joints 0.9 and 1.1 x the
grasp's (toward the flat hand), within the limits, at the grasp's root pose.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Iterator

import numpy as np
import trimesh

from harness.formats import conventions as cv
from harness.formats.source import SourceRow, as_array, failed, joint_names, load_npy
from harness.sim.transforms import inv_T

PATTERN = "**/*.npy"
STAGES = ("grasp", "pregrasp", "squeeze")
JOINTS = cv.rh_names("FF MF RF LF TH")
PIECES = Path("urdf") / "meshes"


def object_dir(obj_path: str, meshes: Path | None) -> Path:
    p = Path(obj_path)
    return meshes / p.name if meshes is not None else p


def read(path: Path, meshes: Path | None, stage: str, skipped: dict[str, int] | None = None) -> Iterator[SourceRow]:
    """The one grasp of a DexGraspBench file, at ``stage``, in its object's frame."""
    rec = load_npy(path)
    obj = ""
    try:
        if not isinstance(rec, dict):
            raise ValueError(f"holds a {type(rec).__name__}, not DexGraspBench's dict")
        obj = str(object_dir(str(rec["obj_path"]), meshes) / PIECES)
        s = as_array(rec["obj_scale"], None, "obj_scale").reshape(-1)
        if len(s) == 0 or not np.allclose(s, s[0]):
            raise ValueError(f"obj_scale {s.tolist()} is not one uniform scale")
        scale = float(s[0])
        names = joint_names(rec.get("joint_names"), JOINTS)
        hand = as_array(rec[f"{stage}_qpos"], (7 + len(names),), f"{stage}_qpos")
        pose = as_array(rec["obj_pose"], (7,), "obj_pose")
        T_world_obj = cv.pose_T(pose[:3], cv.quat_wxyz_to_matrix(pose[3:]))
        T_world_root = cv.pose_T(hand[:3], cv.quat_wxyz_to_matrix(hand[3:7]))
        yield SourceRow(str(path), 0, obj, scale, inv_T(T_world_obj) @ T_world_root, cv.joints_from_rh(names, hand[7:]))
    except (KeyError, TypeError, ValueError, IndexError) as e:
        yield failed(path, 0, e, obj)


def stages(g: np.ndarray, limits: np.ndarray, flat: np.ndarray) -> dict[str, np.ndarray]:
    """The three stages of a grasp vector, as 29-vectors (wrist angles folded into the root)."""
    T_root, q = cv.grasp_pose(g)
    T_palm, q = cv.fold_wrist(T_root, q)
    T = T_palm @ inv_T(cv.root_to_palm())
    pose = np.concatenate([T[:3, 3], cv.matrix_to_quat_wxyz(T[:3, :3])])
    out = {}
    for stage, k in (("pregrasp", 0.9), ("grasp", 1.0), ("squeeze", 1.1)):
        qs = q if k == 1.0 else np.clip(flat + k * (q - flat), limits[:, 0], limits[:, 1])
        out[stage] = np.concatenate([pose, cv.joints_to_rh(JOINTS, qs)])
    return out


def write_object(pieces: list[trimesh.Trimesh], folder: Path, density: float = 1000.0) -> None:
    """``folder/urdf/meshes/convex_piece_XXX.obj`` and ``folder/info/simplified.json`` (the
    density and the mass at scale 1, from which DexGraspBench sets the density it simulates)."""
    mesh_dir = folder / PIECES
    mesh_dir.mkdir(parents=True, exist_ok=True)
    for k, m in enumerate(pieces):
        m.export(mesh_dir / f"convex_piece_{k:03d}.obj")
    union = trimesh.util.concatenate(pieces)
    volume = float(sum(abs(m.volume) for m in pieces))
    info = {"scale": 1.0, "density": density, "mass": density * volume,
            "gravity_center": union.center_mass.tolist() if volume > 0 else union.centroid.tolist(),
            "obb": union.bounding_box_oriented.primitive.extents.tolist()}
    (folder / "info").mkdir(exist_ok=True)
    (folder / "info" / "simplified.json").write_text(json.dumps(info, indent=1))


def write(groups: dict[str, tuple[list[trimesh.Trimesh], list[tuple[np.ndarray, float]]]], out: Path,
          limits: np.ndarray, flat: np.ndarray) -> list[Path]:
    """For each object code: ``out/object/<code>/...`` and one file per row,
    ``out/graspdata/<code>/scaleXXX_pose000/<k>.npy`` (XXX: 100 x the scale)."""
    written = []
    for code, (pieces, rows) in groups.items():
        folder = (out / "object" / code).resolve()
        write_object(pieces, folder)
        counts: dict[str, int] = {}
        for g, scale in rows:
            sub = f"scale{int(round(scale * 100)):03d}_pose000"
            k = counts.get(sub, 0)
            counts[sub] = k + 1
            rec = {"obj_pose": np.array([0.0, 0, 0, 1, 0, 0, 0]), "obj_scale": float(scale), "obj_path": str(folder),
                   "joint_names": list(JOINTS)}
            rec.update({f"{s}_qpos": v for s, v in stages(g, limits, flat).items()})
            path = out / "graspdata" / code / sub / f"{k}.npy"
            path.parent.mkdir(parents=True, exist_ok=True)
            np.save(path, rec, allow_pickle=True)
            written.append(path)
    return written
