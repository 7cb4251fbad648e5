"""plan-eval throughput against the physics limit, and the expert's plans per second.

Executed planning steps per second of ``plan-eval --planner l2`` with 1 and 2 workers,
against the physics limit for the same number of cores, all measured in the same run:
N bare ``mj_step`` loops started together (measured just before and just after the
timed run, and averaged), one per core, on the scene models *without*
the contact sensors plan-eval reads, each running its share of the same episodes (from
each problem's start state, the servos driven at its goal, for the same planning steps
of ``physics_steps`` MuJoCo steps). On a shared 2-core machine two loops run slower than
one alone, so N workers are compared with N loops running at once, not with N times one.
Then OMPL plans per second on the same problems.

    python scripts/bench_plan_eval.py [--scenes DIR] [--split all]
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import mujoco

from harness.arm.dataset import load_problems, load_scene, make_dataset, scene_ids
from harness.arm.evaluate import evaluate_planner
from harness.arm.execute import ExecConfig
from harness.arm.expert import Expert
from harness.arm.scene import ArmModel
from harness.parallel import run_together


def _bare_loop(root: str, rows: list[dict], config: dict, sensors: bool, barrier, out) -> None:
    """Planning steps per second of a bare mj_step loop over ``rows`` (physics only, or with
    the contact sensors that check every physics step)."""
    cfg = ExecConfig(**config)
    models: dict[int, tuple] = {}
    for sid in {r["scene_id"] for r in rows}:
        scene, _ = load_scene(root, sid)
        arm = ArmModel.build(scene)
        m = arm.model if sensors else scene.build_spec().compile()  # the same physics
        models[sid] = (m, mujoco.MjData(m), arm, load_problems(root, sid))
    barrier.wait()
    steps, seconds = 0, 0.0
    for r in rows:
        m, d, arm, problems = models[r["scene_id"]]
        p = problems[r["problem"]]
        mujoco.mj_resetData(m, d)
        d.qpos[arm.arm_qpos], d.ctrl[arm.arm_act] = p.q_start, p.q_goal
        d.qpos[arm.finger_qpos], d.ctrl[arm.finger_act] = cfg.fingers, cfg.fingers
        mujoco.mj_forward(m, d)
        t = time.perf_counter()
        mujoco.mj_step(m, d, r["steps_run"] * cfg.physics_steps)
        seconds += time.perf_counter() - t
        steps += r["steps_run"]
    out.put(steps / seconds)


def physics_limit(root: Path, rows: list[dict], config: ExecConfig, n_loops: int, sensors: bool = False) -> float:
    """Planning steps per second of ``n_loops`` bare loops running at the same time (summed)."""
    shares = [(str(root), rows[i::n_loops], config.to_dict(), sensors) for i in range(n_loops)]
    return sum(run_together(_bare_loop, shares))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenes", type=Path, default=None, help="dataset (default: 6 scenes x 10 problems made here)")
    ap.add_argument("--split", default="all")
    args = ap.parse_args()
    config = ExecConfig()
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        root = args.scenes
        if root is None:
            root = tmp / "ds"
            make_dataset(root, n_scenes=6, n_test=1, trajectories_per_scene=10, workers=2, progress=False)
        rates, limits, rows = {}, {}, []
        evaluate_planner("l2", root, args.split, tmp / "l2_rows", config, progress=False)
        rows = [json.loads(x) for x in (tmp / "l2_rows" / "plans.jsonl").read_text().splitlines()]
        for w in (1, 2):  # the limit is measured before and after each timed run, and averaged
            before = physics_limit(root, rows, config, w)
            t = time.perf_counter()
            evaluate_planner("l2", root, args.split, tmp / f"l2_{w}", config, workers=w, progress=False)
            rates[w] = sum(r["steps_run"] for r in rows) / (time.perf_counter() - t)
            limits[w] = (before + physics_limit(root, rows, config, w)) / 2
        bare = physics_limit(root, rows, config, 1)
        checked = physics_limit(root, rows, config, 1, sensors=True)
        bare = (bare + physics_limit(root, rows, config, 1)) / 2
        n_plans, t_plan = 0, 0.0
        for sid in scene_ids(root, args.split):
            scene, _ = load_scene(root, sid)
            expert = Expert.for_arm(ArmModel.build(scene))
            for p in load_problems(root, sid):
                t = time.perf_counter()
                expert.plan(p.q_start, p.q_goal)
                t_plan += time.perf_counter() - t
                n_plans += 1
    print(f"episodes: {len(rows)}   planning steps: {sum(r['steps_run'] for r in rows)}   "
          f"physics steps per planning step: {config.physics_steps}")
    for w in (1, 2):
        print(f"physics limit, {w} bare loop(s) at once: {limits[w]:9.1f} planning steps/s")
        print(f"plan-eval l2 --workers {w}:            {rates[w]:9.1f} planning steps/s   "
              f"ratio: {rates[w] / limits[w]:.2f}")
    print(f"cost of the contact check at every physics step (1 loop): {bare / checked:.3f}x the bare loop's time")
    print(f"expert (OMPL RRTConnect + simplify):   {n_plans / t_plan:9.2f} plans/s  ({n_plans} plans, 1 core)")


if __name__ == "__main__":
    main()
