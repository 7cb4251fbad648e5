"""Training windows of a nav-make dataset's expert paths.

``NavPaths`` holds every expert path of a split (the 0.08 m waypoints ``nav-make`` stored), its
scene's row, and each scene's ``SceneRaster`` (from its cloud, as the planner builds it from the
observation). A window at current frame s of a path (0 <= s < L - 1) with k history frames is
frames s - k + 1 .. s - k + H, clamped to the path: the history before the start repeats the
start (as the executor pads it), the future past the target repeats the target. ``batch`` draws
paths uniformly, then s and k, and reads each window's maps (``view``) at frame s.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from harness.api import NavDatasetError, load_nav_paths, load_nav_scene, nav_scene_ids
from policies.nav.maps import MapView, SceneRaster


@dataclass
class NavPaths:
    waypoints: torch.Tensor  # (M, 2)
    offsets: torch.Tensor  # (P + 1,)
    scene_of: torch.Tensor  # (P,)
    rasters: list[SceneRaster]
    scene_ids: list[int]
    sha256: str

    @classmethod
    def load(cls, root: str | Path, split: str = "train", scenes: list[int] | None = None) -> "NavPaths":
        ids = scenes if scenes is not None else nav_scene_ids(root, split)
        if not ids:
            raise NavDatasetError(f"split {split!r} of {root} has no scenes")
        paths, scene_of, rasters = [], [], []
        h = hashlib.sha256()
        for row, sid in enumerate(ids):
            _, cloud = load_nav_scene(root, sid)
            h.update(np.ascontiguousarray(cloud).tobytes())
            rasters.append(SceneRaster(cloud))
            for p in load_nav_paths(root, sid):
                if len(p) >= 2:
                    paths.append(np.asarray(p, np.float32))
                    scene_of.append(row)
        if not paths:
            raise NavDatasetError(f"split {split!r} of {root} has no expert paths")
        wp = np.concatenate(paths)
        h.update(wp.tobytes())
        return cls(torch.as_tensor(wp), torch.as_tensor(np.cumsum([0] + [len(p) for p in paths])),
                   torch.as_tensor(scene_of), rasters, list(ids), h.hexdigest())

    @property
    def n_paths(self) -> int:
        return len(self.scene_of)

    def stats(self) -> dict:
        """sigma_step (the expert steps' std per axis), and sigma_first, the scale of a window's first
        frame's offset from the current one: set to 8 sigma_step, since that offset is up to the
        history's length (at most H - 1 steps) and is held, never sampled."""
        steps = torch.cat([self.waypoints[a + 1:b] - self.waypoints[a:b - 1]
                           for a, b in zip(self.offsets[:-1].tolist(), self.offsets[1:].tolist())])
        return {"step_std": steps.std(0), "first_std": steps.std(0) * 8}

    def batch(self, size: int, generator: torch.Generator, horizon: int, fixed: tuple[int, int], view: MapView):
        paths = torch.randint(0, self.n_paths, (size,), generator=generator)
        start, length = self.offsets[paths], self.offsets[paths + 1] - self.offsets[paths]
        s = (torch.rand(size, generator=generator) * (length - 1)).long()
        k = torch.randint(fixed[0], fixed[1] + 1, (size,), generator=generator)
        idx = s[:, None] - k[:, None] + 1 + torch.arange(horizon)[None]
        idx = torch.minimum(idx.clamp_min(0), (length - 1)[:, None])
        traj = self.waypoints[start[:, None] + idx]
        goal = self.waypoints[start + length - 1]
        rows = self.scene_of[paths].tolist()
        maps = view.read([self.rasters[r] for r in rows], self.waypoints[start + s], goal)
        return traj, goal, k, maps
