"""The arm planning models by checkpoint kind, and ``build``: a checkpoint to its model, for planning.

    arm-diffusion   TrajectoryDiffusion (``policies.arm.trajectory_diffusion``), planning by inpainting
    arm-bc          BCPolicy (``policies.arm.bc``), the behaviour-cloning baseline

Planning imports this module, never the training code.
"""

from __future__ import annotations

from policies.arm.bc import BCConfig, BCPolicy
from policies.arm.trajectory_diffusion import PlannerConfig, TrajectoryDiffusion
from policies.common import checkpoint

KINDS = {"arm-diffusion": (PlannerConfig, TrajectoryDiffusion), "arm-bc": (BCConfig, BCPolicy)}


def build(ck: dict):
    """The model of an arm checkpoint (``checkpoint.load``), its weights loaded."""
    return checkpoint.build(ck, KINDS, "mean", "std", "limits", "step_std")
