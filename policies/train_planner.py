"""Training the arm planners on expert paths: seeded, resumable, with a progress bar and a loss log.

    python -m policies.train_planner --kind arm-diffusion --scenes data/clutter --out CKPT \\
        [--minutes 30] [--steps N] [--batch 64] [--lr 3e-4] [--lr-decay none|cosine] [--ema 0.999] [--seed 0]
        [--horizon 64] [--width 128] [--layers 4] ...
    python -m policies.train_planner --kind arm-bc --scenes data/clutter --out CKPT [--history 8]

Windows of the training split's expert paths (``policies.plan_data``), a few scenes per batch,
each scene encoded once; Adam on the model's loss (eps-prediction with the history held clean
for the diffusion planner, the next step's mean-squared error for BC). The rate, its cosine
decay, the weight average and the checkpoint (``policies.checkpoint``: written every
``--save-every`` steps and at the end; the same command resumes from it, and refuses other
data, configuration or options) work as in ``policies.train``. Losses go to ``OUT.log.csv``.
"""

from __future__ import annotations

import argparse
import csv
import math
import sys
import time
from dataclasses import fields
from pathlib import Path

import numpy as np
import torch
from torch.optim.swa_utils import AveragedModel, get_ema_multi_avg_fn
from tqdm import tqdm

from harness.api import DatasetError, arm_description
from policies import checkpoint
from policies.bc_planner import BCConfig, BCPolicy
from policies.plan_data import PathData
from policies.trajectory_diffusion import PlannerConfig, TrajectoryDiffusion

KINDS = {"arm-diffusion": (PlannerConfig, TrajectoryDiffusion), "arm-bc": (BCConfig, BCPolicy)}


def _stats(data: PathData) -> dict:
    wp = data.waypoints
    steps = torch.cat([wp[a + 1:b] - wp[a:b - 1] for a, b in zip(data.offsets[:-1].tolist(), data.offsets[1:].tolist())])
    return {"mean": wp.mean(0), "std": wp.std(0), "step_std": steps.std(0),
            "limits": torch.as_tensor(arm_description().joint_limits, dtype=torch.float32)}


def build(ck: dict):
    """The model of a checkpoint, its weights loaded."""
    config_cls, model_cls = KINDS[ck["kind"]]
    try:
        model = model_cls(config_cls(**ck["config"]), ck["mean"].numpy(), ck["std"].numpy(), ck["limits"].numpy(),
                          ck["step_std"].numpy())
        model.load_state_dict(ck["model"])
    except (KeyError, TypeError, RuntimeError, AttributeError, ValueError) as e:
        raise checkpoint.CheckpointError(f"the {ck['kind']} checkpoint does not fit its model: {type(e).__name__}: "
                                         f"{' '.join(str(e).split())[:200]}") from None
    return model.eval()


def train(scenes: str | Path, out: str | Path, config=PlannerConfig(), steps: int = 10**9, minutes: float = 30.0,
          batch: int = 64, lr: float = 3e-4, seed: int = 0, save_every: int = 250, progress: bool = True,
          command: str = "", scenes_per_batch: int = 8, lr_decay: str = "none", ema: float = 0.0,
          max_scenes: int | None = None) -> dict:
    if lr_decay not in ("none", "cosine"):
        raise ValueError(f"lr_decay must be 'none' or 'cosine', not {lr_decay!r}")
    if lr_decay == "cosine" and steps >= 10**9:
        raise ValueError("lr_decay 'cosine' needs a finite number of steps")
    if not 0.0 <= ema < 1.0:
        raise ValueError(f"ema must lie in [0, 1), not {ema}")
    options = {"lr": lr, "batch": batch, "scenes_per_batch": scenes_per_batch, "lr_decay": lr_decay, "ema": ema,
               "decay_steps": steps if lr_decay == "cosine" else None, "max_scenes": max_scenes}
    torch.manual_seed(seed)
    out = Path(out)
    data = PathData.load(scenes, "train", max_scenes)
    kind = next(k for k, (c, _) in KINDS.items() if isinstance(config, c))
    stats = _stats(data)
    model = KINDS[kind][1](config, stats["mean"].numpy(), stats["std"].numpy(), stats["limits"].numpy(),
                           stats["step_std"].numpy())
    groups = [model.group(c) for c in data.clouds]
    opt = torch.optim.Adam(model.parameters(), lr=lr)
    averaged = AveragedModel(model, multi_avg_fn=get_ema_multi_avg_fn(ema), use_buffers=True) if ema else None
    gen = torch.Generator().manual_seed(seed)
    step, losses = 0, []
    if out.exists():
        ck = checkpoint.load(out, kind)
        if "optimizer" not in ck:
            raise checkpoint.CheckpointError(f"{out} is a shipped checkpoint (no optimizer state) and cannot be "
                                             "resumed; use another --out")
        if ck["data_sha256"] != data.sha256 or ck["config"] != config.to_dict():
            raise checkpoint.CheckpointError(f"{out} was trained on other data or another configuration; "
                                             "use another --out")
        if ck["options"] != options:
            raise checkpoint.CheckpointError(f"{out} was trained with other options ({ck['options']}); "
                                             "use another --out")
        if averaged is not None:
            model.load_state_dict(ck["raw_model"])
            averaged.module.load_state_dict(ck["model"])
            averaged.n_averaged.fill_(int(ck["ema_n"]))
        else:
            model.load_state_dict(ck["model"])
        opt.load_state_dict(ck["optimizer"])
        gen.set_state(ck["generator"])
        step, losses = int(ck["step"]), list(ck["losses"])
    log = out.with_name(out.stem + ".log.csv")

    def save() -> None:
        weights = {"model": model.state_dict()} if averaged is None else {
            "model": averaged.module.state_dict(), "raw_model": model.state_dict(), "ema_n": int(averaged.n_averaged)}
        checkpoint.save(out, {"kind": kind, "config": config.to_dict(), **stats, **weights,
                              "optimizer": opt.state_dict(), "generator": gen.get_state(), "step": step,
                              "losses": losses, "data_sha256": data.sha256, "command": command,
                              "n_train": data.n_paths, "scenes": str(scenes), "train_scenes": data.scene_ids,
                              "options": options})

    t0 = time.perf_counter()
    new_log = not log.exists() or step == 0
    with open(log, "w" if new_log else "a", newline="") as f, \
            tqdm(total=steps if steps < 10**9 else None, initial=step, desc=f"train {kind}",
                 disable=not progress, file=sys.stderr) as bar:
        w = csv.writer(f)
        if new_log:
            w.writerow(["step", "loss", "seconds"])
        model.train()
        while step < steps and time.perf_counter() - t0 < minutes * 60:
            if lr_decay == "cosine":
                for g in opt.param_groups:
                    g["lr"] = lr * 0.5 * (1.0 + math.cos(math.pi * step / steps))
            td, clouds, chosen = data.batch(batch, gen, model.horizon, model.fixed_range, scenes_per_batch)
            loss = model.loss(td["traj"], td["goal"], td["k"], td["scene_index"], clouds, gen,
                              [groups[c] for c in chosen.tolist()])
            opt.zero_grad()
            loss.backward()
            opt.step()
            if averaged is not None:
                averaged.update_parameters(model)
            step += 1
            value = loss.item()
            losses.append(value)
            w.writerow([step, f"{value:.6f}", f"{time.perf_counter() - t0:.1f}"])
            bar.update(1)
            bar.set_postfix(loss=f"{value:.4f}")
            if step % save_every == 0:
                f.flush()
                save()
    save()
    return {"out": str(out), "steps": step, "last_loss": losses[-1] if losses else None,
            "mean_last_100": float(np.mean(losses[-100:])) if losses else None,
            "seconds_this_run": round(time.perf_counter() - t0, 1), "log": str(log)}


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
    ap.add_argument("--steps", type=int, default=10**9, help="stop after this many steps")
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
    if args.lr_decay == "cosine" and args.steps >= 10**9:
        ap.error("--lr-decay cosine needs --steps")
    try:
        config = config_cls(**{f.name: getattr(args, f.name) for f in fields(config_cls)})
        report = train(args.scenes, args.out, config, args.steps, args.minutes, args.batch, args.lr, args.seed,
                       args.save_every, not args.quiet,
                       command=" ".join(["python -m policies.train_planner", *(sys.argv[1:] if argv is None else argv)]),
                       scenes_per_batch=args.scenes_per_batch, lr_decay=args.lr_decay, ema=args.ema,
                       max_scenes=args.max_scenes)
    except (checkpoint.CheckpointError, DatasetError, ValueError) as e:
        print(f"policies.train_planner: error: {' '.join(str(e).split())}", file=sys.stderr)
        return 2
    print(report)
    return 0


if __name__ == "__main__":
    sys.exit(main())
