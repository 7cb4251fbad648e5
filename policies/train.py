"""Training the grasp generators: seeded, resumable, with a progress bar and a loss log.

    python -m policies.train --kind grasp-diffusion --data data/shadow_train.npz --out CKPT \
        [--minutes 30] [--steps N] [--batch 128] [--lr 2e-4] [--lr-decay none|cosine] [--ema 0.999]
        [--schedule cosine] [--seed 0]
    python -m policies.train --kind grasp-cvae --data data/shadow_train.npz --out CKPT [--beta 0.01]

Adam on the model's loss (eps-prediction for the diffusion model, the beta-weighted ELBO for the cVAE),
TensorDict batches of data-engine grasps, a few objects per batch, each encoded once.
``--lr-decay cosine`` lowers the rate as lr_k = lr * (1 + cos(pi k / steps)) / 2 over ``--steps``.
``--ema d`` keeps an exponential moving average of the weights, w_ema <- d w_ema + (1 - d) w
after each step (``torch.optim.swa_utils``); the checkpoint's ``model`` is then the average,
which sampling uses, and the raw weights are kept as training state. The checkpoint
(``policies.checkpoint``) is written every ``--save-every`` steps and at the end; running the
same command again resumes from it (the same data, configuration and options, or it refuses). Losses go to ``OUT.log.csv``: step, loss,
seconds. Training stops at ``--steps`` or after ``--minutes`` of wall clock, whichever
comes first.
"""

from __future__ import annotations

import argparse
import csv
import math
import sys
import time
from dataclasses import fields
from pathlib import Path

import torch
from torch.optim.swa_utils import AveragedModel, get_ema_multi_avg_fn
from tqdm import tqdm

from harness.api import InputError, hand_description
from policies import checkpoint
from policies.data import GraspData
from policies.cvae import CVAEConfig, GraspCVAE
from policies.grasp_diffusion import DiffusionConfig, GraspDiffusion

KIND = "grasp-diffusion"
KINDS = {"grasp-diffusion": (DiffusionConfig, GraspDiffusion), "grasp-cvae": (CVAEConfig, GraspCVAE)}


def build(ck: dict):
    """The model of a checkpoint, its weights loaded."""
    config_cls, model_cls = KINDS[ck["kind"]]
    try:
        model = model_cls(config_cls(**ck["config"]), ck["hand"], ck["mean"].numpy(), ck["std"].numpy(),
                          ck["limits"].numpy())
        model.load_state_dict(ck["model"])
    except (KeyError, TypeError, RuntimeError, AttributeError) as e:
        raise checkpoint.CheckpointError(f"the {ck['kind']} checkpoint does not fit its model: {type(e).__name__}: "
                                         f"{' '.join(str(e).split())[:200]}") from None
    return model.eval()


def train(data_path: str | Path, out: str | Path, config=DiffusionConfig(), steps: int = 10**9,
          minutes: float = 30.0, batch: int = 128, lr: float = 2e-4, seed: int = 0, save_every: int = 500,
          progress: bool = True, command: str = "", objects_per_batch: int = 8, lr_decay: str = "none",
          ema: float = 0.0) -> dict:
    if lr_decay not in ("none", "cosine"):
        raise ValueError(f"lr_decay must be 'none' or 'cosine', not {lr_decay!r}")
    if lr_decay == "cosine" and steps >= 10**9:
        raise ValueError("lr_decay 'cosine' needs a finite number of steps")
    if not 0.0 <= ema < 1.0:
        raise ValueError(f"ema must lie in [0, 1), not {ema}")
    options = {"lr": lr, "batch": batch, "objects_per_batch": objects_per_batch, "lr_decay": lr_decay, "ema": ema,
               "decay_steps": steps if lr_decay == "cosine" else None}
    torch.manual_seed(seed)
    out = Path(out)
    data = GraspData.load(data_path, config.n_points)
    hand = hand_description(data.hand)
    mean, std = data.grasps.mean(0), data.grasps.std(0)
    kind = next(k for k, (c, _) in KINDS.items() if isinstance(config, c))
    model = KINDS[kind][1](config, data.hand, mean.numpy(), std.numpy(), hand.joint_limits)
    groups = [model.group(c) for c in data.clouds]  # the token centres of each object, once
    opt = torch.optim.Adam(model.parameters(), lr=lr)
    averaged = AveragedModel(model, multi_avg_fn=get_ema_multi_avg_fn(ema), use_buffers=True) if ema else None
    gen = torch.Generator().manual_seed(seed)
    step, losses = 0, []
    if out.exists():
        ck = checkpoint.load(out, kind, data.hand)
        if "optimizer" not in ck:
            raise checkpoint.CheckpointError(f"{out} is a shipped checkpoint (no optimizer state) and cannot be "
                                             "resumed; use another --out")
        if ck["data_sha256"] != data.sha256 or ck["config"] != config.to_dict():
            raise checkpoint.CheckpointError(f"{out} was trained on other data or another configuration; "
                                             "use another --out")
        before = ck.get("options", {**options, "lr_decay": "none", "ema": 0.0, "decay_steps": None})
        if before != options:
            raise checkpoint.CheckpointError(f"{out} was trained with other options ({before}); "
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
            "model": averaged.module.state_dict(), "raw_model": model.state_dict(),
            "ema_n": int(averaged.n_averaged)}
        checkpoint.save(out, {"kind": kind, "hand": data.hand, "config": config.to_dict(), "mean": mean, "std": std,
                              "limits": torch.as_tensor(hand.joint_limits, dtype=torch.float32),
                              **weights, "optimizer": opt.state_dict(), "generator": gen.get_state(),
                              "step": step, "losses": losses, "data_sha256": data.sha256, "command": command,
                              "n_train": len(data.grasps), "objects": data.objects, "options": options})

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
            td, clouds, chosen = data.batch(batch, gen, objects_per_batch)
            loss = model.loss(td["grasp"], td["object_index"], clouds, gen, [groups[k] for k in chosen.tolist()])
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
            "seconds_this_run": round(time.perf_counter() - t0, 1), "log": str(log)}


def main(argv: list[str] | None = None) -> int:
    pre = argparse.ArgumentParser(add_help=False)
    pre.add_argument("--kind", choices=list(KINDS), default=KIND)
    kind = pre.parse_known_args(argv)[0].kind
    config_cls = KINDS[kind][0]
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--kind", choices=list(KINDS), default=KIND, help="which model to train")
    ap.add_argument("--data", required=True, help="a data-engine grasp file")
    ap.add_argument("--out", required=True, help="checkpoint path (reruns resume)")
    ap.add_argument("--steps", type=int, default=10**9, help="stop after this many steps")
    ap.add_argument("--minutes", type=float, default=30.0, help="stop after this much wall clock")
    ap.add_argument("--batch", type=int, default=128)
    ap.add_argument("--objects-per-batch", type=int, default=8)
    ap.add_argument("--lr", type=float, default=2e-4)
    ap.add_argument("--lr-decay", choices=("none", "cosine"), default="none",
                    help="cosine: decay the rate to 0 over --steps")
    ap.add_argument("--ema", type=float, default=0.0, help="weight-average decay (0: off; e.g. 0.999)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--save-every", type=int, default=500)
    ap.add_argument("--quiet", action="store_true")
    for f in fields(config_cls):
        ap.add_argument(f"--{f.name.replace('_', '-')}", type=type(f.default), default=f.default)
    args = ap.parse_args(argv)
    for name in ("steps", "batch", "objects_per_batch", "save_every"):
        if getattr(args, name) < 1:
            ap.error(f"--{name.replace('_', '-')} must be at least 1")
    if not args.minutes > 0 or not args.lr > 0:
        ap.error("--minutes and --lr must be positive")
    if not 0.0 <= args.ema < 1.0:
        ap.error("--ema must lie in [0, 1)")
    if args.lr_decay == "cosine" and args.steps >= 10**9:
        ap.error("--lr-decay cosine needs --steps")
    config = config_cls(**{f.name: getattr(args, f.name) for f in fields(config_cls)})
    try:
        report = train(args.data, args.out, config, args.steps, args.minutes, args.batch, args.lr, args.seed,
                       args.save_every, not args.quiet, command=" ".join(["python -m policies.train", *(sys.argv[1:] if argv is None else argv)]),
                       objects_per_batch=args.objects_per_batch, lr_decay=args.lr_decay, ema=args.ema)
    except (checkpoint.CheckpointError, InputError, ValueError) as e:
        print(f"policies.train: error: {' '.join(str(e).split())}", file=sys.stderr)
        return 2
    print(report)
    return 0


if __name__ == "__main__":
    sys.exit(main())
