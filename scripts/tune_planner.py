"""Pick the diffusion planner's settings on training scenes (never the test split).

    python scripts/tune_planner.py --scenes data/clutter --out results/tune_plan \\
        [--max-scenes 20 | --val-scenes 20] [--problems-per-scene 2] [--planner bc] \\
        [--checkpoint P ...] [--workers 2] [--set JSON ...]

Each setting is a plan-eval run of ``--planner`` (default ``diffusion``; its options given as
JSON objects, one per ``--set``, on top of the shipped defaults) for each ``--checkpoint``
(default: the shipped one), on the first ``--max-scenes`` training scenes, or with
``--val-scenes N`` on the last N, which a checkpoint trained with ``--max-scenes`` (of
``policies.arm.train``) never saw: it is refused if it trained on any of them.
``--problems-per-scene`` problems each; every run resumes from its own directory. It prints
success, reach, collision rate, mean steps and ms per planning step per setting.
"""

from __future__ import annotations

import argparse
import itertools
import json
import sys
from pathlib import Path

from harness.arm.dataset import scene_ids
from harness.arm.evaluate import evaluate_planner
from harness.arm.execute import ExecConfig
from policies.common import checkpoint as ckpt_io
from policies.shipped import default_checkpoint


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenes", default="data/clutter")
    ap.add_argument("--out", default="results/tune_plan")
    ap.add_argument("--max-scenes", type=int, default=20)
    ap.add_argument("--problems-per-scene", type=int, default=2)
    ap.add_argument("--val-scenes", type=int, default=None,
                    help="evaluate on the last N training scenes instead of the first --max-scenes")
    ap.add_argument("--checkpoint", action="append", default=[], help="repeatable; default: the shipped one")
    ap.add_argument("--planner", default="diffusion")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--set", action="append", default=[], metavar="JSON",
                    help='a setting, e.g. \'{"fixed_frames": 15, "ddim_steps": 5}\' (repeatable)')
    args = ap.parse_args(argv)
    settings = [json.loads(s) for s in args.set] or [{}]
    only, max_scenes = None, args.max_scenes
    if args.val_scenes is not None:
        if args.val_scenes < 1:
            raise SystemExit(f"--val-scenes must be at least 1, not {args.val_scenes}")
        only, max_scenes = scene_ids(args.scenes, "train")[-args.val_scenes:], None
    kind = {"diffusion": "arm-diffusion", "bc": "arm-bc"}.get(args.planner.split("_")[0])
    shipped = [default_checkpoint(f"arm_{args.planner.split('_')[0]}")] if kind and only and not args.checkpoint else []
    for path in args.checkpoint + shipped:
        seen = set(ckpt_io.load(path, kind)["train_scenes"]) & set(only or []) if kind else set()
        if seen:
            raise SystemExit(f"{path} trained on validation scenes {sorted(seen)[:5]}...; "
                             "train it with --max-scenes to hold them out")
    lines = ["| setting | n | success | reach | collision | mean steps | ms/step |", "|---|---|---|---|---|---|---|"]
    for path, opts in itertools.product(args.checkpoint or [None], settings):
        tag = "_".join(f"{k}-{v}" for k, v in sorted(opts.items())) or "defaults"
        if path:
            opts, tag = {**opts, "checkpoint": str(Path(path).resolve())}, f"{Path(path).stem}_{tag}"
        d = Path(args.out) / f"{args.planner}_{tag}".replace("/", "-").replace(" ", "")
        s = evaluate_planner(args.planner, args.scenes, "train", d, ExecConfig(), workers=args.workers,
                             problems_per_scene=args.problems_per_scene, planner_options=opts,
                             max_scenes=max_scenes, only_scenes=only)
        lines.append(f"| {tag} | {s['n_problems']} | {s['success_rate']:.3f} | {s['reach_rate']:.3f} | "
                     f"{s['collision_rate']:.3f} | {s['mean_steps']:.1f} | {s['planning_time_ms_per_step']:.1f} |")
        print(lines[-1], file=sys.stderr, flush=True)
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
