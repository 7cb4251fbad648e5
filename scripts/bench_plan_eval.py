"""plan-eval throughput against the physics limit, and the expert's plans per second.

Executed planning steps per second of ``plan-eval --planner l2`` with 1 and 2 workers,
beside a bare ``mj_step`` loop on the same scene models for the same number of physics
steps (from each problem's start state), all in the same run. Then OMPL plans per second
on the same problems.

    python scripts/bench_plan_eval.py [--scenes DIR] [--split all]
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import mujoco

from harness.arm.collision import CollisionChecker
from harness.arm.dataset import load_problems, load_scene, make_dataset, scene_ids
from harness.arm.evaluate import evaluate_planner
from harness.arm.execute import ExecConfig, Executor
from harness.arm.expert import Expert
from harness.arm.scene import ArmModel


def physics_limit(root: Path, rows: list[dict], config: ExecConfig) -> float:
    """Planning steps per second that a bare mj_step loop allows on the same models."""
    steps = seconds = 0.0
    by_scene: dict[int, list[dict]] = {}
    for r in rows:
        by_scene.setdefault(r["scene_id"], []).append(r)
    for sid, rs in by_scene.items():
        scene, _ = load_scene(root, sid)
        ex = Executor(ArmModel.build(scene), config)
        problems = load_problems(root, sid)
        for r in rs:
            ex.reset(problems[r["problem"]].q_start)
            n = r["steps_run"] * config.physics_steps
            t = time.perf_counter()
            mujoco.mj_step(ex.arm.model, ex.data, n)
            seconds += time.perf_counter() - t
            steps += r["steps_run"]
    return steps / seconds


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
        rates, rows = {}, []
        for w in (1, 2):
            t = time.perf_counter()
            evaluate_planner("l2", root, args.split, tmp / f"l2_{w}", config, workers=w, progress=False)
            wall = time.perf_counter() - t
            rows = [json.loads(x) for x in (tmp / f"l2_{w}" / "plans.jsonl").read_text().splitlines()]
            rates[w] = sum(r["steps_run"] for r in rows) / wall
        limit = physics_limit(root, rows, config)
        n_plans, t_plan = 0, 0.0
        for sid in scene_ids(root, args.split):
            scene, _ = load_scene(root, sid)
            expert = Expert(CollisionChecker(ArmModel.build(scene)))
            for p in load_problems(root, sid):
                t = time.perf_counter()
                expert.plan(p.q_start, p.q_goal)
                t_plan += time.perf_counter() - t
                n_plans += 1
    print(f"episodes: {len(rows)}   planning steps: {sum(r['steps_run'] for r in rows)}   "
          f"physics steps per planning step: {config.physics_steps}")
    print(f"physics limit (bare mj_step, 1 core): {limit:9.1f} planning steps/s")
    for w, r in rates.items():
        print(f"plan-eval l2 --workers {w}:          {r:9.1f} planning steps/s   ratio per core: {r / w / limit:.2f}")
    print(f"expert (OMPL RRTConnect + simplify):  {n_plans / t_plan:9.2f} plans/s  ({n_plans} plans, 1 core)")


if __name__ == "__main__":
    main()
