"""The checkpoints shipped in ``policies/checkpoints/`` and their tuned settings.

``defaults.json`` beside them records, for each generator, its checkpoint file and the
settings chosen by ``scripts/tune_generators.py`` on a slice of the training objects (the
diffusion model's guidance scale and window, the cVAE's adaptation steps), with the commands
that made them.

The factories ``diffusion``, ``diffusion_no_guidance``, ``cvae`` and ``cvae_tta`` return the
shipped generators as TensorDict modules for ``GraspEnv``:

    harness grasp-eval --policy policies.shipped:diffusion --objects test --n-per-object 64 --out R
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


SETTINGS = {"diffusion": ("guidance", "window", "clip", "form", "dims", "attraction", "self_penetration", "penetration",
                          "rank", "refine_steps", "refine_lr"),
            "cvae": ("tta_steps",)}


def settings(generator: str) -> dict:
    """The tuned keyword arguments of the generator's class (``DiffusionGenerator``,
    ``CVAEGenerator``), from ``defaults.json``; empty when nothing is tuned."""
    d = defaults().get(generator, {})
    return {k: tuple(v) if isinstance(v, list) else v for k, v in d.items() if k in SETTINGS[generator]}


AFTER_SAMPLING = ("rank", "refine_steps", "refine_lr")  # policies.refine's steps, on the guided samples


def guidance_settings() -> dict:
    """The shipped diffusion settings without ranking and refinement: the guided sampler alone."""
    return {k: v for k, v in settings("diffusion").items() if k not in AFTER_SAMPLING}


def default_checkpoint(generator: str) -> str:
    path = ROOT / FILES[generator]
    if not path.exists():
        raise CheckpointError(f"no {generator} checkpoint is shipped yet ({path}); train one with "
                              "python -m policies.train and pass --checkpoint")
    return str(path)


def diffusion():
    """The shipped diffusion generator, guided at its tuned settings, as a GraspEnv module."""
    from policies.generate import DiffusionGenerator, GeneratorModule

    return GeneratorModule(DiffusionGenerator(default_checkpoint("diffusion"), **settings("diffusion")))


def diffusion_no_guidance():
    from policies.generate import DiffusionGenerator, GeneratorModule

    return GeneratorModule(DiffusionGenerator(default_checkpoint("diffusion")))


def cvae():
    from policies.generate import CVAEGenerator, GeneratorModule

    return GeneratorModule(CVAEGenerator(default_checkpoint("cvae")))


def cvae_tta():
    from policies.generate import CVAEGenerator, GeneratorModule

    return GeneratorModule(CVAEGenerator(default_checkpoint("cvae"), **settings("cvae")))
