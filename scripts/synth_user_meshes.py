"""The data engine on a directory of user meshes, then grasp-eval on its output.

Writes six meshes made with trimesh, in millimetres as CAD parts often are: a box, a cone, a
torus, a ring, a bottle (a revolved profile with a neck) and an L-bracket (an extruded
polygon); runs ``harness grasp-synth`` on the directory with ``--object-scale 0.001``, then
``harness grasp-eval`` on the grasp file it wrote, and prints each object's yield and whether
grasp-eval gave every kept grasp the data engine's verdict (success).

    python scripts/synth_user_meshes.py [--out results/user_meshes] [--n-per-object 20] [--workers 2]
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
import trimesh

from harness.cli import main as harness


def make_meshes(folder: Path) -> list[Path]:
    folder.mkdir(parents=True, exist_ok=True)
    bottle_profile = np.array([[0, 0], [30, 0], [32, 60], [14, 80], [12, 100], [0, 100]], float)
    bracket = np.array([[0, 0], [70, 0], [70, 18], [18, 18], [18, 60], [0, 60]], float)  # an L, fanned from (0, 0)
    meshes = {
        "box.stl": trimesh.creation.box(extents=[45, 60, 70]),
        "cone.stl": trimesh.creation.cone(radius=30, height=70, sections=32),
        "torus.obj": trimesh.creation.torus(major_radius=30, minor_radius=12),
        "ring.stl": trimesh.creation.annulus(r_min=18, r_max=35, height=30, sections=32),
        "bottle.ply": trimesh.creation.revolve(bottle_profile, sections=32),
        "bracket.stl": trimesh.creation.extrude_triangulation(bracket, [[0, 1, 2], [0, 2, 3], [0, 3, 4], [0, 4, 5]],
                                                              height=30),
    }
    paths = []
    for name, mesh in meshes.items():
        mesh.apply_translation(-mesh.bounding_box.centroid)
        mesh.export(folder / name)
        paths.append(folder / name)
    return paths


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", type=Path, default=Path("results/user_meshes"))
    ap.add_argument("--n-per-object", type=int, default=20)
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args()
    make_meshes(args.out / "meshes")
    grasps = args.out / "grasps.npz"
    t = time.perf_counter()
    harness(["grasp-synth", "--objects", str(args.out / "meshes"), "--object-scale", "0.001",
             "--n-per-object", str(args.n_per_object), "--out", str(grasps), "--workers", str(args.workers),
             "--quiet"])
    synth_s = time.perf_counter() - t
    harness(["grasp-eval", str(grasps), "--out", str(args.out / "eval"), "--workers", str(args.workers),
             "--stats", "none", "--quiet"])
    parts = [json.loads(x) for x in (args.out / "grasps.npz.parts" / "objects.jsonl").read_text().splitlines()]
    rows = [json.loads(x) for x in (args.out / "eval" / "grasps.jsonl").read_text().splitlines()]
    print(f"\ngrasp-synth on {len(parts)} meshes, {args.n_per_object} candidates each: {synth_s:.0f} s")
    print("| mesh | candidates | kept | yield | re-scored success |")
    print("|---|---|---|---|---|")
    for p in parts:
        mine = [r for r in rows if r["object"] == p["object"]]
        ok = sum(r["status"] == "success" for r in mine)
        n = p["counts"]["candidates"]
        print(f"| {Path(p['object']).name} | {n} | {len(p['qpos'])} | {len(p['qpos']) / n:.0%} | {ok}/{len(mine)} |")


if __name__ == "__main__":
    main()
