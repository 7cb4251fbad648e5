"""The checkpoints shipped in ``policies/checkpoints/`` and their tuned settings.

``defaults.json`` beside them records, for each generator, its checkpoint file and the
settings chosen on held-out objects (the diffusion model's guidance scale), with the
commands that made them.
"""

from __future__ import annotations

import json
from pathlib import Path

from policies.checkpoint import CheckpointError

ROOT = Path(__file__).resolve().parent / "checkpoints"
FILES = {"diffusion": "grasp_diffusion.pt", "cvae": "grasp_cvae.pt"}


def defaults() -> dict:
    path = ROOT / "defaults.json"
    return json.loads(path.read_text()) if path.exists() else {}


def default_checkpoint(generator: str) -> str:
    path = ROOT / FILES[generator]
    if not path.exists():
        raise CheckpointError(f"no {generator} checkpoint is shipped yet ({path}); train one with "
                              "python -m policies.train and pass --checkpoint")
    return str(path)
