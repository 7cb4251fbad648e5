"""Training the navigation planners on expert paths: seeded, resumable, with a progress bar and a loss log.

    python -m policies.nav.train --kind nav-diffusion --scenes data/nav --out CKPT [--minutes 25] [--steps N]
    python -m policies.nav.train --kind nav-bc --scenes data/nav --out CKPT

Windows of the training split's expert paths (``policies.nav.data``) minus the last
``--val-scenes`` training scenes, kept for tuning; Adam on the model's loss (eps-prediction
with the history held clean, or the next step's mean-squared error for BC), through the shared
loop of ``policies.common.train_loop`` (rate decay, weight average, resumable checkpoint, CSV log).
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import fields
from pathlib import Path

import torch

from harness.api import NavDatasetError, nav_scene_ids
from policies.common import checkpoint
from policies.common.train_loop import FOREVER, Run, check_schedule, fit
from policies.nav.data import NavPaths
from policies.nav.models import KINDS


def train_scenes(scenes: str | Path, val_scenes: int) -> tuple[list[int], list[int]]:
    """The training split without its last ``val_scenes`` scenes, and those (the validation scenes)."""
    ids = nav_scene_ids(scenes, "train")
    if not 0 <= val_scenes < len(ids):
        raise NavDatasetError(f"--val-scenes {val_scenes}: the training split has {len(ids)} scenes")
    return ids[:len(ids) - val_scenes], ids[len(ids) - val_scenes:]


def train(kind: str, scenes: str | Path, out: str | Path, config=None, steps: int = FOREVER, minutes: float = 25.0,
          batch: int = 64, lr: float = 5e-4, seed: int = 0, save_every: int = 250, progress: bool = True,
          command: str = "", lr_decay: str = "none", ema: float = 0.0, val_scenes: int = 6) -> dict:
    check_schedule(steps, lr_decay, ema)
    config_cls, model_cls = KINDS[kind]
    config = config or config_cls()
    torch.manual_seed(seed)
    train_ids, val_ids = train_scenes(scenes, val_scenes)
    data = NavPaths.load(scenes, scenes=train_ids)
    stats = data.stats()
    model = model_cls(config, stats["step_std"].numpy(), stats["first_std"].numpy())
    fixed = (1, model.horizon - 1) if kind == "nav-diffusion" else (config.history, config.history)

    def batch_loss(gen: torch.Generator) -> torch.Tensor:
        traj, goal, k, maps = data.batch(batch, gen, model.horizon, fixed, config.view)
        return model.loss(traj, goal, k, maps, gen)

    options = {"lr": lr, "batch": batch, "lr_decay": lr_decay, "ema": ema,
               "decay_steps": steps if lr_decay == "cosine" else None, "val_scenes": val_scenes}
    run = Run(Path(out), kind, config.to_dict(), data.sha256, options,
              meta={**stats, "command": command, "n_train": data.n_paths, "scenes": str(scenes),
                    "train_scenes": train_ids, "val_scenes": val_ids})
    return fit(model, batch_loss, run, steps=steps, minutes=minutes, lr=lr, lr_decay=lr_decay, ema=ema, seed=seed,
               save_every=save_every, progress=progress)


def _flag(text: str) -> bool:
    """A yes/no option's value: 1/true/yes or 0/false/no."""
    if text.lower() in ("1", "true", "yes"):
        return True
    if text.lower() in ("0", "false", "no"):
        return False
    raise argparse.ArgumentTypeError(f"{text!r} is not a yes/no value (use 1 or 0)")


def main(argv: list[str] | None = None) -> int:
    pre = argparse.ArgumentParser(add_help=False)
    pre.add_argument("--kind", choices=list(KINDS), default="nav-diffusion")
    kind = pre.parse_known_args(argv)[0].kind
    config_cls = KINDS[kind][0]
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--kind", choices=list(KINDS), default="nav-diffusion", help="which model to train")
    ap.add_argument("--scenes", required=True, help="a nav-make dataset (its train split is used)")
    ap.add_argument("--out", required=True, help="checkpoint path (reruns resume)")
    ap.add_argument("--val-scenes", type=int, default=6, help="the last N training scenes, held out for tuning")
    ap.add_argument("--steps", type=int, default=FOREVER)
    ap.add_argument("--minutes", type=float, default=25.0)
    ap.add_argument("--batch", type=int, default=64)
    ap.add_argument("--lr", type=float, default=5e-4)
    ap.add_argument("--lr-decay", choices=("none", "cosine"), default="none")
    ap.add_argument("--ema", type=float, default=0.0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--save-every", type=int, default=250)
    ap.add_argument("--quiet", action="store_true")
    for f in fields(config_cls):
        ap.add_argument(f"--{f.name.replace('_', '-')}", default=f.default,
                        type=_flag if isinstance(f.default, bool) else type(f.default))
    args = ap.parse_args(argv)
    for name in ("steps", "batch", "save_every"):
        if getattr(args, name) < 1:
            ap.error(f"--{name.replace('_', '-')} must be at least 1")
    if args.lr_decay == "cosine" and args.steps >= FOREVER:
        ap.error("--lr-decay cosine needs --steps")
    try:
        config = config_cls(**{f.name: getattr(args, f.name) for f in fields(config_cls)})
        report = train(kind, args.scenes, args.out, config, args.steps, args.minutes, args.batch, args.lr, args.seed,
                       args.save_every, not args.quiet,
                       command=" ".join(["python -m policies.nav.train", *(sys.argv[1:] if argv is None else argv)]),
                       lr_decay=args.lr_decay, ema=args.ema, val_scenes=args.val_scenes)
    except (checkpoint.CheckpointError, NavDatasetError, ValueError) as e:
        print(f"policies.nav.train: error: {' '.join(str(e).split())}", file=sys.stderr)
        return 2
    print(report)
    return 0


if __name__ == "__main__":
    sys.exit(main())
