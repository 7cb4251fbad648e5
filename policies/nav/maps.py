"""The scene as the navigation planners see it: an egocentric occupancy map made from the cloud.

The observation's cloud (floor, walls, furniture) is cut at ``OBSTACLE_Z_M`` above the floor:
the points above are obstacles for a robot of infinite height, the floor's are not. They are
binned into a global raster of ``CELL_M`` cells (1 where a cell holds an obstacle point, and
1 outside the cloud's extent), once per scene. Each window or planning step reads a
``MAP_CELLS`` x ``MAP_CELLS`` crop centred on the robot (bilinear, ``grid_sample``), so the
model works in the robot's frame, translated, not turned: the map's x and y are the world's.
"""

from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

OBSTACLE_Z_M = 0.05
CELL_M = 0.1
MAP_CELLS = 48  # a 4.8 m square around the robot
PAD_CELLS = 40  # the global raster extends this far past the cloud (outside: occupied)


class SceneRaster:
    """A cloud's obstacle points binned on a global grid; ``crop`` reads maps around positions."""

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


def crop(grids: torch.Tensor, los: torch.Tensor, extents: torch.Tensor, centers: torch.Tensor) -> torch.Tensor:
    """Maps (B, 1, MAP_CELLS, MAP_CELLS) around ``centers`` (B, 2), from each row's raster
    ``grids`` (B, 1, R, C) with origins ``los`` (B, 2) and sizes ``extents`` (B, 2)."""
    half = MAP_CELLS * CELL_M / 2
    offs = (torch.arange(MAP_CELLS, dtype=torch.float32) + 0.5) * CELL_M - half
    gy, gx = torch.meshgrid(offs, offs, indexing="ij")
    xy = torch.stack([gx, gy], -1)[None] + centers[:, None, None]  # (B, M, M, 2) world points
    norm = (xy - los[:, None, None]) / extents[:, None, None] * 2 - 1
    return F.grid_sample(grids, norm.to(grids.dtype), mode="bilinear", padding_mode="border", align_corners=False)


def crop_one(raster: SceneRaster, centers: torch.Tensor) -> torch.Tensor:
    B = centers.shape[0]
    return crop(raster.grid.expand(B, -1, -1, -1), raster.lo.expand(B, 2), raster.extent.expand(B, 2), centers)


class MapEncoder(nn.Module):
    """A small CNN: the map (B, 1, 48, 48) -> tokens (B, 36, W), a 6 x 6 grid with position embeddings."""

    def __init__(self, width: int = 128):
        super().__init__()
        self.net = nn.Sequential(
            nn.Conv2d(1, 16, 3, 2, 1), nn.GELU(),    # 24
            nn.Conv2d(16, 32, 3, 2, 1), nn.GELU(),   # 12
            nn.Conv2d(32, 64, 3, 2, 1), nn.GELU())   # 6
        self.proj = nn.Linear(64, width)
        self.pos = nn.Parameter(torch.zeros((MAP_CELLS // 8) ** 2, width))
        nn.init.normal_(self.pos, std=0.02)

    def forward(self, maps: torch.Tensor) -> torch.Tensor:
        h = self.net(maps)  # (B, 64, 6, 6)
        return self.proj(h.flatten(2).transpose(1, 2)) + self.pos
