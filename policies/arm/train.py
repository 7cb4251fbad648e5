"""Training the arm planners on expert paths: seeded, resumable, with a progress bar and a loss log.

    python -m policies.arm.train --kind arm-diffusion --scenes data/clutter --out CKPT \\
        [--minutes 30] [--steps N] [--batch 64] [--lr 3e-4] [--lr-decay none|cosine] [--ema 0.999] [--seed 0]
        [--horizon 64] [--width 128] [--layers 4] ...
    python -m policies.arm.train --kind arm-bc --scenes data/clutter --out CKPT [--history 8]

Windows of the training split's expert paths (``policies.arm.data``), a few scenes per batch,
each scene encoded once; Adam on the model's loss (eps-prediction with the history held clean
for the diffusion planner, the next step's mean-squared error for BC). The rate, its cosine
decay, the weight average, the checkpoint (written every ``--save-every`` steps and at the
end; the same command resumes from it, and refuses other data, configuration or options) and
the loss log ``OUT.log.csv`` are the shared loop of ``policies.common.train_loop``, as for the grasp
generators.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import fields
from pathlib import Path

import torch

from harness.api import DatasetError, arm_description
from policies.arm.data import PathData
from policies.arm.models import KINDS
from policies.arm.trajectory_diffusion import PlannerConfig
from policies.common import checkpoint
from policies.common.train_loop import FOREVER, Run, check_schedule, fit


def _stats(data: PathData) -> dict:
    wp = data.waypoints
    steps = torch.cat([wp[a + 1:b] - wp[a:b - 1] for a, b in zip(data.offsets[:-1].tolist(), data.offsets[1:].tolist())])
    return {"mean": wp.mean(0), "std": wp.std(0), "step_std": steps.std(0),
            "limits": torch.as_tensor(arm_description().joint_limits, dtype=torch.float32)}


def train(scenes: str | Path, out: str | Path, config=PlannerConfig(), steps: int = FOREVER, minutes: float = 30.0,
          batch: int = 64, lr: float = 3e-4, seed: int = 0, save_every: int = 250, progress: bool = True,
          command: str = "", scenes_per_batch: int = 8, lr_decay: str = "none", ema: float = 0.0,
          max_scenes: int | None = None) -> dict:
    check_schedule(steps, lr_decay, ema)
    options = {"lr": lr, "batch": batch, "scenes_per_batch": scenes_per_batch, "lr_decay": lr_decay, "ema": ema,
               "decay_steps": steps if lr_decay == "cosine" else None, "max_scenes": max_scenes}
    torch.manual_seed(seed)
    data = PathData.load(scenes, "train", max_scenes)
    kind = next(k for k, (c, _) in KINDS.items() if isinstance(config, c))
    stats = _stats(data)
    model = KINDS[kind][1](config, stats["mean"].numpy(), stats["std"].numpy(), stats["limits"].numpy(),
                           stats["step_std"].numpy())
    groups = [model.group(c) for c in data.clouds]

    def batch_loss(gen: torch.Generator) -> torch.Tensor:
        td, clouds, chosen = data.batch(batch, gen, model.horizon, model.fixed_range, scenes_per_batch)
        return model.loss(td["traj"], td["goal"], td["k"], td["scene_index"], clouds, gen,
                          [groups[c] for c in chosen.tolist()])

    run = Run(Path(out), kind, config.to_dict(), data.sha256, options,
              meta={**stats, "command": command, "n_train": data.n_paths, "scenes": str(scenes),
                    "train_scenes": data.scene_ids})
    return fit(model, batch_loss, run, steps=steps, minutes=minutes, lr=lr, lr_decay=lr_decay, ema=ema, seed=seed,
               save_every=save_every, progress=progress)


def main(argv: list[str] | None = None) -> int:
    pre = argparse.ArgumentParser(add_help=False)
    pre.add_argument("--kind", choices=list(KINDS), default="arm-diffusion")
    kind = pre.parse_known_args(argv)[0].kind
    config_cls = KINDS[kind][0]
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--kind", choices=list(KINDS), default="arm-diffusion", help="which model to train")
    ap.add_argument("--scenes", required=True, help="a clutter-make dataset (its train split is used)")
    ap.add_argument("--out", required=True, help="checkpoint path (reruns resume)")
    ap.add_argument("--max-scenes", type=int, default=None, help="the first N training scenes only")
    ap.add_argument("--steps", type=int, default=FOREVER, help="stop after this many steps")
    ap.add_argument("--minutes", type=float, default=30.0, help="stop after this much wall clock")
    ap.add_argument("--batch", type=int, default=64)
    ap.add_argument("--scenes-per-batch", type=int, default=8)
    ap.add_argument("--lr", type=float, default=3e-4)
    ap.add_argument("--lr-decay", choices=("none", "cosine"), default="none",
                    help="cosine: decay the rate to 0 over --steps")
    ap.add_argument("--ema", type=float, default=0.0, help="weight-average decay (0: off; e.g. 0.999)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--save-every", type=int, default=250)
    ap.add_argument("--quiet", action="store_true")
    for f in fields(config_cls):
        kw = {"action": argparse.BooleanOptionalAction} if isinstance(f.default, bool) else {"type": type(f.default)}
        ap.add_argument(f"--{f.name.replace('_', '-')}", default=f.default, **kw)
    args = ap.parse_args(argv)
    for name in ("steps", "batch", "scenes_per_batch", "save_every"):
        if getattr(args, name) < 1:
            ap.error(f"--{name.replace('_', '-')} must be at least 1")
    if not args.minutes > 0 or not args.lr > 0:
        ap.error("--minutes and --lr must be positive")
    if not 0.0 <= args.ema < 1.0:
        ap.error("--ema must lie in [0, 1)")
    if args.lr_decay == "cosine" and args.steps >= FOREVER:
        ap.error("--lr-decay cosine needs --steps")
    try:
        config = config_cls(**{f.name: getattr(args, f.name) for f in fields(config_cls)})
        report = train(args.scenes, args.out, config, args.steps, args.minutes, args.batch, args.lr, args.seed,
                       args.save_every, not args.quiet,
                       command=" ".join(["python -m policies.arm.train", *(sys.argv[1:] if argv is None else argv)]),
                       scenes_per_batch=args.scenes_per_batch, lr_decay=args.lr_decay, ema=args.ema,
                       max_scenes=args.max_scenes)
    except (checkpoint.CheckpointError, DatasetError, ValueError) as e:
        print(f"policies.arm.train: error: {' '.join(str(e).split())}", file=sys.stderr)
        return 2
    print(report)
    return 0


if __name__ == "__main__":
    sys.exit(main())
