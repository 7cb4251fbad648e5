"""A scene's floor as an occupancy grid, and the robot-radius inflation.

Cell (i, j) is the square of side ``res_m`` whose centre is ``origin_m + ((j + 0.5), (i + 0.5)) res_m``
(row i along y, column j along x). A cell is *blocked* when its centre lies in a wall's or a
piece of furniture's footprint. ``clearance_m`` is each free cell's distance to the nearest
blocked centre (``scipy.ndimage.distance_transform_edt``); it exceeds the exact distance to
the nearest footprint by at most ``res_m / sqrt(2)``. The robot (a cylinder of radius r) may
stand where the clearance is above r; the expert keeps ``EXPERT_MARGIN_M`` more, which covers
the grid's error and the servo's lag.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from harness.nav.scene import ROBOT_RADIUS_M, NavScene, Piece

EXPERT_MARGIN_M = 0.03
INFLATED = ROBOT_RADIUS_M + EXPERT_MARGIN_M  # the clearance the expert and the problem sampler keep
_EIGHT = np.ones((3, 3), bool)


@dataclass(frozen=True)
class Occupancy:
    origin_m: tuple[float, float]
    res_m: float
    blocked: np.ndarray  # (rows, cols) bool

    @classmethod
    def of(cls, scene: NavScene) -> "Occupancy":
        t, res = scene.config.wall_thickness_m, scene.config.grid_m
        w, d = scene.size_m
        origin = (-t, -t)
        shape = (int(np.ceil((d + 2 * t) / res)), int(np.ceil((w + 2 * t) / res)))
        occ = cls(origin, res, np.zeros(shape, bool))
        for p in scene.pieces:
            occ = occ.with_piece(p, copy=False)
        return occ

    def with_piece(self, p: Piece, copy: bool = True) -> "Occupancy":
        """This grid with ``p``'s footprint blocked too."""
        blocked = self.blocked.copy() if copy else self.blocked
        (i0, i1), (j0, j1) = self._span(p.center_m[1], p.bound_m, 0), self._span(p.center_m[0], p.bound_m, 1)
        if i1 > i0 and j1 > j0:
            jj, ii = np.meshgrid(np.arange(j0, j1), np.arange(i0, i1))
            xy = self.centers(ii.ravel(), jj.ravel())
            blocked[i0:i1, j0:j1] |= p.contains(xy).reshape(ii.shape)
        return Occupancy(self.origin_m, self.res_m, blocked)

    def _span(self, c: float, r: float, axis: int) -> tuple[int, int]:
        n = self.blocked.shape[axis]
        o = self.origin_m[1 - axis]
        lo = int(np.floor((c - r - o) / self.res_m)) - 1
        hi = int(np.ceil((c + r - o) / self.res_m)) + 1
        return max(lo, 0), min(hi, n)

    def centers(self, i: np.ndarray, j: np.ndarray) -> np.ndarray:
        """The world (x, y) of the centres of cells (i, j)."""
        return np.column_stack([self.origin_m[0] + (np.asarray(j) + 0.5) * self.res_m,
                                self.origin_m[1] + (np.asarray(i) + 0.5) * self.res_m])

    def cell(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The (i, j) of the cells holding the points ``xy`` (N, 2), clipped to the grid."""
        xy = np.atleast_2d(np.asarray(xy, float))
        j = np.clip(np.floor((xy[:, 0] - self.origin_m[0]) / self.res_m).astype(int), 0, self.blocked.shape[1] - 1)
        i = np.clip(np.floor((xy[:, 1] - self.origin_m[1]) / self.res_m).astype(int), 0, self.blocked.shape[0] - 1)
        return i, j

    @property
    def clearance_m(self) -> np.ndarray:
        c = self.__dict__.get("_clearance")
        if c is None:
            c = (ndimage.distance_transform_edt(~self.blocked) * self.res_m).astype(np.float32)
            object.__setattr__(self, "_clearance", c)
        return c

    def free(self, need_m: float = INFLATED) -> np.ndarray:
        """Cells whose clearance is at least ``need_m`` (the inflated free space)."""
        return self.clearance_m >= need_m

    def clearance_at(self, xy: np.ndarray) -> np.ndarray:
        """The clearance of the cells holding the points ``xy`` (N, 2)."""
        i, j = self.cell(xy)
        return self.clearance_m[i, j]

    def connected(self, need_m: float = INFLATED) -> bool:
        """Whether the inflated free space is one region (8-connected)."""
        _, n = ndimage.label(self.free(need_m), structure=_EIGHT)
        return n == 1

    def segment_clear(self, a: np.ndarray, b: np.ndarray, need_m: float = INFLATED) -> bool:
        """Whether every point of the segment a-b (sampled at a quarter cell) has ``need_m`` clearance."""
        n = max(2, int(np.ceil(np.hypot(*(np.asarray(b) - a)) / (self.res_m / 4))) + 1)
        pts = np.linspace(a, b, n)
        return bool((self.clearance_at(pts) >= need_m).all())

    def to_array(self) -> np.ndarray:
        """uint8 grid for ``occupancy.npy``: 0 free for the robot (inflated), 1 blocked, 2 within the inflation."""
        out = np.where(self.blocked, 1, np.where(self.free(), 0, 2))
        return out.astype(np.uint8)
