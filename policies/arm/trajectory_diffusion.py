"""The SceneDiffuser arm planner's model: a scene encoder, a trajectory denoiser and a DDPM schedule.

A trajectory tau is H frames of the arm's 7 joints. The model works on its first frame and its
steps, each normalised per joint,

    x_0 = (tau_0 - mu) / sigma,    x_j = (tau_j - tau_{j-1}) / sigma_step   (j >= 1),

with mu, sigma the training waypoints' mean and standard deviation and sigma_step the standard
deviation of the expert's steps (about 0.02 rad, where the joints' own spread is about 0.5 rad),
so that an error in x moves the next target by a fraction of one step rather than of the
workspace; tau_j = tau_0 + sum_{i <= j} sigma_step x_i. It learns eps-prediction on x given
the goal (normalised as a frame, and as its offset from the current frame) and the scene's
tokens (a PointNet over the 4,096-point cloud, ``ObjectEncoder`` without normals).

Planning is inpainting: the first k frames are the observed history, held clean in x_t and
left out of the loss in training (k drawn per window from 1 .. ``max_fixed``, 0 meaning
H - 1), and held fixed at every reverse step in sampling (``policies.common.diffusion``), so one model
serves any k. With ``fk_features`` each frame token also reads the positions of the arm's
links at that frame's joints (``ArmKinematics``), so cross-attention can compare where the arm
is with where the scene's tokens are.

Each reverse step clips its estimate of x to the joint limits (first frame) and to steps of at
most ``MAX_STEP_RAD`` per joint; the sample's free frames are clamped to the joint limits, and
its first k frames are the history as given.

Sampling in eval mode runs ``eps`` through TorchScript traces (``policies.common.traced``),
bit-identical to the eager call and faster at planning's batch of one.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
import torch
from torch import nn

from harness.api import arm_description
from policies.common.diffusion import Guidance, eps_loss, make_schedule, sample_ddim, sample_ddpm
from policies.common.kinematics import ArmKinematics
from policies.common.networks import ObjectEncoder, TrajectoryDenoiser
from policies.common.traced import sampling_eps

J = 7
MAX_STEP_RAD = 0.06  # per joint and frame; the expert's waypoints are at most 0.05 rad apart
FK_FIRST_BODY = 2  # link 2 onwards: link 0 is the base, link 1 turns about the vertical


@dataclass(frozen=True)
class PlannerConfig:
    horizon: int = 64
    chunk: int = 4  # frames per trajectory token
    width: int = 128
    layers: int = 4
    heads: int = 4
    tokens: int = 64  # scene tokens
    schedule: str = "cosine"
    T: int = 30
    fk_features: bool = True
    max_fixed: int = 0  # training: history frames drawn from 1 .. max_fixed (0: horizon - 1)

    def to_dict(self) -> dict:
        return asdict(self)


class TrajectoryDiffusion(nn.Module):
    def __init__(self, config: PlannerConfig, mean: np.ndarray, std: np.ndarray, limits: np.ndarray,
                 step_std: np.ndarray):
        super().__init__()
        if config.horizon < 2:
            raise ValueError(f"horizon must be at least 2, not {config.horizon}")
        self.config = config
        self.encoder = ObjectEncoder(config.width, config.tokens, in_dim=3)
        self.kin = ArmKinematics(arm_description(), dtype=torch.float32) if config.fk_features else None
        extra = 3 * (len(self.kin.bodies) - FK_FIRST_BODY) if self.kin is not None else 0
        self.denoiser = TrajectoryDenoiser(config.horizon, J, config.width, config.layers, config.heads, extra,
                                           config.chunk, goal_dim=2 * J)
        self.schedule = make_schedule(config.schedule, config.T)
        self.register_buffer("mean", torch.as_tensor(mean, dtype=torch.float32))
        self.register_buffer("std", torch.as_tensor(std, dtype=torch.float32).clamp_min(1e-6))
        self.register_buffer("limits", torch.as_tensor(limits, dtype=torch.float32))
        self.register_buffer("step_std", torch.as_tensor(step_std, dtype=torch.float32).clamp_min(1e-6))

    @property
    def horizon(self) -> int:
        return self.config.horizon

    @property
    def fixed_range(self) -> tuple[int, int]:
        """History lengths drawn in training."""
        return 1, self.config.max_fixed or self.horizon - 1

    def normalise(self, tau: torch.Tensor) -> torch.Tensor:
        """Trajectories (B, H, 7) in joints -> x (B, H, 7): the first frame, then the steps."""
        return torch.cat([(tau[:, :1] - self.mean) / self.std, (tau[:, 1:] - tau[:, :-1]) / self.step_std], 1)

    def denormalise(self, x: torch.Tensor) -> torch.Tensor:
        """x (B, H, 7) -> trajectories (B, H, 7) in joints."""
        first = x[:, :1] * self.std + self.mean
        return torch.cat([first, first + torch.cumsum(x[:, 1:] * self.step_std, 1)], 1)

    def goal_features(self, goal: torch.Tensor, current: torch.Tensor) -> torch.Tensor:
        """(B, 14): the goal normalised as a frame, and its offset from the current frame."""
        return torch.cat([(goal - self.mean) / self.std, (goal - current) / self.std], 1)

    def group(self, cloud: torch.Tensor):
        return self.encoder.group(cloud)

    def tokens(self, clouds: torch.Tensor, groups: list | None = None) -> torch.Tensor:
        """Scene tokens (K, M, W) of K clouds (K, N, 3)."""
        return self.encoder(clouds, groups if groups is not None else [self.encoder.group(c) for c in clouds])

    def _extra(self, x: torch.Tensor) -> torch.Tensor | None:
        if self.kin is None:
            return None
        B, H, _ = x.shape
        ps, _ = self.kin.bodies_world(self.denormalise(x).reshape(B * H, J))
        return ps[:, FK_FIRST_BODY:].reshape(B, H, -1)

    def eps(self, x: torch.Tensor, t: torch.Tensor, goal: torch.Tensor, context: torch.Tensor,
            fixed: torch.Tensor) -> torch.Tensor:
        """eps (B, H * 7) for flat normalised trajectories x (B, H * 7); goal features (B, 14);
        fixed (B, H) flags of the held frames."""
        xs = x.reshape(x.shape[0], self.horizon, J)
        return self.denoiser(xs, t, goal, context, fixed, self._extra(xs)).reshape(x.shape[0], -1)

    def loss(self, traj: torch.Tensor, goal: torch.Tensor, k: torch.Tensor, scene_index: torch.Tensor,
             clouds: torch.Tensor, generator: torch.Generator, groups: list | None = None) -> torch.Tensor:
        """eps-prediction loss on windows ``traj`` (B, H, 7) of expert paths, their goals (B, 7),
        their history lengths ``k`` (B,) and each window's row in ``clouds`` (K, N, 3)."""
        context = self.tokens(clouds, groups)[scene_index]
        fixed = torch.arange(self.horizon)[None] < k[:, None]  # (B, H)
        g = self.goal_features(goal, traj[torch.arange(len(k)), k - 1])
        mask = fixed[:, :, None].expand(-1, -1, J).reshape(len(k), -1)
        return eps_loss(lambda x, t: self.eps(x, t, g, context, fixed), self.schedule,
                        self.normalise(traj).reshape(len(k), -1), generator, fixed_mask=mask)

    def x0_bounds(self) -> tuple[torch.Tensor, torch.Tensor]:
        lo, hi = (self.limits[:, 0] - self.mean) / self.std, (self.limits[:, 1] - self.mean) / self.std
        step = MAX_STEP_RAD / self.step_std
        return torch.cat([lo, (-step).repeat(self.horizon - 1)]), torch.cat([hi, step.repeat(self.horizon - 1)])

    @torch.no_grad()
    def sample(self, context: torch.Tensor, goal: torch.Tensor, history: torch.Tensor, n: int,
               generator: torch.Generator, ddim_steps: int | None = None,
               guidance: Guidance | None = None) -> torch.Tensor:
        """``n`` trajectories (n, H, 7) in joints, their first k frames the ``history`` (k, 7),
        for one scene's tokens ``context`` (1, M, W) and ``goal`` (7,)."""
        k, H = len(history), self.horizon
        if not 1 <= k < H:
            raise ValueError(f"history of {k} frames: use 1 .. {H - 1} for horizon {H}")
        ctx = context.expand(n, -1, -1)
        history = history.float()
        g = self.goal_features(goal.float()[None], history[-1:]).expand(n, -1)
        fixed = (torch.arange(H) < k)[None].expand(n, -1)
        mask = fixed[0, :, None].expand(-1, J).reshape(-1)
        values = torch.zeros(n, H, J)
        values[:, :k] = self.normalise(history[None])[0]
        eps = sampling_eps(self)
        model = lambda x, t: eps(x, t, g, ctx, fixed)  # noqa: E731
        hold = (mask, values.reshape(n, -1))
        if ddim_steps:
            x = sample_ddim(model, self.schedule, (n, H * J), generator, ddim_steps, guidance,
                            x0_bounds=self.x0_bounds(), fixed=hold)
        else:
            x = sample_ddpm(model, self.schedule, (n, H * J), generator, guidance, x0_bounds=self.x0_bounds(),
                            fixed=hold)
        q = self.denormalise(x.reshape(n, H, J))
        q = torch.minimum(torch.maximum(q, self.limits[:, 0]), self.limits[:, 1])
        q[:, :k] = history  # exactly, not through the normalisation's round trip
        return q
