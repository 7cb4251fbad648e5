"""Training data for the arm planners: windows of the expert paths of a clutter dataset's split.

``PathData`` holds every expert path of the split (the OMPL waypoints ``clutter-make`` stored,
at most 0.05 rad apart, the path the ``replay`` planner plays one waypoint per planning step),
its goal joints, its scene's row, and each scene's 4,096-point cloud (K, N, 3).

A window at the current frame s of a path p (0 <= s < L_p - 1) with k history frames is the
frames s - k + 1, ..., s - k + H, clamped to the path, so the history before the start repeats
the start (as the executor pads its history) and the future past the goal repeats the goal:
frames 0 .. k - 1 are what the arm has done, frame k - 1 is where it is, frame k is the next
target. ``batch`` draws ``scenes_per_batch`` scenes, then paths of each scene, then s and k
uniformly (k in a given range), with a torch generator, and returns a TensorDict with ``traj`` (B, H, 7), ``goal``
(B, 7), ``k`` (B,) and ``scene_index`` (B,), each window's row in the clouds returned beside it.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from tensordict import TensorDict

from harness.api import DatasetError, load_problems, load_scene, load_trajectories, scene_ids


@dataclass
class PathData:
    waypoints: torch.Tensor  # (M, 7) all paths, concatenated
    offsets: torch.Tensor  # (P + 1,) path p is waypoints[offsets[p]:offsets[p + 1]]
    goals: torch.Tensor  # (P, 7)
    scene_of: torch.Tensor  # (P,) row in clouds
    clouds: torch.Tensor  # (K, N, 3)
    scene_ids: list[int]
    sha256: str

    @classmethod
    def load(cls, root: str | Path, split: str = "train", max_scenes: int | None = None) -> "PathData":
        ids = scene_ids(root, split)[:max_scenes]
        if not ids:
            raise DatasetError(f"split {split!r} of {root} has no scenes")
        paths, goals, scene_of, clouds = [], [], [], []
        for row, sid in enumerate(ids):
            _, cloud = load_scene(root, sid)
            problems, trajs = load_problems(root, sid), load_trajectories(root, sid)
            for p, path in zip(problems, trajs):
                if len(path) >= 2:
                    paths.append(np.asarray(path, np.float32))
                    goals.append(np.asarray(p.q_goal, np.float32))
                    scene_of.append(row)
            clouds.append(np.asarray(cloud, np.float32))
        if not paths:
            raise DatasetError(f"split {split!r} of {root} has no expert paths")
        wp = np.concatenate(paths)
        h = hashlib.sha256()
        for a in (wp, np.stack(goals), np.stack(clouds)):
            h.update(np.ascontiguousarray(a).tobytes())
        return cls(torch.as_tensor(wp), torch.as_tensor(np.cumsum([0] + [len(p) for p in paths])),
                   torch.as_tensor(np.stack(goals)), torch.as_tensor(scene_of), torch.as_tensor(np.stack(clouds)),
                   list(ids), h.hexdigest())

    @property
    def n_paths(self) -> int:
        return len(self.goals)

    @property
    def paths_of(self) -> list[torch.Tensor]:
        if not hasattr(self, "_paths_of"):
            self._paths_of = [torch.nonzero(self.scene_of == k).flatten() for k in range(len(self.clouds))]
        return self._paths_of

    def windows(self, paths: torch.Tensor, s: torch.Tensor, k: torch.Tensor, horizon: int) -> torch.Tensor:
        """Windows (B, H, 7) of ``paths`` (B,) at current frames ``s`` (B,) with ``k`` (B,) history frames."""
        start, length = self.offsets[paths], self.offsets[paths + 1] - self.offsets[paths]
        idx = s[:, None] - k[:, None] + 1 + torch.arange(horizon)[None]
        idx = torch.minimum(idx.clamp_min(0), (length - 1)[:, None])
        return self.waypoints[start[:, None] + idx]

    def batch(self, size: int, generator: torch.Generator, horizon: int, fixed: tuple[int, int],
              scenes_per_batch: int = 8) -> tuple[TensorDict, torch.Tensor, torch.Tensor]:
        """``size`` windows; history lengths k uniform in ``fixed`` = (lo, hi), both included."""
        usable = torch.as_tensor([c for c in range(len(self.clouds)) if len(self.paths_of[c])])
        n = min(scenes_per_batch, len(usable))
        chosen = usable[torch.randperm(len(usable), generator=generator)[:n]]
        per = max(1, size // n)
        paths = torch.cat([self.paths_of[c][torch.randint(0, len(self.paths_of[c]), (per,), generator=generator)]
                           for c in chosen.tolist()])
        length = self.offsets[paths + 1] - self.offsets[paths]
        s = (torch.rand(len(paths), generator=generator) * (length - 1)).long()
        k = torch.randint(fixed[0], fixed[1] + 1, (len(paths),), generator=generator)
        td = TensorDict({"traj": self.windows(paths, s, k, horizon), "goal": self.goals[paths], "k": k,
                         "scene_index": torch.arange(n).repeat_interleave(per)}, batch_size=[len(paths)])
        return td, self.clouds[chosen], chosen
