"""Grasp-eval throughput against the physics limit, measured in the same run.

The physics limit is a bare ``mj_step`` loop on the same compiled models, from the
same grasp states, for the same number of steps as the protocol; the evaluator's
grasps/s with 1 and 2 workers is reported as a ratio of it (per core).

    python scripts/bench_grasp_eval.py [--grasps FILE] [--n 200]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import mujoco
import numpy as np

from harness.contract import load_grasp_file
from harness.grasp.evaluate import evaluate_file, scene_for
from harness.grasp.protocol import get_protocol
from harness.grasp.synth import synthesize


def physics_limit(gf, protocol) -> float:
    """Grasps per second of a bare mj_step loop over the same rows."""
    steps, seconds = 0, 0.0
    for q, obj in zip(gf.qpos, gf.objects):
        scene, data = scene_for(gf.hand or "shadow", obj)
        scene.model.opt.timestep = protocol.timestep
        scene.set_grasp(data, q, protocol.squeeze, protocol.squeeze_slide)
        t = time.perf_counter()
        mujoco.mj_step(scene.model, data, protocol.total_steps)
        seconds += time.perf_counter() - t
        steps += protocol.total_steps
    return steps / seconds / protocol.total_steps


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--grasps", type=Path, default=None, help="grasp file (default: made by the data engine)")
    ap.add_argument("--n", type=int, default=200, help="rows to time")
    ap.add_argument("--protocol", default="scenediffuser")
    args = ap.parse_args()
    protocol = get_protocol(args.protocol)
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        src = args.grasps
        if src is None:
            src = tmp / "bench.npz"
            synthesize(["box_00", "union_03", "convex_00", "cylinder_01"], 12, src, progress=False)
        gf = load_grasp_file(src)
        reps = int(np.ceil(args.n / len(gf.qpos)))
        idx = (list(range(len(gf.qpos))) * reps)[: args.n]
        f = tmp / "rows.npz"
        np.savez(f, qpos=np.array([gf.qpos[i] for i in idx]), object=np.array([gf.objects[i] for i in idx]),
                 hand=np.asarray(gf.hand or "shadow"))
        rows = load_grasp_file(f)
        limit = physics_limit(rows, protocol)
        rates = {}
        for w in (1, 2):
            t = time.perf_counter()
            evaluate_file(f, tmp / f"out{w}", protocol, workers=w, progress=False)
            rates[w] = len(idx) / (time.perf_counter() - t)
        limit2 = physics_limit(rows, protocol)  # again, to bracket machine noise
        lim = (limit + limit2) / 2
        print(f"rows: {len(idx)}   steps per grasp: {protocol.total_steps}   protocol: {protocol.name}")
        print(f"physics limit (bare mj_step, 1 core): {lim:7.2f} grasps/s  ({limit:.2f}, {limit2:.2f})")
        for w, r in rates.items():
            print(f"grasp-eval --workers {w}:            {r:7.2f} grasps/s   ratio per core: {r / w / lim:.2f}")


if __name__ == "__main__":
    main()
