"""The scene as the navigation planners see it: an egocentric occupancy map made from the cloud.

The observation's cloud (floor, walls, furniture) is cut at ``OBSTACLE_Z_M`` above the floor:
the points above are obstacles for a robot of infinite height, the floor's are not. They are
binned into a global raster of ``CELL_M`` cells (1 where a cell holds an obstacle point, and
1 outside the cloud's extent), once per scene. Each window or planning step reads a
``MAP_CELLS`` x ``MAP_CELLS`` crop centred on the robot (bilinear, ``grid_sample``), so the
model works in the robot's frame, translated, not turned: the map's x and y are the world's.

A ``MapView`` can add to that local map a coarse one (``coarse_cell_m`` cells, a whole
multiple of ``CELL_M``, the same ``MAP_CELLS`` square around the robot: at 0.4 m, 9.6 m either
side, which holds every floor of the default nav-make set from anywhere in it, as the paper's
encoder sees the whole scene's cloud), and to each map a goal channel: exp(-|x - G|^2 / (2 s^2))
at each cell centre x, s the map's cell size, so the goal lies on the same grid as the walls
around it. The coarse map reads the raster's block means (``SceneRaster.pooled``) bilinearly:
where the robot sits on a block corner each cell is the mean over its area; elsewhere it is a
blend of the neighbouring blocks' means.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

OBSTACLE_Z_M = 0.05
CELL_M = 0.1
MAP_CELLS = 48  # a 4.8 m square around the robot
PAD_CELLS = 40  # the global raster extends this far past the cloud (outside: occupied)


class SceneRaster:
    """A cloud's obstacle points binned on a global grid; ``crop_one`` reads maps around positions."""

    def __init__(self, cloud: np.ndarray):
        pts = np.asarray(cloud, np.float32)
        lo = pts[:, :2].min(0) - PAD_CELLS * CELL_M
        hi = pts[:, :2].max(0) + PAD_CELLS * CELL_M
        shape = np.ceil((hi - lo) / CELL_M).astype(int)
        obstacle = pts[pts[:, 2] > OBSTACLE_Z_M, :2]
        grid = np.zeros((shape[1], shape[0]), np.float32)  # rows along y
        ij = np.floor((obstacle - lo) / CELL_M).astype(int)
        grid[ij[:, 1], ij[:, 0]] = 1.0
        inside = np.floor((pts[:, :2] - lo) / CELL_M).astype(int)
        i0, j0 = inside.min(0)
        i1, j1 = inside.max(0)
        outside = np.ones_like(grid)
        outside[j0:j1 + 1, i0:i1 + 1] = 0.0
        self.grid = torch.as_tensor(np.maximum(grid, outside))[None, None]  # (1, 1, rows, cols)
        self.lo = torch.as_tensor(lo, dtype=torch.float32)
        self.extent = torch.as_tensor(shape * CELL_M, dtype=torch.float32)
        self.obstacles = torch.as_tensor(obstacle)
        self._pooled: dict[int, tuple[torch.Tensor, torch.Tensor]] = {1: (self.grid, self.extent)}

    def pooled(self, factor: int) -> tuple[torch.Tensor, torch.Tensor]:
        """The grid averaged over ``factor`` x ``factor`` blocks (padded with occupied cells to
        a whole number of blocks), and its extent in metres; cached."""
        if factor not in self._pooled:
            rows, cols = self.grid.shape[-2:]
            pad = (0, -cols % factor, 0, -rows % factor)
            grid = F.avg_pool2d(F.pad(self.grid, pad, value=1.0), factor)
            cols_rows = torch.tensor([grid.shape[-1], grid.shape[-2]], dtype=torch.float32)
            self._pooled[factor] = grid, cols_rows * factor * CELL_M
        return self._pooled[factor]


def _cell_centres(centres: torch.Tensor, cell_m: float) -> torch.Tensor:
    """(B, M, M, 2): the world points of the cell centres of maps around ``centers`` (B, 2)."""
    half = MAP_CELLS * cell_m / 2
    offs = (torch.arange(MAP_CELLS, dtype=torch.float32) + 0.5) * cell_m - half
    gy, gx = torch.meshgrid(offs, offs, indexing="ij")
    return torch.stack([gx, gy], -1)[None] + centres[:, None, None]


def crop(grids: torch.Tensor, los: torch.Tensor, extents: torch.Tensor, centers: torch.Tensor,
         cell_m: float = CELL_M) -> torch.Tensor:
    """Maps (B, 1, MAP_CELLS, MAP_CELLS) of ``cell_m`` cells around ``centers`` (B, 2), from each
    row's raster ``grids`` (B, 1, R, C) with origins ``los`` (B, 2) and sizes ``extents`` (B, 2),
    read bilinearly at the cell centres (grids coarser than ``cell_m`` are point-sampled: pool
    them first, as ``crop_one`` does)."""
    xy = _cell_centres(centers, cell_m)
    norm = (xy - los[:, None, None]) / extents[:, None, None] * 2 - 1
    return F.grid_sample(grids, norm.to(grids.dtype), mode="bilinear", padding_mode="border", align_corners=False)


def crop_one(raster: SceneRaster, centers: torch.Tensor, cell_m: float = CELL_M) -> torch.Tensor:
    """Maps around ``centers`` (B, 2) of one raster; coarser cells than the raster's read its
    area-pooled copy (``SceneRaster.pooled``)."""
    B = centers.shape[0]
    grid, extent = raster.pooled(pool_factor(cell_m))
    return crop(grid.expand(B, -1, -1, -1), raster.lo.expand(B, 2), extent.expand(B, 2), centers, cell_m)


def pool_factor(cell_m: float) -> int:
    """How many raster cells a side a map cell of ``cell_m`` spans; ``cell_m`` must be a whole multiple of CELL_M."""
    factor = round(cell_m / CELL_M)
    if factor < 1 or abs(factor * CELL_M - cell_m) > 1e-6:
        raise ValueError(f"map cells of {cell_m} m: use a whole multiple of the raster's {CELL_M} m")
    return factor


def goal_channel(centers: torch.Tensor, goals: torch.Tensor, cell_m: float = CELL_M) -> torch.Tensor:
    """(B, 1, MAP_CELLS, MAP_CELLS): exp(-|x - G|^2 / (2 cell_m^2)) over the cell centres x of
    maps around ``centers`` (B, 2), for goals ``goals`` (B, 2)."""
    xy = _cell_centres(centers, cell_m)
    d2 = ((xy - goals[:, None, None]) ** 2).sum(-1)
    return torch.exp(-d2 / (2 * cell_m ** 2))[:, None]


@dataclass(frozen=True)
class MapView:
    """What a model reads of the scene: the local map, optionally a coarse map around it, and
    optionally a goal channel beside each; ``read`` stacks them as (B, channels, M, M)."""

    coarse_cell_m: float = 0.0  # 0: no coarse map
    goal_map: bool = False

    def __post_init__(self):
        if self.coarse_cell_m and (self.coarse_cell_m < 0 or pool_factor(self.coarse_cell_m) < 2):
            raise ValueError(f"coarse_cell_m {self.coarse_cell_m}: use 0 (none) or a multiple of {CELL_M} m, "
                             f"at least {2 * CELL_M} m")

    @property
    def scales_m(self) -> tuple[float, ...]:
        """The cell sizes of the maps read, local first."""
        return (CELL_M, self.coarse_cell_m) if self.coarse_cell_m else (CELL_M,)

    @property
    def channels_per_scale(self) -> int:
        """Channels per map: the obstacles, and the goal with ``goal_map``."""
        return 2 if self.goal_map else 1

    def read(self, rasters: list[SceneRaster], centers: torch.Tensor, goals: torch.Tensor) -> torch.Tensor:
        """Maps (B, channels, M, M) at ``centers`` (B, 2), row i from ``rasters[i]`` (or all from
        ``rasters[0]`` when it is the only one). Channels, in order: for each of ``scales_m``,
        the obstacles, then (``goal_map``) the goal."""
        if len(rasters) not in (1, len(centers)):
            raise ValueError(f"{len(rasters)} rasters for {len(centers)} positions: give one, or one per position")
        out = []
        for cell_m in self.scales_m:
            if len(rasters) == 1:
                out.append(crop_one(rasters[0], centers, cell_m))
            else:
                out.append(torch.cat([crop_one(r, c[None], cell_m) for r, c in zip(rasters, centers)]))
            if self.goal_map:
                out.append(goal_channel(centers, goals, cell_m))
        return torch.cat(out, 1)


class MapEncoder(nn.Module):
    """A small CNN: a map (B, C, 48, 48) -> tokens (B, 36, W), a 6 x 6 grid with position embeddings."""

    def __init__(self, width: int = 128, channels: int = 1):
        super().__init__()
        self.net = nn.Sequential(
            nn.Conv2d(channels, 16, 3, 2, 1), nn.GELU(),    # 24
            nn.Conv2d(16, 32, 3, 2, 1), nn.GELU(),   # 12
            nn.Conv2d(32, 64, 3, 2, 1), nn.GELU())   # 6
        self.proj = nn.Linear(64, width)
        self.pos = nn.Parameter(torch.zeros((MAP_CELLS // 8) ** 2, width))
        nn.init.normal_(self.pos, std=0.02)

    def forward(self, maps: torch.Tensor) -> torch.Tensor:
        h = self.net(maps)  # (B, 64, 6, 6)
        return self.proj(h.flatten(2).transpose(1, 2)) + self.pos


class ViewEncoder(nn.Module):
    """A ``MapView``'s maps (B, channels, M, M) -> tokens (B, 36 x scales, W): one ``MapEncoder`` per scale."""

    def __init__(self, view: MapView, width: int):
        super().__init__()
        self.view = view
        c = view.channels_per_scale
        self.local = MapEncoder(width, c)
        self.coarse = MapEncoder(width, c) if view.coarse_cell_m else None

    def forward(self, maps: torch.Tensor) -> torch.Tensor:
        c = self.view.channels_per_scale
        tokens = self.local(maps[:, :c])
        if self.coarse is not None:
            tokens = torch.cat([tokens, self.coarse(maps[:, c:2 * c])], 1)
        return tokens


def encoder_for(view: MapView, width: int) -> nn.Module:
    """The plain ``MapEncoder`` for the default view (the shipped checkpoints' weights), else a ``ViewEncoder``."""
    return MapEncoder(width) if view == MapView() else ViewEncoder(view, width)
