"""Import and score a DexGraspNet-format directory of 5 objects x 5 scales, timed from cold.

    1. objects: DexGraspNet's own ``meshdata/<code>/coacd/decomposed.obj`` files (``--meshdata``,
       the first five codes), or five non-convex meshes made here with trimesh (a torus, a ring,
       a bottle, an L-bracket, a cone), normalised as DexGraspNet normalises (bounding-box centre
       at the origin, divided by 1.03 x the largest radius) and split once by CoACD
    2. grasps: ``--grasps / 25`` data-engine candidates for each object at each of DexGraspNet's
       five scales 0.06, 0.08, 0.10, 0.12, 0.15: those that pass the engine's test (``strict``,
       under 3 mm) first, then, where fewer pass in 10 x as many tries, ones that failed it
    3. ``harness grasp-export --format dexgraspnet``: the DexGraspNet layout, then joint-limit
       violations written into it the way DexGraspNet's optimiser leaves them: in 58 % of the
       rows, 1-3 joints that lie within 0.05 rad of a limit pushed past it by |N(0, 0.055)| rad,
       at most 0.25 (the sample's 90th percentile is 0.09 rad, its largest 0.25)
    4. timed, each a fresh process with an empty cache: ``harness grasp-import`` and
       ``harness grasp-eval --workers 2``; and the loading alone, every object at every scale
       decomposed and compiled into a grasp scene in one process

    python scripts/bench_dexgraspnet_import.py --out results/dgn_bench [--meshdata DIR] [--grasps 100]

The grasps are this harness's, not DexGraspNet's (its grasp files are not in its repository's
text), so the success rate says nothing of DexGraspNet's data; the times and the invalid rows do.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import trimesh

SCALES = (0.06, 0.08, 0.10, 0.12, 0.15)


def _normalised(mesh: trimesh.Trimesh) -> trimesh.Trimesh:
    mesh = mesh.copy()
    mesh.apply_translation(-mesh.bounding_box.centroid)
    mesh.apply_scale(1.0 / (1.03 * np.linalg.norm(mesh.vertices, axis=1).max()))
    return mesh


def made_objects(meshdata: Path) -> list[Path]:
    """Five non-convex meshes, normalised and split once by CoACD, in DexGraspNet's layout."""
    import coacd

    from harness.formats.dexgraspnet import write_object

    coacd.set_log_level("error")
    bottle = np.array([[0, 0], [30, 0], [32, 60], [14, 80], [12, 100], [0, 100]], float)
    bracket = np.array([[0, 0], [70, 0], [70, 18], [18, 18], [18, 60], [0, 60]], float)
    shapes = {
        "torus": trimesh.creation.torus(major_radius=30, minor_radius=12),
        "ring": trimesh.creation.annulus(r_min=18, r_max=35, height=30, sections=32),
        "bottle": trimesh.creation.revolve(bottle, sections=32),
        "bracket": trimesh.creation.extrude_triangulation(bracket, [[0, 1, 2], [0, 2, 3], [0, 3, 4], [0, 4, 5]], height=30),
        "cone": trimesh.creation.cone(radius=30, height=70, sections=32),
    }
    paths = []
    for code, mesh in shapes.items():
        mesh = _normalised(mesh)
        parts = coacd.run_coacd(coacd.Mesh(mesh.vertices, mesh.faces), threshold=0.05, seed=0)
        paths.append(write_object([trimesh.convex.convex_hull(v) for v, _ in parts], meshdata / code))
    return paths


def _harness(args: list[str], env: dict) -> float:
    t = time.perf_counter()
    subprocess.run([sys.executable, "-m", "harness.cli", *args], check=True, env=env, stdout=subprocess.DEVNULL)
    return time.perf_counter() - t


def _pair_grasps(args) -> tuple[str, float, list, int]:
    """``n`` data-engine candidates for one object at one scale: those that pass the engine's
    test (``strict``, under 3 mm) first, then, where too few do, ones that failed it."""
    import zlib

    from harness.grasp.protocol import get_protocol
    from harness.grasp.push_test import push_test
    from harness.grasp.synth import GraspSynth
    from harness.sim.hands import SHADOW
    from harness.sim.objects import resolve_object
    from harness.sim.scene import build_scene

    path, scale, n, tries = args
    scene = build_scene(SHADOW, resolve_object(path, scale))
    synth, protocol = GraspSynth(scene, get_protocol()), get_protocol()
    rng = np.random.default_rng([zlib.crc32(Path(path).parent.parent.name.encode()), int(round(scale * 100))])
    good, bad = [], []
    for _ in range(tries):
        g = synth.candidate(rng)
        if g is None:
            continue
        g = np.round(g, 7)
        row = push_test(scene, g, protocol)
        (good if row["status"] == "success" and row["penetration_mm"] <= 3.0 else bad).append(g.tolist())
        if len(good) >= n:
            break
    return path, scale, (good + bad)[:n], min(len(good), n)


def engine_grasps(objects: list[Path], work: Path, per_pair: int, workers: int) -> tuple[Path, int]:
    from harness.parallel import worker_pool

    qpos, names, scales, n_good = [], [], [], 0
    tasks = [(str(o), s, per_pair, 10 * per_pair) for o in objects for s in SCALES]
    with worker_pool(workers) as pool:
        for path, s, rows, good in sorted(pool.imap_unordered(_pair_grasps, tasks)):
            qpos += rows
            names += [path] * len(rows)
            scales += [s] * len(rows)
            n_good += good
    path = work / "engine.npz"
    np.savez(path, qpos=np.array(qpos), object=np.array(names), object_scale=np.array(scales), hand=np.asarray("shadow"))
    return path, n_good


def add_violations(dataset: Path, seed: int = 0) -> dict:
    """Push joints near a limit past it, in DexGraspNet's pattern (see the module)."""
    from harness.formats.conventions import CANONICAL_JOINTS, FINGER_JOINTS
    from harness.sim.hands import SHADOW

    lim = {n: r for n, r in zip(CANONICAL_JOINTS, SHADOW.joint_limits)}
    rng = np.random.default_rng(seed)
    excess_all, n_rows, n_violating = [], 0, 0
    for f in sorted(dataset.glob("*.npy")):
        recs = np.load(f, allow_pickle=True)
        for rec in recs:
            n_rows += 1
            if rng.random() >= 0.58:
                continue
            q = rec["qpos"]
            near = [(n, lo if q[n] - lo < hi - q[n] else hi) for n in FINGER_JOINTS
                    for lo, hi in [lim[n]] if min(q[n] - lo, hi - q[n]) <= 0.05]
            if not near:
                continue
            n_violating += 1
            for k in rng.choice(len(near), size=min(len(near), int(rng.integers(1, 4))), replace=False):
                name, limit = near[k]
                excess = min(abs(rng.normal(0, 0.055)), 0.25)
                q[name] = float(limit + excess if limit == lim[name][1] else limit - excess)
                excess_all.append(excess)
        np.save(f, recs, allow_pickle=True)
    e = np.asarray(excess_all)
    return {"rows": n_rows, "rows_violating": n_violating, "violations": len(e),
            "excess_rad_p90": round(float(np.percentile(e, 90)), 4) if len(e) else None,
            "excess_rad_max": round(float(e.max()), 4) if len(e) else None}


_LOAD = """
import sys, time
from harness.sim.hands import SHADOW
from harness.sim.objects import resolve_object
from harness.sim.scene import build_scene
t = time.perf_counter()
for path in sys.argv[2:]:
    for s in {scales}:
        build_scene(SHADOW, resolve_object(path, s))
print(time.perf_counter() - t)
"""


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", type=Path, default=Path("results/dgn_bench"))
    ap.add_argument("--meshdata", type=Path, default=None, help="DexGraspNet's meshdata folder (its first 5 codes)")
    ap.add_argument("--grasps", type=int, default=100, help="grasps in all (per object and scale: this / 25)")
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args()
    shutil.rmtree(args.out, ignore_errors=True)
    work = args.out / "work"
    work.mkdir(parents=True)
    env = dict(os.environ, HARNESS_CACHE=str(work / "build_cache"))
    os.environ.update(env)
    if args.meshdata:
        objects = sorted(args.meshdata.glob("*/coacd/decomposed.obj"))[:5]
        source = f"DexGraspNet's meshes ({args.meshdata})"
    else:
        objects = made_objects(work / "source_meshdata")
        source = "five meshes made here"
    grasps, n_engine_success = engine_grasps(objects, work, args.grasps // 25, args.workers)
    dgn = args.out / "dexgraspnet"
    subprocess.run([sys.executable, "-m", "harness.cli", "grasp-export", "--format", "dexgraspnet", str(grasps),
                    "--out", str(dgn)], check=True, stdout=subprocess.DEVNULL, env=env)
    violations = add_violations(dgn / "dataset")
    cold = dict(os.environ, HARNESS_CACHE=str(args.out / "cold_cache"))
    imported = args.out / "imported.npz"
    t_import = _harness(["grasp-import", "--format", "dexgraspnet", str(dgn / "dataset"), "--out", str(imported),
                         "--quiet"], cold)
    t_eval = _harness(["grasp-eval", str(imported), "--out", str(args.out / "eval"), "--workers", str(args.workers),
                       "--quiet"], cold)
    meshes = sorted(str(p) for p in (dgn / "meshdata").glob("*/coacd/decomposed.obj"))
    shutil.rmtree(args.out / "cold_cache", ignore_errors=True)
    load = subprocess.run([sys.executable, "-c", _LOAD.format(scales=SCALES), "x", *meshes], check=True, env=cold,
                          capture_output=True, text=True)
    summary = json.loads((args.out / "eval" / "summary.json").read_text())
    report = {
        "objects": source, "n_objects": len(meshes), "scales": list(SCALES), "violations_written": violations,
        "rows_passing_the_engine_before_export": n_engine_success,
        "grasp_import_s": round(t_import, 1), "grasp_eval_s": round(t_eval, 1),
        "total_s": round(t_import + t_eval, 1), "load_25_pairs_s": round(float(load.stdout.split()[-1]), 2),
        "n_grasps": summary["n_grasps"], "n_invalid": summary["n_invalid"], "n_clamped": summary["n_clamped"],
        "clamped_rad_max": summary["clamped_rad_max"], "success_rate": summary["success_rate"],
        "penetration_mm_mean": summary["penetration_mm_mean"],
        "pieces_per_object": {Path(m).parent.parent.name: sum(1 for line in open(m) if line.startswith("o "))
                              for m in meshes},
    }
    (args.out / "report.json").write_text(json.dumps(report, indent=2))
    print(json.dumps(report, indent=2))


if __name__ == "__main__":
    main()
