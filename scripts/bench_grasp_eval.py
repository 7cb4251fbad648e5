"""Grasp-eval throughput against the physics limit, measured in the same run.

The physics limit for N workers is N bare ``mj_step`` loops started together, one per
core, each over its share of the same rows: the protocol's model, from the state the
test starts in (after its closing step), with the final closing targets, for the same
number of steps as the protocol. Two loops on a shared 2-core machine run slower than one
alone, so N workers are compared with N loops at once, not with N times one loop. The
limit is measured just before and just after each timed run, and averaged.

    python scripts/bench_grasp_eval.py [--grasps FILE] [--n 200] [--protocol scenediffuser]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import mujoco
import numpy as np

from harness.contract import load_grasp_file
from harness.grasp.evaluate import evaluate_file
from harness.grasp.physics import protocol_model
from harness.grasp.protocol import DEFAULT, get_protocol
from harness.grasp.squeeze import closing
from harness.grasp.synth import synthesize
from harness.parallel import run_together
from harness.sim.hands import get_hand
from harness.sim.scene import scene_for


def _bare_loop(path: str, indices: list[int], protocol_name: str, barrier, out) -> None:
    gf, protocol = load_grasp_file(path), get_protocol(protocol_name)
    starts = []
    for i in indices:
        scene, _ = scene_for(get_hand(gf.hand or "shadow"), gf.objects[i])
        m, d = protocol_model(scene, protocol)
        scene.set_grasp(d, gf.qpos[i], model=m)
        plan = closing(scene, d, gf.qpos[i], protocol)
        starts.append((scene, m, d, gf.qpos[i], plan))
    barrier.wait()
    seconds = 0.0
    for scene, m, d, q, plan in starts:
        scene.set_grasp(d, q, joints=plan.start, targets=plan.targets[-1][0], model=m)
        t = time.perf_counter()
        mujoco.mj_step(m, d, protocol.total_steps)
        seconds += time.perf_counter() - t
    out.put(len(starts) / seconds)


def physics_limit(path: Path, n_rows: int, protocol_name: str, n_loops: int) -> float:
    """Grasps per second of ``n_loops`` bare loops running at the same time (summed)."""
    shares = [(str(path), list(range(k, n_rows, n_loops)), protocol_name) for k in range(n_loops)]
    return sum(run_together(_bare_loop, shares))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--grasps", type=Path, default=None, help="grasp file (default: made by the data engine)")
    ap.add_argument("--n", type=int, default=200, help="rows to time")
    ap.add_argument("--protocol", default=DEFAULT)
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
        rates, limits = {}, {}
        for w in (1, 2):
            before = physics_limit(f, len(idx), args.protocol, w)
            t = time.perf_counter()
            evaluate_file(f, tmp / f"out{w}", protocol, workers=w, progress=False)
            rates[w] = len(idx) / (time.perf_counter() - t)
            limits[w] = (before + physics_limit(f, len(idx), args.protocol, w)) / 2
        print(f"rows: {len(idx)}   steps per grasp: {protocol.total_steps}   protocol: {protocol.name}")
        for w in (1, 2):
            print(f"physics limit, {w} bare loop(s) at once: {limits[w]:7.2f} grasps/s")
            print(f"grasp-eval --workers {w}:             {rates[w]:7.2f} grasps/s   ratio: {rates[w] / limits[w]:.2f}")


if __name__ == "__main__":
    main()
