"""Training the grasp generators: seeded, resumable, with a progress bar and a loss log.

    python -m policies.grasp.train --kind grasp-diffusion --data data/shadow_train.npz --out CKPT \
        [--minutes 30] [--steps N] [--batch 128] [--lr 2e-4] [--lr-decay none|cosine] [--ema 0.999]
        [--schedule cosine] [--seed 0]
    python -m policies.grasp.train --kind grasp-cvae --data data/shadow_train.npz --out CKPT [--beta 0.01]

Adam on the model's loss (eps-prediction for the diffusion model, the beta-weighted ELBO for the cVAE),
TensorDict batches of data-engine grasps, a few objects per batch, each encoded once.
``--lr-decay cosine`` lowers the rate as lr_k = lr * (1 + cos(pi k / steps)) / 2 over ``--steps``;
``--ema d`` keeps an exponential moving average of the weights, which sampling uses. The rate,
the average, the checkpoint (written every ``--save-every`` steps and at the end; the same
command resumes from it, and refuses other data, configuration or options) and the loss log
``OUT.log.csv`` are the shared loop of ``policies.common.train_loop``. Training stops at ``--steps`` or
after ``--minutes`` of wall clock, whichever comes first.
"""

from __future__ import annotations

import argparse
import math
import sys
from dataclasses import fields
from pathlib import Path

import torch

from harness.api import InputError, hand_description
from policies.common import checkpoint
from policies.common.diffusion import SCHEDULES
from policies.common.train_loop import FOREVER, Run, check_schedule, fit
from policies.grasp.data import GraspData
from policies.grasp.grasp_diffusion import FRAMES, DiffusionConfig
from policies.grasp.models import KIND, KINDS


def train(data_path: str | Path, out: str | Path, config=DiffusionConfig(), steps: int = FOREVER,
          minutes: float = 30.0, batch: int = 128, lr: float = 2e-4, seed: int = 0, save_every: int = 500,
          progress: bool = True, command: str = "", objects_per_batch: int = 8, lr_decay: str = "none",
          ema: float = 0.0, physics: dict | None = None) -> dict:
    """``physics``: {"t_max", "w_pen", "w_contact", "points"} adds ``policies.grasp.physics_loss``'s
    terms (diffusion only), with ``points`` hand surface points."""
    check_schedule(steps, lr_decay, ema)
    options = {"lr": lr, "batch": batch, "objects_per_batch": objects_per_batch, "lr_decay": lr_decay, "ema": ema,
               "decay_steps": steps if lr_decay == "cosine" else None}
    if physics:
        if not isinstance(config, DiffusionConfig):
            raise ValueError("the physics-aware terms are for the diffusion model")
        options["physics"] = dict(physics)
    torch.manual_seed(seed)
    data = GraspData.load(data_path, config.n_points)
    if getattr(config, "frame", "object") == "principal":
        data = data.in_principal_frames()
    hand = hand_description(data.hand)
    stat_rows = data.augmented_grasps()
    mean, std = stat_rows.mean(0), stat_rows.std(0)
    kind = next(k for k, (c, _) in KINDS.items() if isinstance(config, c))
    model = KINDS[kind][1](config, data.hand, mean.numpy(), std.numpy(), hand.joint_limits)
    groups = [model.group(c) for c in data.clouds]  # the token centres of each object, once
    terms = None
    if physics:
        from policies.common.kinematics import HandKinematics
        from policies.grasp.physics_loss import PhysicsLoss

        fk = HandKinematics(hand_description(data.hand, int(physics["points"])), dtype=torch.float32)
        terms = PhysicsLoss(fk, data.clouds, int(physics["t_max"]), float(physics["w_pen"]), float(physics["w_contact"]))

    def batch_loss(gen: torch.Generator) -> torch.Tensor:
        td, clouds, chosen = data.batch(batch, gen, objects_per_batch)
        grasps, batch_groups, turned = td["grasp"], [groups[k] for k in chosen.tolist()], None
        if data.ambiguities is not None:
            grasps, clouds, batch_groups, turned = data.augment(grasps, td["object_index"], clouds, chosen,
                                                                batch_groups, gen)
        extra = {"physics": terms.for_batch(chosen, turned)} if terms is not None else {}
        return model.loss(grasps, td["object_index"], clouds, gen, batch_groups, **extra)

    run = Run(Path(out), kind, config.to_dict(), data.sha256, options,
              meta={"hand": data.hand, "mean": mean, "std": std,
                    "limits": torch.as_tensor(hand.joint_limits, dtype=torch.float32), "command": command,
                    "n_train": len(data.grasps), "objects": data.objects},
              load=lambda path: checkpoint.load(path, kind, data.hand),
              legacy_options={**options, "lr_decay": "none", "ema": 0.0, "decay_steps": None},
              legacy_config={"frame": "object"} if kind == KIND else None)
    return fit(model, batch_loss, run, steps=steps, minutes=minutes, lr=lr, lr_decay=lr_decay, ema=ema, seed=seed,
               save_every=save_every, progress=progress)


def main(argv: list[str] | None = None) -> int:
    pre = argparse.ArgumentParser(add_help=False)
    pre.add_argument("--kind", choices=list(KINDS), default=KIND)
    kind = pre.parse_known_args(argv)[0].kind
    config_cls = KINDS[kind][0]
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--kind", choices=list(KINDS), default=KIND, help="which model to train")
    ap.add_argument("--data", required=True, help="a data-engine grasp file")
    ap.add_argument("--out", required=True, help="checkpoint path (reruns resume)")
    ap.add_argument("--steps", type=int, default=FOREVER, help="stop after this many steps")
    ap.add_argument("--minutes", type=float, default=30.0, help="stop after this much wall clock")
    ap.add_argument("--batch", type=int, default=128)
    ap.add_argument("--objects-per-batch", type=int, default=8)
    ap.add_argument("--lr", type=float, default=2e-4)
    ap.add_argument("--lr-decay", choices=("none", "cosine"), default="none",
                    help="cosine: decay the rate to 0 over --steps")
    ap.add_argument("--ema", type=float, default=0.0, help="weight-average decay (0: off; e.g. 0.999)")
    ap.add_argument("--physics", default=None, metavar="T_MAX,W_PEN,W_CONTACT[,POINTS]",
                    help="diffusion only: physics-aware terms on the predicted x0 at t < T_MAX (policies.grasp.physics_loss), "
                         "e.g. 20,1.0,1.0 (256 hand points unless POINTS)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--save-every", type=int, default=500)
    ap.add_argument("--quiet", action="store_true")
    choices = {"frame": FRAMES, "schedule": tuple(SCHEDULES), "mode": ("cross", "concat")}
    for f in fields(config_cls):
        ap.add_argument(f"--{f.name.replace('_', '-')}", type=type(f.default), default=f.default,
                        choices=choices.get(f.name))
    args = ap.parse_args(argv)
    for name in ("steps", "batch", "objects_per_batch", "save_every"):
        if getattr(args, name) < 1:
            ap.error(f"--{name.replace('_', '-')} must be at least 1")
    if not args.minutes > 0 or not args.lr > 0:
        ap.error("--minutes and --lr must be positive")
    if not 0.0 <= args.ema < 1.0:
        ap.error("--ema must lie in [0, 1)")
    if args.lr_decay == "cosine" and args.steps >= FOREVER:
        ap.error("--lr-decay cosine needs --steps")
    physics = None
    if args.physics:
        try:
            vals = [float(v) for v in args.physics.split(",")]
            ints = [vals[0]] + vals[3:]
            if (len(vals) not in (3, 4) or not all(math.isfinite(v) and v >= 0 for v in vals)
                    or any(v != int(v) or v < 1 for v in ints)):
                raise ValueError
        except ValueError:
            ap.error(f"--physics {args.physics!r}: give T_MAX,W_PEN,W_CONTACT[,POINTS]: whole T_MAX and POINTS "
                     "of at least 1, finite weights of at least 0")
        physics = {"t_max": int(vals[0]), "w_pen": vals[1], "w_contact": vals[2],
                   "points": int(vals[3]) if len(vals) == 4 else 256}
    config = config_cls(**{f.name: getattr(args, f.name) for f in fields(config_cls)})
    try:
        report = train(args.data, args.out, config, args.steps, args.minutes, args.batch, args.lr, args.seed,
                       args.save_every, not args.quiet, command=" ".join(["python -m policies.grasp.train", *(sys.argv[1:] if argv is None else argv)]),
                       objects_per_batch=args.objects_per_batch, lr_decay=args.lr_decay, ema=args.ema,
                       physics=physics)
    except (checkpoint.CheckpointError, InputError, ValueError) as e:
        print(f"policies.grasp.train: error: {' '.join(str(e).split())}", file=sys.stderr)
        return 2
    print(report)
    return 0


if __name__ == "__main__":
    sys.exit(main())
