"""Checkpoints of the generators: one file, loadable with ``torch.load(weights_only=True)``.

A checkpoint is a dict of tensors and plain Python values: ``kind`` (which model),
``version``, ``hand``, ``config``, the normalisation ``mean``/``std`` and joint ``limits``,
the ``model`` state (the weight average when training kept one, ``--ema``), the training
``options`` (rate, its decay, the average's decay), and for resuming the ``optimizer`` state,
the generator state, the ``step`` and, with an average, the raw weights (``raw_model``) and
the average's count (``ema_n``); with the training ``command``, the data file's SHA-256 and
the losses so far.

``ship`` writes the copy that goes in the repository: the same, without the training-only
state (it cannot be resumed, only sampled), the losses thinned to every 10th.
"""

from __future__ import annotations

import os
from pathlib import Path

import torch

from harness.api import HarnessError

VERSION = 1


class CheckpointError(HarnessError, ValueError):
    """A checkpoint that cannot be used (the CLI exits 2 with its one-line message)."""


def save(path: str | Path, payload: dict) -> None:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    torch.save({"version": VERSION, **payload}, tmp)
    os.replace(tmp, path)


def load(path: str | Path, kind: str, hand: str | None = None) -> dict:
    """The checkpoint at ``path``, checked to be a ``kind`` model (for ``hand``, if given)."""
    try:
        ck = torch.load(path, map_location="cpu", weights_only=True)
    except FileNotFoundError:
        raise CheckpointError(f"checkpoint {str(path)!r} does not exist") from None
    except Exception as e:  # noqa: BLE001 - a truncated or foreign file fails in many ways
        raise CheckpointError(f"checkpoint {str(path)!r} cannot be read: {type(e).__name__}: "
                              f"{' '.join(str(e).split())[:200]}") from None
    if not isinstance(ck, dict) or "kind" not in ck:
        raise CheckpointError(f"checkpoint {str(path)!r} is not a harness generator checkpoint")
    if ck["kind"] != kind:
        raise CheckpointError(f"checkpoint {str(path)!r} holds a {ck['kind']!r} model, not {kind!r}")
    if ck.get("version") != VERSION:
        raise CheckpointError(f"checkpoint {str(path)!r} has version {ck.get('version')}, expected {VERSION}")
    if hand is not None and ck.get("hand") != hand:
        raise CheckpointError(f"checkpoint {str(path)!r} is for hand {ck.get('hand')!r}, not {hand!r}")
    return ck


def build(ck: dict, models: dict, *entries: str):
    """The model of a checkpoint, its weights loaded, in eval mode.

    ``models[ck["kind"]]`` is (config class, model class); the model is made as
    ``model_cls(config_cls(**ck["config"]), *values)``, the values being the checkpoint's
    ``entries`` in order (a string as it is, a tensor as a NumPy array)."""
    config_cls, model_cls = models[ck["kind"]]
    try:
        values = [ck[k] if isinstance(ck[k], str) else ck[k].numpy() for k in entries]
        model = model_cls(config_cls(**ck["config"]), *values)
        model.load_state_dict(ck["model"])
    except (KeyError, TypeError, RuntimeError, AttributeError, ValueError) as e:
        raise CheckpointError(f"the {ck['kind']} checkpoint does not fit its model: {type(e).__name__}: "
                              f"{' '.join(str(e).split())[:200]}") from None
    return model.eval()


TRAINING_ONLY = ("optimizer", "generator", "raw_model", "ema_n")


def ship(src: str | Path, dst: str | Path, kind: str) -> dict:
    """Write ``src`` without its training-only state to ``dst``; return what was kept."""
    ck = load(src, kind)
    kept = {k: v for k, v in ck.items() if k not in TRAINING_ONLY and k != "version"}
    kept["losses"] = list(ck["losses"])[::10]
    kept["shipped_from"] = str(src)
    save(dst, kept)
    return kept
