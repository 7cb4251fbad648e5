"""Navigation planners that come with the benchmark. Learned planners use the same interface.

l2      The paper's deterministic baseline: a step of at most 0.08 m straight toward the
        target, p' = p + min(1, 0.08 / ||g - p||) (g - p); it ignores the scene.
astar   The expert as an upper reference: at reset, the shortest path on the episode's
        inflated occupancy grid (``harness.nav.expert``), refined to 0.08 m steps, then played.
replay  Plays the stored expert path of the problem.

A played path aims at waypoint k + 1 at step k (then holds the last), each step capped at
the step limit from the measured position, so the servo's lag never makes a step too long.
Planners are named through ``harness.registry`` (kind ``nav_planner``).
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np

from harness.nav.execute import NavEpisode
from harness.nav.expert import MAX_STEP_M, GridGraph, plan
from harness.nav.occupancy import Occupancy
from harness.nav.scene import NavScene


def capped_step(position: np.ndarray, toward: np.ndarray, max_step_m: float = MAX_STEP_M) -> np.ndarray:
    """The point at most ``max_step_m`` from ``position`` on the way to ``toward``."""
    px, py = float(position[0]), float(position[1])
    dx, dy = float(toward[0]) - px, float(toward[1]) - py
    n = math.hypot(dx, dy)
    f = min(1.0, max_step_m / n) if n > 0 else 0.0
    return np.array([px + dx * f, py + dy * f])


class L2NavPlanner:
    def __init__(self, max_step_m: float = MAX_STEP_M):
        self.max_step_m = max_step_m

    def reset(self, episode: NavEpisode) -> None:
        pass

    def act(self, obs: dict) -> np.ndarray:
        return capped_step(obs["position"], obs["target"], self.max_step_m)


class _Follower:
    def __init__(self):
        self.path: np.ndarray | None = None

    def act(self, obs: dict) -> np.ndarray:
        k = min(int(obs["step"]) + 1, len(self.path) - 1)
        return capped_step(obs["position"], self.path[k])


@lru_cache(maxsize=4)
def _graph(scene_json: str) -> GridGraph:
    import json

    return GridGraph(Occupancy.of(NavScene.from_dict(json.loads(scene_json))))


class AStarNavPlanner(_Follower):
    def reset(self, episode: NavEpisode) -> None:
        p = episode.problem
        path = plan(_graph(episode.scene.to_json()), p.start_m, p.target_m)
        self.path = path if path is not None else np.stack([np.asarray(p.start_m, float)])  # no path: hold still


class ReplayNavPlanner(_Follower):
    def reset(self, episode: NavEpisode) -> None:
        if episode.trajectory is None:
            raise ValueError("replay needs the stored expert path, and this episode has none")
        self.path = np.asarray(episode.trajectory, float)


def resolve_nav_planner(spec: str, options: dict | None = None):
    """A registered navigation planner name or ``module:factory`` as a planner (reset/act); a
    factory may also return a TensorDict module honouring ``NavEnv``'s keys (``harness.contract``)."""
    from harness.registry import RegistryError, make

    obj = make("nav_planner", spec, options)
    if callable(getattr(obj, "act", None)) and callable(getattr(obj, "reset", None)):
        return obj
    from tensordict.nn import TensorDictModuleBase

    if isinstance(obj, TensorDictModuleBase):
        from harness.nav.module_planner import NavModulePlanner

        return NavModulePlanner(obj)
    raise RegistryError(f"{spec!r} returned a {type(obj).__name__}: neither a planner (reset/act) nor a "
                        "TensorDict module")
