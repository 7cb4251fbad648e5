"""nav-eval throughput against the bare physics limit of one core.

Executed planning steps per second of ``nav-eval`` (one worker) for ``l2`` and ``replay``,
against a bare ``mj_step`` loop on the same scenes' models *without* the contact sensor
nav-eval reads, running the same episodes (each from its start, for the same planning steps of
20 MuJoCo steps, the servo driven as the planner drives it). The bare loop
is measured just before and just after each timed run, and averaged, since the machine is shared.

    python scripts/bench_nav.py [--scenes data/nav] [--split test] [--max-scenes 5] [--problems-per-scene 20]
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import mujoco
import numpy as np

from harness.nav.dataset import load_episodes
from harness.nav.evaluate import evaluate_nav
from harness.nav.execute import NavConfig
from harness.nav.robot import build_spec


def bare(root: str, rows: list[dict], config: NavConfig, planner: str) -> float:
    """Planning steps per second of bare physics over ``rows`` (compiling excluded): ``replay``'s
    rows driven along the expert path, ``l2``'s by l2's own rule, computed inline."""
    models = {}
    for sid in {r["scene_id"] for r in rows}:
        m = build_spec(load_episodes(root, sid)[0].scene, config.physics_steps, contact_sensor=False).compile()
        models[sid] = (m, mujoco.MjData(m), load_episodes(root, sid))
    total, t0 = 0, time.perf_counter()
    for r in rows:
        m, d, eps = models[r["scene_id"]]
        ep = eps[r["problem"]]
        mujoco.mj_resetData(m, d)
        d.qpos[:2] = ep.problem.start_m
        path, target = ep.trajectory, np.asarray(ep.problem.target_m)
        for k in range(r["steps_run"]):
            if planner == "replay":
                d.ctrl[:] = path[min(k + 1, len(path) - 1)]
            else:
                delta = target - d.qpos[:2]
                d.ctrl[:] = d.qpos[:2] + delta * min(1.0, config.max_step_m / max(float(np.hypot(*delta)), 1e-12))
            mujoco.mj_step(m, d, config.physics_steps)
        total += r["steps_run"]
    return total / (time.perf_counter() - t0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenes", default="data/nav")
    ap.add_argument("--split", default="test")
    ap.add_argument("--max-scenes", type=int, default=5)
    ap.add_argument("--problems-per-scene", type=int, default=20)
    args = ap.parse_args()
    config = NavConfig()
    out = {}
    with tempfile.TemporaryDirectory() as tmp:
        for planner in ("l2", "replay"):
            kw = dict(max_scenes=args.max_scenes, problems_per_scene=args.problems_per_scene, progress=False)
            evaluate_nav(planner, args.scenes, args.split, Path(tmp) / f"warm_{planner}", **kw)  # compile caches
            rows = [json.loads(x) for x in (Path(tmp) / f"warm_{planner}" / "episodes.jsonl").read_text().splitlines()]
            before = bare(args.scenes, rows, config, planner)
            t0 = time.perf_counter()
            evaluate_nav(planner, args.scenes, args.split, Path(tmp) / planner, **kw)
            wall = time.perf_counter() - t0
            after = bare(args.scenes, rows, config, planner)
            steps = sum(r["steps_run"] for r in rows)
            limit = (before + after) / 2
            out[planner] = {"episodes": len(rows), "planning_steps": steps,
                            "nav_eval_steps_per_s": round(steps / wall, 1),
                            "bare_physics_steps_per_s": round(limit, 1), "ratio": round(steps / wall / limit, 3)}
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
