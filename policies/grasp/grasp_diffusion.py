"""The SceneDiffuser grasp model: an object encoder, a pose denoiser and a DDPM schedule.

A grasp vector g (33-D for the Shadow Hand: translation, rot6d, 24 joints, in the object
frame) is normalised per dimension with the training set's mean and standard deviation,
x = (g - mu) / sigma, and the model learns eps-prediction on x given the object's tokens.

Each reverse step clips its estimate of x_0 to the box of valid grasps (``x0_bounds``): with
T = 100 the cosine schedule's abar_T is 2.4e-7, so at the first step x_0 = (x_T - sqrt(1 - abar)
eps) / sqrt(abar) magnifies the model's error in eps 2,000 times, and unclipped the samples
diverge. Sampling maps x back through g = mu + sigma x, then, as the documented output map:
    rot6d   orthonormalised (Gram-Schmidt of its two columns), as the grasp contract requires;
    joints  clamped to the hand's joint limits.
Nothing else is changed; a sample can still penetrate or miss the object.

With ``frame="principal"`` the model reads the cloud and writes the grasp in the cloud's
principal frame (``policies.grasp.frames``), trained on grasps mapped into their objects' frames;
``decode`` maps a sample back into the object frame.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
import torch
from torch import nn

from policies.common.diffusion import Guidance, eps_loss, make_schedule, sample_ddim, sample_ddpm
from policies.common.kinematics import rot6d_to_matrix
from policies.common.networks import ObjectEncoder, PoseDenoiser
from policies.grasp.frames import Frame

MAX_REACH_M = 0.5  # no grasp root lies farther from the object's origin
FRAMES = ("object", "principal")


@dataclass(frozen=True)
class DiffusionConfig:
    width: int = 128
    tokens: int = 32
    layers: int = 3
    heads: int = 4
    mode: str = "cross"  # cross-attention to the object tokens, or "concat" (the appendix's variant)
    schedule: str = "cosine"
    T: int = 100
    n_points: int = 1024  # object surface points (with normals) the encoder reads
    frame: str = "object"  # the object's own frame, or "principal": its cloud's principal axes

    def to_dict(self) -> dict:
        return asdict(self)


class GraspDiffusion(nn.Module):
    def __init__(self, config: DiffusionConfig, hand: str, mean: np.ndarray, std: np.ndarray,
                 limits: np.ndarray):
        super().__init__()
        if config.frame not in FRAMES:
            raise ValueError(f"frame {config.frame!r}: use {' or '.join(FRAMES)}")
        self.config, self.hand = config, hand
        dim = len(mean)
        self.encoder = ObjectEncoder(config.width, config.tokens)
        self.denoiser = PoseDenoiser(dim, config.width, config.layers, config.heads, config.mode)
        self.schedule = make_schedule(config.schedule, config.T)
        self.register_buffer("mean", torch.as_tensor(mean, dtype=torch.float32))
        self.register_buffer("std", torch.as_tensor(std, dtype=torch.float32).clamp_min(1e-6))
        self.register_buffer("limits", torch.as_tensor(limits, dtype=torch.float32))

    @property
    def dim(self) -> int:
        return int(self.mean.shape[0])

    def normalise(self, g: torch.Tensor) -> torch.Tensor:
        return (g - self.mean) / self.std

    def denormalise(self, x: torch.Tensor) -> torch.Tensor:
        return x * self.std + self.mean

    def group(self, cloud: torch.Tensor):
        """The encoder's token centres and point membership of one cloud (cacheable)."""
        return self.encoder.group(cloud)

    def tokens(self, clouds: torch.Tensor, groups: list | None = None) -> torch.Tensor:
        """Object tokens (K, M, W) of K distinct clouds (K, N, 6); ``groups``, the encoder's
        ``group`` of each cloud, may be passed in when cached (they depend on the cloud only)."""
        return self.encoder(clouds, groups if groups is not None else [self.encoder.group(c) for c in clouds])

    def eps(self, x: torch.Tensor, t: torch.Tensor, context: torch.Tensor) -> torch.Tensor:
        return self.denoiser(x, t, context)

    def loss(self, grasps: torch.Tensor, object_index: torch.Tensor, clouds: torch.Tensor,
             generator: torch.Generator, groups: list | None = None, physics=None) -> torch.Tensor:
        """eps-prediction loss on a batch: grasps (B, D), each sample's row in ``clouds`` (K, N, 6),
        the distinct objects of the batch, each encoded once. With ``physics``
        (``PhysicsLoss.for_batch``), its terms on the predicted x_0 of the rows with
        t < ``physics.t_max`` are added."""
        context = self.tokens(clouds, groups)[object_index]
        model = lambda x, t: self.eps(x, t, context)  # noqa: E731
        x_0 = self.normalise(grasps)
        if physics is None:
            return eps_loss(model, self.schedule, x_0, generator)
        t = torch.randint(0, self.schedule.T, (x_0.shape[0],), generator=generator)
        eps = torch.randn(x_0.shape, generator=generator, dtype=x_0.dtype)
        x_t = self.schedule.q_sample(x_0, t, eps)
        eps_hat = model(x_t, t)
        low = t < physics.t_max
        g_hat = self.output_map(self.denormalise(self.schedule.x0_from_eps(x_t[low], t[low], eps_hat[low])))
        return ((eps_hat - eps) ** 2).mean() + physics(g_hat, object_index[low]).to(x_t.dtype)

    def output_map(self, g: torch.Tensor) -> torch.Tensor:
        """The documented map from a denormalised sample to a grasp vector (see module doc)."""
        R = rot6d_to_matrix(g[:, 3:9])
        joints = torch.minimum(torch.maximum(g[:, 9:], self.limits[:, 0]), self.limits[:, 1])
        return torch.cat([g[:, :3], R[..., 0], R[..., 1], joints], 1)

    def x0_bounds(self) -> tuple[torch.Tensor, torch.Tensor]:
        """The box of valid grasps, normalised: each translation coordinate within
        +-``MAX_REACH_M`` of the object's origin, rot6d entries in [-1, 1], joints within their limits."""
        lo = torch.cat([torch.full((3,), -MAX_REACH_M), torch.full((6,), -1.0), self.limits[:, 0]])
        hi = torch.cat([torch.full((3,), MAX_REACH_M), torch.full((6,), 1.0), self.limits[:, 1]])
        return self.normalise(lo), self.normalise(hi)

    def frame_of(self, cloud: torch.Tensor) -> Frame | None:
        """The frame the model works in for this cloud (object frame: None)."""
        return Frame.of(cloud) if self.config.frame == "principal" else None

    def decode(self, x: torch.Tensor, frame: Frame | None) -> torch.Tensor:
        """A normalised sample (B, D) as grasp vectors in the object frame (differentiable)."""
        g = self.output_map(self.denormalise(x))
        return g if frame is None else frame.grasp_out(g)

    @torch.no_grad()
    def sample(self, cloud: torch.Tensor, n: int, generator: torch.Generator, ddim_steps: int | None = None,
               guidance: Guidance | None = None) -> torch.Tensor:
        """``n`` grasp vectors (n, D), in the object frame, for one object cloud (N, 6) in that
        frame; ``guidance.phi`` reads the normalised sample (``decode`` maps it)."""
        frame = self.frame_of(cloud)
        if frame is not None:
            cloud = frame.cloud_in(cloud.double())
        context = self.tokens(cloud[None].float()).expand(n, -1, -1)
        model = lambda x, t: self.eps(x, t, context)  # noqa: E731
        bounds = self.x0_bounds()
        if ddim_steps:
            x = sample_ddim(model, self.schedule, (n, self.dim), generator, ddim_steps, guidance, x0_bounds=bounds)
        else:
            x = sample_ddpm(model, self.schedule, (n, self.dim), generator, guidance, x0_bounds=bounds)
        return self.decode(x, frame).float()
