"""The grasp models by checkpoint kind, and ``build``: a checkpoint to its model, for sampling.

    grasp-diffusion   GraspDiffusion (``policies.grasp.grasp_diffusion``), the SceneDiffuser DDPM
    grasp-cvae        GraspCVAE (``policies.grasp.cvae``), the baseline

Sampling imports this module, never the training code.
"""

from __future__ import annotations

from policies.common import checkpoint
from policies.grasp.cvae import CVAEConfig, GraspCVAE
from policies.grasp.grasp_diffusion import DiffusionConfig, GraspDiffusion

KIND = "grasp-diffusion"
KINDS = {"grasp-diffusion": (DiffusionConfig, GraspDiffusion), "grasp-cvae": (CVAEConfig, GraspCVAE)}


def build(ck: dict):
    """The model of a grasp checkpoint (``checkpoint.load``), its weights loaded."""
    return checkpoint.build(ck, KINDS, "hand", "mean", "std", "limits")
