"""The cVAE baseline of the SceneDiffuser grasp table, over the same object encoder.

    encoder   q(z | x, o) = N(mu, diag sigma^2) from [x, pool(tokens(o))]  (x: the normalised grasp)
    decoder   x_hat = f(z, pool(tokens(o)))
    loss      ||x_hat - x||^2 + beta KL(q || N(0, I)), each a mean over its dimensions (a
              beta-weighted ELBO)
    sample    z ~ N(0, I), x = f(z, o), then the output map of ``GraspDiffusion`` (rot6d
              orthonormalised, joints clamped to the limits)

Test-time adaptation (``tta_steps`` > 0): the sampled grasps are then optimised for
``tta_steps`` Adam steps on a cost (the penetration phi_o of ``policies.grasp.guidance``), as the
paper's "cVAE + test-time adaptation" post-optimises its samples.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
import torch
from torch import nn

from policies.common.networks import ObjectEncoder
from policies.grasp.grasp_diffusion import GraspDiffusion
from policies.grasp.refine import descend


@dataclass(frozen=True)
class CVAEConfig:
    width: int = 128
    tokens: int = 32
    latent: int = 32
    hidden: int = 512
    beta: float = 0.01
    n_points: int = 1024

    def to_dict(self) -> dict:
        return asdict(self)


def _mlp(i: int, h: int, o: int) -> nn.Sequential:
    return nn.Sequential(nn.Linear(i, h), nn.GELU(), nn.Linear(h, h), nn.GELU(), nn.Linear(h, o))


class GraspCVAE(nn.Module):
    def __init__(self, config: CVAEConfig, hand: str, mean: np.ndarray, std: np.ndarray, limits: np.ndarray):
        super().__init__()
        self.config, self.hand = config, hand
        dim = len(mean)
        self.encoder_obj = ObjectEncoder(config.width, config.tokens)
        self.enc = _mlp(dim + 2 * config.width, config.hidden, 2 * config.latent)
        self.dec = _mlp(config.latent + 2 * config.width, config.hidden, dim)
        self.register_buffer("mean", torch.as_tensor(mean, dtype=torch.float32))
        self.register_buffer("std", torch.as_tensor(std, dtype=torch.float32).clamp_min(1e-6))
        self.register_buffer("limits", torch.as_tensor(limits, dtype=torch.float32))

    normalise = GraspDiffusion.normalise
    denormalise = GraspDiffusion.denormalise
    output_map = GraspDiffusion.output_map

    @property
    def dim(self) -> int:
        return int(self.mean.shape[0])

    def group(self, cloud: torch.Tensor):
        return self.encoder_obj.group(cloud)

    def object_feature(self, clouds: torch.Tensor, groups: list | None = None) -> torch.Tensor:
        """(K, 2 W): the mean and the max of each object's tokens."""
        tok = self.encoder_obj(clouds, groups if groups is not None else [self.encoder_obj.group(c) for c in clouds])
        return torch.cat([tok.mean(1), tok.max(1).values], -1)

    def loss(self, grasps: torch.Tensor, object_index: torch.Tensor, clouds: torch.Tensor,
             generator: torch.Generator, groups: list | None = None) -> torch.Tensor:
        c = self.object_feature(clouds, groups)[object_index]
        x = self.normalise(grasps)
        mu, logvar = self.enc(torch.cat([x, c], -1)).chunk(2, -1)
        z = mu + (0.5 * logvar).exp() * torch.randn(mu.shape, generator=generator)
        rec = ((self.dec(torch.cat([z, c], -1)) - x) ** 2).mean()
        kl = (-0.5 * (1 + logvar - mu ** 2 - logvar.exp())).mean()
        return rec + self.config.beta * kl

    def sample(self, cloud: torch.Tensor, n: int, generator: torch.Generator, cost=None, tta_steps: int = 0,
               tta_lr: float = 1e-3) -> torch.Tensor:
        with torch.no_grad():
            c = self.object_feature(cloud[None].float()).expand(n, -1)
            z = torch.randn((n, self.config.latent), generator=generator)
            g = self.output_map(self.denormalise(self.dec(torch.cat([z, c], -1))))
        if cost is None or tta_steps <= 0:
            return g
        return descend(g.double(), cost, tta_steps, tta_lr, lambda x: self.output_map(x.float())).float()
