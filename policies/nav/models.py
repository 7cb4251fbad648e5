"""The navigation planners' models: SceneDiffuser's trajectory diffusion on 2-D paths, and BC.

Both read the robot's egocentric map (``policies.nav.maps``: 4.8 m around it, from the
cloud; with the config's ``coarse_cell_m`` a coarse map of the whole floor beside it, and
with ``goal_map`` the goal drawn on each) and the target, and work in the robot's frame,
translated to the current position c.

``NavDiffusion``: a trajectory tau is H frames of (x, y). The model works on

    x_0 = (tau_0 - c) / sigma_first,    x_j = (tau_j - tau_{j-1}) / sigma_step   (j >= 1),

sigma_step the expert steps' standard deviation per axis, sigma_first that of the first
frame's offset from c. It learns eps-prediction given the goal (its offset from c over
``GOAL_SCALE_M``, and its direction) and the map's tokens (``TrajectoryDenoiser``, shared with
the arm planner). Planning is inpainting, as the arm's: the first k frames are the measured
history, held clean in training (k drawn from 1 .. H - 1) and at every reverse step in
sampling. Each reverse step clips its estimate of x to steps of at most 0.08 m per axis.

``NavBC``: the same map tokens, attended by a query made of the history and the goal; a head
gives the next step, normalised by sigma_step. Trained by mean-squared error on the expert's
next waypoints; at run time the step is capped at 0.08 m.

``KINDS`` maps each checkpoint kind to (config class, model class); ``build`` makes a checkpoint's model.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
import torch
from torch import nn

from harness.api import MAX_STEP_M
from policies.common import checkpoint
from policies.common.diffusion import eps_loss, make_schedule, sample_ddim, sample_ddpm
from policies.common.networks import TrajectoryDenoiser, _Layer
from policies.common.traced import sampling_eps
from policies.nav.maps import MapView, encoder_for

GOAL_SCALE_M = 3.0


def goal_features(goal: torch.Tensor, current: torch.Tensor) -> torch.Tensor:
    """(B, 4): the goal's offset from the current position over GOAL_SCALE_M, and its direction."""
    d = goal - current
    return torch.cat([d / GOAL_SCALE_M, d / d.norm(dim=-1, keepdim=True).clamp_min(1e-6)], -1)


@dataclass(frozen=True)
class NavDiffusionConfig:
    horizon: int = 32  # the paper's
    chunk: int = 4
    width: int = 128
    layers: int = 3
    heads: int = 4
    schedule: str = "cosine"
    T: int = 30
    coarse_cell_m: float = 0.0  # > 0: a coarse map of this cell size beside the local one
    goal_map: bool = False  # a goal channel beside each map

    def to_dict(self) -> dict:
        return asdict(self)

    @property
    def view(self) -> MapView:
        return MapView(self.coarse_cell_m, self.goal_map)


class NavDiffusion(nn.Module):
    def __init__(self, config: NavDiffusionConfig, step_std: np.ndarray, first_std: np.ndarray):
        super().__init__()
        self.config = config
        self.maps = encoder_for(config.view, config.width)
        self.denoiser = TrajectoryDenoiser(config.horizon, 2, config.width, config.layers, config.heads, 0,
                                           config.chunk, goal_dim=4)
        self.schedule = make_schedule(config.schedule, config.T)
        self.register_buffer("step_std", torch.as_tensor(step_std, dtype=torch.float32).clamp_min(1e-6))
        self.register_buffer("first_std", torch.as_tensor(first_std, dtype=torch.float32).clamp_min(1e-6))

    @property
    def horizon(self) -> int:
        return self.config.horizon

    def normalise(self, tau: torch.Tensor, current: torch.Tensor) -> torch.Tensor:
        """Trajectories (B, H, 2) -> x (B, H, 2), in the frame of ``current`` (B, 2)."""
        return torch.cat([(tau[:, :1] - current[:, None]) / self.first_std,
                          (tau[:, 1:] - tau[:, :-1]) / self.step_std], 1)

    def denormalise(self, x: torch.Tensor, current: torch.Tensor) -> torch.Tensor:
        first = x[:, :1] * self.first_std + current[:, None]
        return torch.cat([first, first + torch.cumsum(x[:, 1:] * self.step_std, 1)], 1)

    def eps(self, x, t, goal, context, fixed):
        xs = x.reshape(x.shape[0], self.horizon, 2)
        return self.denoiser(xs, t, goal, context, fixed).reshape(x.shape[0], -1)

    def loss(self, traj: torch.Tensor, goal: torch.Tensor, k: torch.Tensor, maps: torch.Tensor,
             generator: torch.Generator) -> torch.Tensor:
        """Windows ``traj`` (B, H, 2) with ``k`` (B,) history frames, goals (B, 2), maps (B, channels, M, M)."""
        B = len(k)
        current = traj[torch.arange(B), k - 1]
        fixed = torch.arange(self.horizon)[None] < k[:, None]
        g = goal_features(goal, current)
        context = self.maps(maps)
        mask = fixed[:, :, None].expand(-1, -1, 2).reshape(B, -1)
        return eps_loss(lambda x, t: self.eps(x, t, g, context, fixed), self.schedule,
                        self.normalise(traj, current).reshape(B, -1), generator, fixed_mask=mask)

    def x0_bounds(self) -> tuple[torch.Tensor, torch.Tensor]:
        step = MAX_STEP_M / self.step_std
        big = torch.full((2,), 1e3)
        return torch.cat([-big, (-step).repeat(self.horizon - 1)]), torch.cat([big, step.repeat(self.horizon - 1)])

    @torch.no_grad()
    def sample(self, maps: torch.Tensor, goal: torch.Tensor, history: torch.Tensor, n: int,
               generator: torch.Generator, ddim_steps: int | None = None,
               guidance_for=None) -> torch.Tensor:
        """``n`` trajectories (n, H, 2), their first k frames the ``history`` (k, 2), for one map
        (1, channels, M, M) and ``goal`` (2,). ``guidance_for(current)`` gives the ``Guidance`` (or None)."""
        k, H = len(history), self.horizon
        if not 1 <= k < H:
            raise ValueError(f"history of {k} frames: use 1 .. {H - 1} for horizon {H}")
        history = history.float()
        current = history[-1:].expand(n, -1)
        ctx = self.maps(maps).expand(n, -1, -1)
        g = goal_features(goal.float()[None], history[-1:]).expand(n, -1)
        fixed = (torch.arange(H) < k)[None].expand(n, -1)
        mask = fixed[0, :, None].expand(-1, 2).reshape(-1)
        values = torch.zeros(n, H, 2)
        values[:, :k] = self.normalise(history[None], history[-1:])[0]
        eps = sampling_eps(self)
        model = lambda x, t: eps(x, t, g, ctx, fixed)  # noqa: E731
        hold = (mask, values.reshape(n, -1))
        guidance = guidance_for(current) if guidance_for is not None else None
        if ddim_steps:
            x = sample_ddim(model, self.schedule, (n, H * 2), generator, ddim_steps, guidance,
                            x0_bounds=self.x0_bounds(), fixed=hold)
        else:
            x = sample_ddpm(model, self.schedule, (n, H * 2), generator, guidance, x0_bounds=self.x0_bounds(),
                            fixed=hold)
        tau = self.denormalise(x.reshape(n, H, 2), current)
        tau[:, :k] = history
        return tau


@dataclass(frozen=True)
class NavBCConfig:
    history: int = 8
    width: int = 128
    layers: int = 3
    heads: int = 4
    coarse_cell_m: float = 0.0
    goal_map: bool = False

    def to_dict(self) -> dict:
        return asdict(self)

    @property
    def view(self) -> MapView:
        return MapView(self.coarse_cell_m, self.goal_map)

    @property
    def horizon(self) -> int:
        return self.history + 1


class NavBC(nn.Module):
    def __init__(self, config: NavBCConfig, step_std: np.ndarray, first_std: np.ndarray):
        super().__init__()
        self.config = config
        self.maps = encoder_for(config.view, config.width)
        self.query = nn.Sequential(nn.Linear(2 * config.history + 4, config.width), nn.GELU(),
                                   nn.Linear(config.width, config.width))
        self.layers = nn.ModuleList(_Layer(config.width, config.heads, cross=True) for _ in range(config.layers))
        self.head = nn.Sequential(nn.LayerNorm(config.width), nn.Linear(config.width, 2))
        self.register_buffer("step_std", torch.as_tensor(step_std, dtype=torch.float32).clamp_min(1e-6))
        self.register_buffer("first_std", torch.as_tensor(first_std, dtype=torch.float32).clamp_min(1e-6))

    @property
    def horizon(self) -> int:
        return self.config.horizon

    def step(self, history: torch.Tensor, goal: torch.Tensor, maps: torch.Tensor) -> torch.Tensor:
        """Normalised next steps (B, 2) from ``history`` (B, h, 2), ``goal`` (B, 2) and maps."""
        B = history.shape[0]
        current = history[:, -1]
        feats = torch.cat([((history - current[:, None]) / self.first_std).reshape(B, -1),
                           goal_features(goal, current)], 1)
        h = self.query(feats)[:, None]
        context = self.maps(maps)
        for layer in self.layers:
            h = layer(h, context)
        return self.head(h[:, 0])

    def loss(self, traj, goal, k, maps, generator) -> torch.Tensor:
        h = self.config.history
        target = (traj[:, h] - traj[:, h - 1]) / self.step_std
        return ((self.step(traj[:, :h], goal, maps) - target) ** 2).mean()

    @torch.no_grad()
    def act(self, maps: torch.Tensor, goal: torch.Tensor, history: torch.Tensor) -> torch.Tensor:
        step = self.step(history[None].float(), goal[None].float(), maps)[0] * self.step_std
        n = step.norm().clamp_min(1e-12)
        return history[-1].float() + step * torch.clamp(MAX_STEP_M / n, max=1.0)


KINDS = {"nav-diffusion": (NavDiffusionConfig, NavDiffusion), "nav-bc": (NavBCConfig, NavBC)}


def build(ck: dict):
    """The model of a navigation checkpoint (``checkpoint.load``), its weights loaded."""
    return checkpoint.build(ck, KINDS, "step_std", "first_std")
