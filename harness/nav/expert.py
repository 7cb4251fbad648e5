"""The navigation expert: shortest paths on the inflated free space, refined to the step limit.

1. The cells with clearance >= r + ``EXPERT_MARGIN_M`` (``harness.nav.occupancy``) are the
   nodes of an 8-connected grid graph, edges weighted by their length (res or res sqrt 2);
   ``scipy.sparse.csgraph.dijkstra`` gives the shortest grid path.
2. String pulling: from each kept point, the path jumps to the farthest later cell that the
   straight segment reaches without leaving the inflated free space; the result is the
   any-angle shortest path up to the grid.
3. Refinement, as the paper's: each segment is cut into ceil(length / 0.08 m) equal steps, so
   no step exceeds ``MAX_STEP_M``.

Problems: a start cell, then a target among the cells whose geodesic distance from it
asks for about ``steps_range`` steps (the paper's trajectories: 32 to 120 steps, 60 on
average); a draw whose refined path falls outside the range is rejected, with its reason.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra

from harness.nav.occupancy import INFLATED, Occupancy

MAX_STEP_M = 0.08  # the paper's largest move per planning step


@dataclass(frozen=True)
class NavProblem:
    """A start and a target on the floor, and the expert path's length and steps between them."""

    index: int
    start_m: tuple[float, float]
    target_m: tuple[float, float]
    expert_length_m: float  # the expert path's length: SPL's shortest path
    expert_steps: int

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> "NavProblem":
        start, target = tuple(float(x) for x in d["start_m"]), tuple(float(x) for x in d["target_m"])
        if len(start) != 2 or len(target) != 2 or not np.isfinite([*start, *target]).all():
            raise ValueError("start_m and target_m need 2 finite numbers each")
        length, steps = float(d["expert_length_m"]), int(d["expert_steps"])
        if not (np.isfinite(length) and length >= 0) or steps < 0:
            raise ValueError(f"expert_length_m must be a finite number >= 0 and expert_steps >= 0, not {length}, {steps}")
        return cls(int(d["index"]), start, target, length, steps)


@dataclass(frozen=True)
class ProblemConfig:
    steps_range: tuple[int, int] = (32, 120)  # the paper's shortest and longest trajectories
    asked_steps: tuple[int, int] = (32, 92)  # the target's geodesic distance is drawn from this, in steps
    max_attempts_factor: int = 4


class GridGraph:
    """The inflated free space of one occupancy grid as a weighted graph."""

    def __init__(self, occ: Occupancy, need_m: float = INFLATED):
        self.occ, self.need_m = occ, need_m
        free = occ.free(need_m)
        self.node = -np.ones(free.shape, int)
        self.cells = np.argwhere(free)  # (n, 2): (i, j) of node k
        self.node[free] = np.arange(len(self.cells))
        rows, cols, w = [], [], []
        h, wd = free.shape
        for di, dj in ((0, 1), (1, 0), (1, 1), (1, -1)):
            i0, i1, j0, j1 = max(0, -di), h - max(0, di), max(0, -dj), wd - max(0, dj)
            both = free[i0:i1, j0:j1] & free[i0 + di:i1 + di, j0 + dj:j1 + dj]
            ii, jj = np.nonzero(both)
            ii, jj = ii + i0, jj + j0
            rows.append(self.node[ii, jj])
            cols.append(self.node[ii + di, jj + dj])
            w.append(np.full(len(ii), occ.res_m * np.hypot(di, dj)))
        r, c, ww = np.concatenate(rows), np.concatenate(cols), np.concatenate(w)
        n = len(self.cells)
        self.graph = csr_matrix((np.concatenate([ww, ww]), (np.concatenate([r, c]), np.concatenate([c, r]))), (n, n))

    def node_of(self, xy) -> int:
        i, j = self.occ.cell(xy)
        return int(self.node[i[0], j[0]])

    def xy(self, k) -> np.ndarray:
        c = self.cells[np.atleast_1d(k)]
        return self.occ.centers(c[:, 0], c[:, 1])

    def distances(self, source: int) -> tuple[np.ndarray, np.ndarray]:
        """Geodesic distances from node ``source`` to every node, and the predecessor tree."""
        return dijkstra(self.graph, indices=source, return_predecessors=True)

    def path(self, source: int, target: int, pred: np.ndarray | None = None) -> np.ndarray | None:
        """The grid path's cell centres (n, 2) from ``source`` to ``target``, or None if unreachable."""
        if pred is None:
            _, pred = self.distances(source)
        if target != source and pred[target] < 0:
            return None
        ks = [target]
        while ks[-1] != source:
            ks.append(int(pred[ks[-1]]))
        return self.xy(ks[::-1])


def pull_string(occ: Occupancy, pts: np.ndarray, need_m: float = INFLATED) -> np.ndarray:
    """The grid path shortened by line of sight: its corners (first and last point kept)."""
    out, anchor = [pts[0]], 0
    k = 1
    while k < len(pts):
        if occ.segment_clear(pts[anchor], pts[k], need_m):
            k += 1
            continue
        anchor = k - 1 if k - 1 > anchor else k  # a grid edge is kept even if its segment grazes a cell
        out.append(pts[anchor])
        k = anchor + 1
    out.append(pts[-1])
    return np.asarray(out)


def refine(corners: np.ndarray, max_step_m: float = MAX_STEP_M) -> np.ndarray:
    """Waypoints along ``corners``, each segment cut into ceil(length / max_step_m) equal steps."""
    out = [corners[:1]]
    for a, b in zip(corners[:-1], corners[1:]):
        n = int(np.ceil(np.hypot(*(b - a)) / max_step_m - 1e-12))
        if n > 0:
            out.append(a + (b - a) * (np.arange(1, n + 1) / n)[:, None])
    return np.concatenate(out)


def path_length_m(path: np.ndarray) -> float:
    return float(np.hypot(*np.diff(path, axis=0).T).sum()) if len(path) > 1 else 0.0


def plan(graph: GridGraph, start_m, target_m) -> np.ndarray | None:
    """The expert's refined path from ``start_m`` to ``target_m`` (both ends exact), or None."""
    s, t = graph.node_of(start_m), graph.node_of(target_m)
    if s < 0 or t < 0:
        return None
    grid = graph.path(s, t)
    if grid is None:
        return None
    grid = np.concatenate([[np.asarray(start_m, float)], grid[1:-1], [np.asarray(target_m, float)]]) \
        if len(grid) > 1 else np.stack([np.asarray(start_m, float), np.asarray(target_m, float)])
    return refine(pull_string(graph.occ, grid, graph.need_m))


def make_problems(graph: GridGraph, n: int, rng: np.random.Generator,
                  config: ProblemConfig = ProblemConfig()) -> tuple[list[NavProblem], list[np.ndarray], list[str]]:
    """Up to ``n`` problems with their expert paths, and the reasons draws were rejected."""
    problems, paths, rejected = [], [], []
    lo, hi = config.steps_range
    for _ in range(config.max_attempts_factor * n):
        if len(problems) == n:
            break
        s = int(rng.integers(len(graph.cells)))
        dist, pred = graph.distances(s)
        want = float(rng.uniform(*config.asked_steps)) * MAX_STEP_M
        near = np.flatnonzero(np.abs(dist - want) < 0.15)
        if not len(near):
            rejected.append(f"no target {want:.2f} m from the start")
            continue
        t = int(near[rng.integers(len(near))])
        grid = graph.path(s, t, pred)
        path = refine(pull_string(graph.occ, grid, graph.need_m))
        steps = len(path) - 1
        if not lo <= steps <= hi:
            rejected.append(f"expert path of {steps} steps, outside [{lo}, {hi}]")
            continue
        problems.append(NavProblem(len(problems), tuple(float(x) for x in path[0]), tuple(float(x) for x in path[-1]),
                                   round(path_length_m(path), 6), steps))
        paths.append(path)
    return problems, paths, rejected
