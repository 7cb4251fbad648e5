"""The SceneDiffuser grasp networks, in plain torch (no compiled extensions).

``ObjectEncoder``  a PointNet over the object's surface points with normals (N, 6): a shared
                   MLP per point, then ``n_tokens`` tokens, each the max over the points nearest
                   one of ``n_tokens`` farthest-point-sampled centres, plus an embedding of that
                   centre; and a global max-pooled feature. Each distinct object of a batch is
                   encoded once (``forward`` takes the distinct clouds and an index per sample).
``PoseDenoiser``   the paper's denoiser: the pose, split into translation, rotation and joint
                   tokens, through an FC layer each plus a positional embedding; the timestep's
                   sinusoidal embedding through a ResBlock, added to every token; then per layer
                   self-attention over the pose tokens, cross-attention (pose tokens query, object
                   tokens are key and value) and a feed-forward layer; out to eps (D). With
                   ``mode="concat"`` the appendix's variant: pose and object tokens concatenated
                   and passed through self-attention only.
"""

from __future__ import annotations

import math

import torch
from torch import nn


def farthest_points(xyz: torch.Tensor, m: int) -> torch.Tensor:
    """Indices (m,) of ``m`` farthest-point samples of ``xyz`` (N, 3), from point 0 (deterministic)."""
    n = xyz.shape[0]
    idx = torch.zeros(m, dtype=torch.long)
    dist = torch.full((n,), float("inf"), dtype=xyz.dtype)
    last = 0
    for k in range(1, m):
        dist = torch.minimum(dist, ((xyz - xyz[last]) ** 2).sum(-1))
        last = int(torch.argmax(dist))
        idx[k] = last
    return idx


class ObjectEncoder(nn.Module):
    def __init__(self, width: int = 128, n_tokens: int = 32, in_dim: int = 6):
        super().__init__()
        self.n_tokens = n_tokens
        self.point_mlp = nn.Sequential(nn.Linear(in_dim, 64), nn.GELU(), nn.Linear(64, 128), nn.GELU(), nn.Linear(128, width))
        self.centre = nn.Sequential(nn.Linear(3, width), nn.GELU(), nn.Linear(width, width))
        self.out = nn.LayerNorm(width)

    def group(self, cloud: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Token centres (M, 3) and each point's token (N,), for one cloud (N, in_dim), xyz first."""
        xyz = cloud[:, :3]
        centres = xyz[farthest_points(xyz, self.n_tokens)]
        return centres, torch.cdist(xyz, centres).argmin(-1)

    def forward(self, clouds: torch.Tensor, groups: list[tuple[torch.Tensor, torch.Tensor]]) -> torch.Tensor:
        """Tokens (K, M, width) of K distinct clouds (K, N, in_dim) with their ``group`` outputs."""
        feats = self.point_mlp(clouds)  # (K, N, W)
        tokens = []
        for k, (centres, member) in enumerate(groups):
            pooled = torch.full((self.n_tokens, feats.shape[-1]), -1e9, dtype=feats.dtype)
            pooled = pooled.scatter_reduce(0, member[:, None].expand(-1, feats.shape[-1]), feats[k], "amax")
            tokens.append(pooled + self.centre(centres.to(feats.dtype)))
        return self.out(torch.stack(tokens))


def timestep_embedding(t: torch.Tensor, dim: int, max_period: float = 10_000.0) -> torch.Tensor:
    half = dim // 2
    freqs = torch.exp(-math.log(max_period) * torch.arange(half, dtype=torch.float32) / half)
    args = t.float()[:, None] * freqs[None]
    return torch.cat([torch.cos(args), torch.sin(args)], -1)


class ResBlock(nn.Module):
    def __init__(self, width: int):
        super().__init__()
        self.net = nn.Sequential(nn.LayerNorm(width), nn.Linear(width, width), nn.GELU(), nn.Linear(width, width))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x + self.net(x)


class _Layer(nn.Module):
    def __init__(self, width: int, heads: int, cross: bool):
        super().__init__()
        self.n1, self.n2, self.n3 = nn.LayerNorm(width), nn.LayerNorm(width), nn.LayerNorm(width)
        self.self_attn = nn.MultiheadAttention(width, heads, batch_first=True)
        self.cross_attn = nn.MultiheadAttention(width, heads, batch_first=True) if cross else None
        self.ff = nn.Sequential(nn.Linear(width, 4 * width), nn.GELU(), nn.Linear(4 * width, width))

    def forward(self, x: torch.Tensor, context: torch.Tensor | None) -> torch.Tensor:
        h = self.n1(x)
        x = x + self.self_attn(h, h, h, need_weights=False)[0]
        if self.cross_attn is not None:
            x = x + self.cross_attn(self.n2(x), context, context, need_weights=False)[0]
        return x + self.ff(self.n3(x))


class PoseDenoiser(nn.Module):
    def __init__(self, dim: int, width: int = 128, layers: int = 3, heads: int = 4, mode: str = "cross",
                 segments: tuple[int, ...] = (3, 6)):
        super().__init__()
        if mode not in ("cross", "concat"):
            raise ValueError(f"denoiser mode {mode!r}: use cross or concat")
        self.dim, self.mode = dim, mode
        self.cuts = [0, *torch.cumsum(torch.tensor(segments), 0).tolist(), dim]
        self.embed = nn.ModuleList(nn.Linear(b - a, width) for a, b in zip(self.cuts[:-1], self.cuts[1:]))
        self.pos = nn.Parameter(torch.zeros(len(self.embed), width))
        self.time = nn.Sequential(nn.Linear(width, width), ResBlock(width))
        self.width = width
        self.layers = nn.ModuleList(_Layer(width, heads, cross=mode == "cross") for _ in range(layers))
        self.out = nn.Sequential(nn.LayerNorm(width * len(self.embed)), nn.Linear(width * len(self.embed), dim))
        nn.init.normal_(self.pos, std=0.02)

    def forward(self, x: torch.Tensor, t: torch.Tensor, context: torch.Tensor) -> torch.Tensor:
        """eps (B, D) for poses ``x`` (B, D) at steps ``t`` (B,), object tokens ``context`` (B, M, W)."""
        tokens = torch.stack([e(x[:, a:b]) for e, a, b in zip(self.embed, self.cuts[:-1], self.cuts[1:])], 1)
        h = tokens + self.pos + self.time(timestep_embedding(t, self.width))[:, None]
        n = h.shape[1]
        if self.mode == "concat":
            h = torch.cat([h, context], 1)
        for layer in self.layers:
            h = layer(h, context if self.mode == "cross" else None)
        return self.out(h[:, :n].reshape(h.shape[0], -1))


class TrajectoryDenoiser(nn.Module):
    """eps for a trajectory of H frames x J joints, given a goal and scene tokens.

    One token per ``chunk`` consecutive frames: a linear map of those frames' joints, their
    extra features (the arm's link positions by FK, when given) and their fixed-frame flags,
    plus a learned position embedding; one goal token; the timestep embedding added to every
    token. Each layer: self-attention over the goal and trajectory tokens, cross-attention from
    them to the scene tokens, a feed-forward layer. Out: a linear map of each trajectory token
    to its frames' eps."""

    def __init__(self, horizon: int, joints: int = 7, width: int = 128, layers: int = 4, heads: int = 4,
                 extra: int = 0, chunk: int = 1, goal_dim: int | None = None):
        super().__init__()
        if horizon % chunk:
            raise ValueError(f"horizon {horizon} is not a multiple of the frames per token ({chunk})")
        self.horizon, self.joints, self.width, self.chunk = horizon, joints, width, chunk
        self.frame = nn.Linear(chunk * (joints + extra + 1), width)
        self.goal = nn.Linear(goal_dim or joints, width)
        self.pos = nn.Parameter(torch.zeros(horizon // chunk + 1, width))
        self.time = nn.Sequential(nn.Linear(width, width), ResBlock(width))
        self.layers = nn.ModuleList(_Layer(width, heads, cross=True) for _ in range(layers))
        self.out = nn.Sequential(nn.LayerNorm(width), nn.Linear(width, chunk * joints))
        nn.init.normal_(self.pos, std=0.02)

    def forward(self, x: torch.Tensor, t: torch.Tensor, goal: torch.Tensor, context: torch.Tensor,
                fixed: torch.Tensor, extra: torch.Tensor | None = None) -> torch.Tensor:
        """x (B, H, J), t (B,), goal (B, goal_dim), context (B, M, W), fixed (B, H) 0/1, extra (B, H, E)."""
        B, H, _ = x.shape
        feats = [x] + ([] if extra is None else [extra.to(x.dtype)]) + [fixed[..., None].to(x.dtype)]
        frames = torch.cat(feats, -1).reshape(B, H // self.chunk, -1)
        h = torch.cat([self.goal(goal)[:, None], self.frame(frames)], 1)
        h = h + self.pos + self.time(timestep_embedding(t, self.width))[:, None]
        for layer in self.layers:
            h = layer(h, context)
        return self.out(h[:, 1:]).reshape(B, H, self.joints)
