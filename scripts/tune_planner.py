"""Pick the diffusion planner's settings on training scenes (never the test split).

    python scripts/tune_planner.py --scenes data/clutter --out results/tune_plan \\
        [--max-scenes 20] [--problems-per-scene 2] [--checkpoint P] [--workers 2] [--set KEY=VALUE ...]

Each setting is a plan-eval run of ``diffusion`` (its options given as JSON objects, one per
``--set``, on top of the shipped defaults) on the first ``--max-scenes`` training scenes,
``--problems-per-scene`` problems each; every run resumes from its own directory. It prints
success, reach, collision rate, mean steps and ms per planning step per setting.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from harness.arm.evaluate import evaluate_planner
from harness.arm.execute import ExecConfig


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenes", default="data/clutter")
    ap.add_argument("--out", default="results/tune_plan")
    ap.add_argument("--max-scenes", type=int, default=20)
    ap.add_argument("--problems-per-scene", type=int, default=2)
    ap.add_argument("--checkpoint", default=None)
    ap.add_argument("--planner", default="diffusion")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--set", action="append", default=[], metavar="JSON",
                    help='a setting, e.g. \'{"fixed_frames": 15, "ddim_steps": 5}\' (repeatable)')
    args = ap.parse_args(argv)
    settings = [json.loads(s) for s in args.set] or [{}]
    lines = ["| setting | n | success | reach | collision | mean steps | ms/step |", "|---|---|---|---|---|---|---|"]
    for opts in settings:
        if args.checkpoint:
            opts = {**opts, "checkpoint": str(Path(args.checkpoint).resolve())}
        tag = "_".join(f"{k}-{v}" for k, v in sorted(opts.items()) if k != "checkpoint") or "defaults"
        d = Path(args.out) / f"{args.planner}_{tag}".replace("/", "-").replace(" ", "")
        s = evaluate_planner(args.planner, args.scenes, "train", d, ExecConfig(), workers=args.workers,
                             problems_per_scene=args.problems_per_scene, planner_options=opts,
                             max_scenes=args.max_scenes)
        lines.append(f"| {tag} | {s['n_problems']} | {s['success_rate']:.3f} | {s['reach_rate']:.3f} | "
                     f"{s['collision_rate']:.3f} | {s['mean_steps']:.1f} | {s['planning_time_ms_per_step']:.1f} |")
        print(lines[-1], file=sys.stderr, flush=True)
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
