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
import hashlib
import itertools
import json
import sys
from pathlib import Path

from harness.api import HarnessError
from harness.arm.dataset import scene_ids
from harness.arm.evaluate import evaluate_planner
from harness.arm.execute import ExecConfig
from policies.common import checkpoint as ckpt_io
from policies.common.checkpoint import CheckpointError
from policies.shipped import default_checkpoint


def _tag(opts: dict, path: str | None, scenes: str) -> str:
    tag = "_".join(f"{k}-{v}" for k, v in sorted(opts.items())) or "defaults"
    if path:
        digest = hashlib.sha256(str(Path(path).resolve()).encode()).hexdigest()[:8]
        tag = f"{Path(path).stem}-{digest}_{tag}"
    return f"{scenes}_{tag}".replace("/", "-").replace(" ", "")


def _check_held_out(path: str, kind: str, val: list[int]) -> None:
    try:
        trained = set(ckpt_io.load(path, kind).get("train_scenes", []))
    except CheckpointError as e:
        raise SystemExit(str(e)) from None
    seen = sorted(trained & set(val))
    if seen:
        raise SystemExit(f"{path} trained on {len(seen)} of the validation scenes ({', '.join(map(str, seen[:5]))}"
                         f"{', ...' if len(seen) > 5 else ''}); train it with --max-scenes to hold them out")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenes", default="data/clutter")
    ap.add_argument("--out", default="results/tune_plan")
    which = ap.add_mutually_exclusive_group()
    which.add_argument("--max-scenes", type=int, default=None, help="the first N training scenes (default 20)")
    which.add_argument("--val-scenes", type=int, default=None,
                       help="the last N training scenes, which the checkpoints must not have trained on")
    ap.add_argument("--problems-per-scene", type=int, default=2)
    ap.add_argument("--checkpoint", action="append", default=[], help="repeatable; default: the shipped one")
    ap.add_argument("--planner", default="diffusion")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--set", action="append", default=[], metavar="JSON",
                    help='a setting, e.g. \'{"fixed_frames": 15, "ddim_steps": 5}\' (repeatable)')
    args = ap.parse_args(argv)
    settings = [json.loads(s) for s in args.set] or [{}]
    if any("checkpoint" in o for o in settings):
        raise SystemExit("give checkpoints with --checkpoint, not in --set")
    only, max_scenes, scenes = None, args.max_scenes or 20, f"first{args.max_scenes or 20}"
    if args.val_scenes is not None:
        train_ids = scene_ids(args.scenes, "train")
        if not 1 <= args.val_scenes < len(train_ids):
            raise SystemExit(f"--val-scenes {args.val_scenes}: use 1 .. {len(train_ids) - 1} "
                             f"(the training split has {len(train_ids)} scenes)")
        only, max_scenes, scenes = train_ids[-args.val_scenes:], None, f"last{args.val_scenes}"
        kind = {"diffusion": "arm-diffusion", "bc": "arm-bc"}.get(args.planner.split("_")[0])
        if kind is None:
            raise SystemExit(f"--val-scenes checks a learned planner's checkpoint; {args.planner!r} is not diffusion or bc")
        for path in args.checkpoint or [default_checkpoint(f"arm_{args.planner.split('_')[0]}")]:
            _check_held_out(path, kind, only)
    lines = ["| setting | n | success | reach | collision | mean steps | ms/step |", "|---|---|---|---|---|---|---|"]
    for path, opts in itertools.product(args.checkpoint or [None], settings):
        tag = _tag(opts, path, scenes)
        if path:
            opts = {**opts, "checkpoint": str(Path(path).resolve())}
        s = evaluate_planner(args.planner, args.scenes, "train", Path(args.out) / f"{args.planner}_{tag}", ExecConfig(),
                             workers=args.workers, problems_per_scene=args.problems_per_scene, planner_options=opts,
                             max_scenes=max_scenes, only_scenes=only)
        lines.append(f"| {tag} | {s['n_problems']} | {s['success_rate']:.3f} | {s['reach_rate']:.3f} | "
                     f"{s['collision_rate']:.3f} | {s['mean_steps']:.1f} | {s['planning_time_ms_per_step']:.1f} |")
        print(lines[-1], file=sys.stderr, flush=True)
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    try:
        sys.exit(main())
    except HarnessError as e:
        raise SystemExit(f"tune_planner: {e}") from None
