"""The training loop every learned model here shares: Adam, an optional cosine-decayed rate and
weight average, a resumable checkpoint, a progress bar and a CSV loss log.

    fit(model, batch_loss, run, ...)  ->  report

``batch_loss(generator) -> loss`` draws one batch with the loop's generator and returns the
model's loss on it; the loop owns everything else:

- the rate: lr_k = lr * (1 + cos(pi k / steps)) / 2 with ``lr_decay="cosine"``, else lr;
- the average, with ``ema`` d > 0: w_ema <- d w_ema + (1 - d) w after each step
  (``torch.optim.swa_utils``); the checkpoint's ``model`` is then the average and the raw
  weights are kept as training state (``raw_model``, ``ema_n``);
- the checkpoint (``policies.common.checkpoint``), written every ``save_every`` steps and at the end,
  with the optimizer and generator states, the step and the losses; when ``run.out`` exists
  the loop resumes from it, and refuses a shipped checkpoint (no optimizer state), other data
  (``run.data_sha256``), another configuration or other options;
- the log ``OUT.log.csv`` (step, loss, seconds), appended to on a resume.

Training stops at ``steps`` or after ``minutes`` of wall clock, whichever comes first. The
caller seeds torch and builds the model before calling, so a run repeats exactly.
"""

from __future__ import annotations

import csv
import math
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
from torch.optim.swa_utils import AveragedModel, get_ema_multi_avg_fn
from tqdm import tqdm

from policies.common import checkpoint

FOREVER = 10**9  # steps: no step limit, only the wall clock


def check_schedule(steps: int, lr_decay: str, ema: float) -> None:
    """One-line errors for a rate decay or weight average that cannot run."""
    if lr_decay not in ("none", "cosine"):
        raise ValueError(f"lr_decay must be 'none' or 'cosine', not {lr_decay!r}")
    if lr_decay == "cosine" and steps >= FOREVER:
        raise ValueError("lr_decay 'cosine' needs a finite number of steps")
    if not 0.0 <= ema < 1.0:
        raise ValueError(f"ema must lie in [0, 1), not {ema}")


@dataclass
class Run:
    """What a checkpoint records beside the weights, and how to read it back."""

    out: Path
    kind: str
    config: dict
    data_sha256: str
    options: dict  # training options; a resume with others is refused
    meta: dict = field(default_factory=dict)  # stats, data description, command: saved as given
    load: Callable[[Path], dict] | None = None  # checkpoint.load with the kind's checks (default: by kind)
    legacy_options: dict | None = None  # the options of a checkpoint saved before it recorded them
    legacy_config: dict | None = None  # config fields added since, with the value older checkpoints meant


def fit(model: torch.nn.Module, batch_loss: Callable[[torch.Generator], torch.Tensor], run: Run, *,
        steps: int = FOREVER, minutes: float = 30.0, lr: float = 3e-4, lr_decay: str = "none", ema: float = 0.0,
        seed: int = 0, save_every: int = 250, progress: bool = True) -> dict:
    check_schedule(steps, lr_decay, ema)
    out = Path(run.out)
    opt = torch.optim.Adam(model.parameters(), lr=lr)
    averaged = AveragedModel(model, multi_avg_fn=get_ema_multi_avg_fn(ema), use_buffers=True) if ema else None
    gen = torch.Generator().manual_seed(seed)
    step, losses = 0, []
    if out.exists():
        ck = run.load(out) if run.load is not None else checkpoint.load(out, run.kind)
        if "optimizer" not in ck:
            raise checkpoint.CheckpointError(f"{out} is a shipped checkpoint (no optimizer state) and cannot be "
                                             "resumed; use another --out")
        if ck["data_sha256"] != run.data_sha256 or {**(run.legacy_config or {}), **ck["config"]} != run.config:
            raise checkpoint.CheckpointError(f"{out} was trained on other data or another configuration; "
                                             "use another --out")
        before = ck.get("options", run.legacy_options)
        if before != run.options:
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
            "model": averaged.module.state_dict(), "raw_model": model.state_dict(), "ema_n": int(averaged.n_averaged)}
        checkpoint.save(out, {"kind": run.kind, "config": run.config, **run.meta, **weights,
                              "optimizer": opt.state_dict(), "generator": gen.get_state(), "step": step,
                              "losses": losses, "data_sha256": run.data_sha256, "options": run.options})

    t0 = time.perf_counter()
    new_log = not log.exists() or step == 0
    with open(log, "w" if new_log else "a", newline="") as f, \
            tqdm(total=steps if steps < FOREVER else None, initial=step, desc=f"train {run.kind}",
                 disable=not progress, file=sys.stderr) as bar:
        w = csv.writer(f)
        if new_log:
            w.writerow(["step", "loss", "seconds"])
        model.train()
        while step < steps and time.perf_counter() - t0 < minutes * 60:
            if lr_decay == "cosine":
                for g in opt.param_groups:
                    g["lr"] = lr * 0.5 * (1.0 + math.cos(math.pi * step / steps))
            loss = batch_loss(gen)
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
