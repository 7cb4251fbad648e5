"""The shipped checkpoints, their tuned settings, and the factories harness's registry names.

``checkpoints/`` holds the trained models (``FILES``); ``checkpoints/defaults.json`` records,
for each, the settings picked on training data (``scripts/tune_generators.py``,
``scripts/select_generator.py``, ``scripts/tune_planner.py``) with the commands that trained
and tuned it. This is the one place that reads either.

The factories are registered in ``pyproject.toml`` (entry points ``harness.generators`` and
``harness.planners``) and return plain objects that harness wraps:

    generators  grasp_diffusion (guided, rank + refine, as tuned), grasp_diffusion_no_guidance,
                grasp_cvae, grasp_cvae_tta (test-time adaptation, as tuned)
    planners    arm_diffusion (guided, as tuned), arm_diffusion_no_guidance, arm_bc
    nav planners nav_diffusion (guided), nav_diffusion_no_guidance, nav_bc

Each takes ``checkpoint`` (default: the shipped file) and keyword arguments that override the
shipped settings, e.g. ``harness grasp-gen --generator diffusion --param rank=1`` or
``harness plan-eval --planner diffusion --param ddim_steps=10``.
"""

from __future__ import annotations

import json
from pathlib import Path

from policies.common.checkpoint import CheckpointError

ROOT = Path(__file__).resolve().parent / "checkpoints"
FILES = {"diffusion": "grasp_diffusion.pt", "cvae": "grasp_cvae.pt",
         "arm_diffusion": "arm_diffusion.pt", "arm_bc": "arm_bc.pt",
         "nav_diffusion": "nav_diffusion.pt", "nav_bc": "nav_bc.pt"}
TRAIN = {"diffusion": "python -m policies.grasp.train", "cvae": "python -m policies.grasp.train",
         "arm_diffusion": "python -m policies.arm.train", "arm_bc": "python -m policies.arm.train",
         "nav_diffusion": "python -m policies.nav.train", "nav_bc": "python -m policies.nav.train"}
SETTINGS = {"diffusion": ("guidance", "window", "clip", "form", "dims", "attraction", "self_penetration", "penetration",
                          "rank", "refine_steps", "refine_lr"),
            "cvae": ("tta_steps",)}
AFTER_SAMPLING = ("rank", "refine_steps", "refine_lr")  # the steps after the guided sampler (policies.grasp.refine)


def defaults() -> dict:
    path = ROOT / "defaults.json"
    return json.loads(path.read_text()) if path.exists() else {}


def _tuples(d: dict) -> dict:
    return {k: tuple(v) if isinstance(v, list) else v for k, v in d.items()}


def settings(model: str) -> dict:
    """The tuned keyword arguments of a shipped model's class, from ``defaults.json``; empty when
    nothing is tuned. ``model``: ``diffusion``, ``cvae`` (grasps), ``arm_diffusion``, ``arm_bc``."""
    d = defaults().get(model, {})
    if model.startswith(("arm_", "nav_")):
        return _tuples(d.get("settings", {}))
    return _tuples({k: v for k, v in d.items() if k in SETTINGS[model]})


def guidance_settings() -> dict:
    """The shipped grasp diffusion settings without ranking and refinement: the guided sampler alone."""
    return {k: v for k, v in settings("diffusion").items() if k not in AFTER_SAMPLING}


def default_checkpoint(model: str) -> str:
    """The shipped checkpoint file of ``model`` (a key of ``FILES``)."""
    path = ROOT / FILES[model]
    if not path.exists():
        raise CheckpointError(f"no {model} checkpoint is shipped yet ({path}); train one with {TRAIN[model]} "
                              "and pass --checkpoint")
    return str(path)


def is_shipped(model: str) -> bool:
    return (ROOT / FILES[model]).exists()


def grasp_diffusion(checkpoint: str | None = None, **overrides):
    """The grasp diffusion generator at its shipped settings (guided, ranked, refined)."""
    from policies.grasp.generate import DiffusionGenerator

    return DiffusionGenerator(checkpoint or default_checkpoint("diffusion"), **{**settings("diffusion"), **overrides})


def grasp_diffusion_no_guidance(checkpoint: str | None = None, **overrides):
    """The grasp diffusion model alone: no guidance, no ranking, no refinement."""
    from policies.grasp.generate import DiffusionGenerator

    return DiffusionGenerator(checkpoint or default_checkpoint("diffusion"), **overrides)


def grasp_cvae(checkpoint: str | None = None, **overrides):
    """The cVAE baseline, plain (no test-time adaptation unless ``tta_steps`` is given)."""
    from policies.grasp.generate import CVAEGenerator

    return CVAEGenerator(checkpoint or default_checkpoint("cvae"), **overrides)


def grasp_cvae_tta(checkpoint: str | None = None, **overrides):
    """The cVAE baseline with test-time adaptation at its tuned number of steps."""
    from policies.grasp.generate import CVAEGenerator

    return CVAEGenerator(checkpoint or default_checkpoint("cvae"), **{**settings("cvae"), **overrides})


def arm_diffusion(checkpoint: str | None = None, **overrides):
    """The trajectory diffusion planner at its shipped settings (planning by inpainting, guided)."""
    from policies.arm.plan import DiffusionPlanner

    return DiffusionPlanner(checkpoint or default_checkpoint("arm_diffusion"), **{**settings("arm_diffusion"), **overrides})


def arm_diffusion_no_guidance(checkpoint: str | None = None, **overrides):
    """The trajectory diffusion planner with its guidance off (the model alone)."""
    from policies.arm.plan import DiffusionPlanner

    return DiffusionPlanner(checkpoint or default_checkpoint("arm_diffusion"),
                            **{**settings("arm_diffusion"), "planning_scale": 0.0, "collision_scale": 0.0, **overrides})


def arm_bc(checkpoint: str | None = None, **overrides):
    """The behaviour-cloning planner."""
    from policies.arm.plan import BCPlanner

    return BCPlanner(checkpoint or default_checkpoint("arm_bc"), **overrides)


def nav_diffusion(checkpoint: str | None = None, **overrides):
    """The navigation trajectory diffusion planner at its shipped settings (inpainting, guided)."""
    from policies.nav.plan import NavDiffusionPlanner

    return NavDiffusionPlanner(checkpoint or default_checkpoint("nav_diffusion"), **{**settings("nav_diffusion"), **overrides})


def nav_diffusion_no_guidance(checkpoint: str | None = None, **overrides):
    """The navigation diffusion planner with its guidance off and one draw per step (the model alone)."""
    from policies.nav.plan import NavDiffusionPlanner

    return NavDiffusionPlanner(checkpoint or default_checkpoint("nav_diffusion"),
                               **{**settings("nav_diffusion"), "planning_scale": 0.0, "collision_scale": 0.0,
                                  "samples": 1, **overrides})


def nav_bc(checkpoint: str | None = None, **overrides):
    """The navigation behaviour-cloning planner."""
    from policies.nav.plan import NavBCPlanner

    return NavBCPlanner(checkpoint or default_checkpoint("nav_bc"), **overrides)
