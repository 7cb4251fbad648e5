"""The behaviour-cloning baseline of the arm table: the next joint target from the observation.

Input: the last ``history`` measured joint states (the current one last), the goal joints,
the positions of the arm's links at the current joints (``ArmKinematics``) and the scene's
tokens (the planner's scene encoder, weights of its own). A query token made from the first
three attends to the scene tokens through ``layers`` cross-attention layers; a linear head
gives the step to the next target, normalised per joint by the expert steps' standard
deviation. Trained by mean-squared error on the expert paths' next waypoints (windows of
``history + 1`` frames, ``policies.arm.data``); at run time the target is q + step, clipped to
the joint limits.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
import torch
from torch import nn

from harness.api import arm_description
from policies.arm.trajectory_diffusion import FK_FIRST_BODY, J
from policies.common.kinematics import ArmKinematics
from policies.common.networks import ObjectEncoder, _Layer


@dataclass(frozen=True)
class BCConfig:
    history: int = 8
    width: int = 128
    layers: int = 3
    heads: int = 4
    tokens: int = 64

    def to_dict(self) -> dict:
        return asdict(self)

    @property
    def horizon(self) -> int:
        """Window length in training: the history and the next frame."""
        return self.history + 1


class BCPolicy(nn.Module):
    def __init__(self, config: BCConfig, mean: np.ndarray, std: np.ndarray, limits: np.ndarray,
                 step_std: np.ndarray):
        super().__init__()
        self.config = config
        self.encoder = ObjectEncoder(config.width, config.tokens, in_dim=3)
        self.kin = ArmKinematics(arm_description(), dtype=torch.float32)
        n_fk = 3 * (len(self.kin.bodies) - FK_FIRST_BODY)
        self.query = nn.Sequential(nn.Linear(J * (config.history + 1) + n_fk, config.width), nn.GELU(),
                                   nn.Linear(config.width, config.width))
        self.layers = nn.ModuleList(_Layer(config.width, config.heads, cross=True) for _ in range(config.layers))
        self.head = nn.Sequential(nn.LayerNorm(config.width), nn.Linear(config.width, J))
        self.register_buffer("mean", torch.as_tensor(mean, dtype=torch.float32))
        self.register_buffer("std", torch.as_tensor(std, dtype=torch.float32).clamp_min(1e-6))
        self.register_buffer("limits", torch.as_tensor(limits, dtype=torch.float32))
        self.register_buffer("step_std", torch.as_tensor(step_std, dtype=torch.float32).clamp_min(1e-6))

    @property
    def horizon(self) -> int:
        return self.config.horizon

    @property
    def fixed_range(self) -> tuple[int, int]:
        return self.config.history, self.config.history

    def group(self, cloud: torch.Tensor):
        return self.encoder.group(cloud)

    def tokens(self, clouds: torch.Tensor, groups: list | None = None) -> torch.Tensor:
        return self.encoder(clouds, groups if groups is not None else [self.encoder.group(c) for c in clouds])

    def step(self, history: torch.Tensor, goal: torch.Tensor, context: torch.Tensor) -> torch.Tensor:
        """Normalised steps (B, 7) from ``history`` (B, h, 7) and ``goal`` (B, 7), in joints."""
        B = history.shape[0]
        ps, _ = self.kin.bodies_world(history[:, -1])
        feats = torch.cat([((history - self.mean) / self.std).reshape(B, -1), (goal - self.mean) / self.std,
                           ps[:, FK_FIRST_BODY:].reshape(B, -1)], 1)
        h = self.query(feats)[:, None]
        for layer in self.layers:
            h = layer(h, context)
        return self.head(h[:, 0])

    def loss(self, traj: torch.Tensor, goal: torch.Tensor, k: torch.Tensor, scene_index: torch.Tensor,
             clouds: torch.Tensor, generator: torch.Generator, groups: list | None = None) -> torch.Tensor:
        """MSE of the normalised step on windows (B, h + 1, 7): history frames 0 .. h - 1, next frame h."""
        h = self.config.history
        context = self.tokens(clouds, groups)[scene_index]
        target = (traj[:, h] - traj[:, h - 1]) / self.step_std
        return ((self.step(traj[:, :h], goal, context) - target) ** 2).mean()

    @torch.no_grad()
    def act(self, context: torch.Tensor, goal: torch.Tensor, history: torch.Tensor) -> torch.Tensor:
        """The next target (7,) for one scene's tokens (1, M, W), goal (7,) and history (h, 7)."""
        step = self.step(history[None].float(), goal[None].float(), context)[0] * self.step_std
        q = history[-1].float() + step
        return torch.minimum(torch.maximum(q, self.limits[:, 0]), self.limits[:, 1])
