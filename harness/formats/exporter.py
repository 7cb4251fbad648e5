"""``harness grasp-export``: a grasp file of this harness -> DexGraspNet or DexGraspBench files.

    read the grasp file -> drop rows that are not valid grasps (one line each)
    group the rows by object; each object gets a code (its built-in name, or its file's or
        folder's name, made unique) and its convex pieces at scale 1 (a mesh's own
        decomposition, ``harness.sim.meshes``; a built-in's parts as meshes)
    the format's writer: the objects' pieces and the rows, wrist angles folded into the root

Built-in primitives are written as meshes (a sphere as an icosphere of 642 vertices, a
cylinder with 48 sides), so an exported built-in is that polyhedron, not the analytic shape.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import trimesh

from harness.contract import InputError, load_grasp_file, validate_grasp
from harness.formats import FORMATS, dexgraspbench, dexgraspnet
from harness.sim.hands import SHADOW
from harness.sim.meshes import decompose, is_mesh_ref
from harness.sim.objects import resolve_object


def _pieces(ref: str) -> list[trimesh.Trimesh]:
    if is_mesh_ref(ref):
        return [trimesh.convex.convex_hull(h) for h in decompose(ref).hulls]
    return [p.trimesh() for p in resolve_object(ref).parts]


def _code(ref: str, taken: set[str]) -> str:
    p = Path(ref)
    if not is_mesh_ref(ref):
        base = ref
    elif p.is_dir():  # <code>/urdf/meshes, or any folder of pieces
        base = p.parent.parent.name if p.name == "meshes" and p.parent.name == "urdf" else p.name
    elif p.name == "decomposed.obj" and p.parent.name == "coacd":
        base = p.parent.parent.name
    else:
        base = p.stem
    code, k = base, 2
    while code in taken:
        code, k = f"{base}_{k}", k + 1
    taken.add(code)
    return code


def export_grasps(fmt_name: str, grasps: str | Path, out: str | Path) -> dict:
    writable = [n for n, f in FORMATS.items() if f.writable]
    if fmt_name not in writable:
        raise InputError(f"grasp-export writes {' and '.join(writable)}, not {fmt_name!r}")
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise InputError(f"--out {str(out)!r} is a file; give the directory to write")
    gf = load_grasp_file(grasps)
    if (gf.hand or "shadow") != "shadow":
        raise InputError(f"grasp-export writes Shadow Hand grasps; {str(grasps)!r} holds {gf.hand!r} grasps")
    groups: dict[str, tuple[list[trimesh.Trimesh], list[tuple[np.ndarray, float]]]] = {}
    codes: dict[str, str] = {}
    taken: set[str] = set()
    dropped = 0
    for i, (q, obj, scale) in enumerate(zip(gf.qpos, gf.objects, gf.scales)):
        err = (gf.import_errors[i] if gf.import_errors else "") or validate_grasp(SHADOW, q)
        if not err and obj not in codes:
            try:
                codes[obj] = _code(obj, taken)
                groups[codes[obj]] = (_pieces(obj), [])
            except ValueError as e:
                err = str(e)
                codes.pop(obj, None)
        if err:
            dropped += 1
            print(f"grasp-export: row {i}: not exported: {err}", file=sys.stderr)
            continue
        groups[codes[obj]][1].append((q, scale if is_mesh_ref(obj) else 1.0))
    if fmt_name == "dexgraspnet":
        files = dexgraspnet.write(groups, out)
    else:
        files = dexgraspbench.write(groups, out, SHADOW.joint_limits, np.asarray(SHADOW.flat_pose, float))
    return {"format": fmt_name, "out": str(out), "n_rows": sum(len(r) for _, r in groups.values()),
            "n_dropped": dropped, "n_objects": len(groups), "n_files": len(files), "objects": codes}
