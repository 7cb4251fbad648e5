"""The navigation baselines with the diffusion planner's clearance step, for a fair comparison.

    PYTHONPATH=scripts harness nav-eval --planner nav_clear_baselines:l2 --param clear_steps=40 ...
    PYTHONPATH=scripts harness nav-eval --planner nav_clear_baselines:bc ...

Each factory wraps a planner so that every waypoint it sends is moved off the obstacle points
of the observed cloud by ``policies.nav.plan.clear_sent``, as ``NavDiffusionPlanner``'s
``clear_steps`` does: the step is then not what separates the diffusion planner from them.
"""

from __future__ import annotations

import numpy as np

from harness.api import ROBOT_RADIUS_M
from harness.nav.planners import L2NavPlanner
from policies.nav.maps import SceneRaster
from policies.nav.plan import clear_sent


class Cleared:
    def __init__(self, inner, clear_steps: int = 40, clear_margin: float = 0.02):
        self.inner, self.clear_steps, self.reach_m = inner, int(clear_steps), ROBOT_RADIUS_M + clear_margin
        self.settings = {"clear_steps": int(clear_steps), "clear_margin": clear_margin,
                         **getattr(inner, "settings", {})}

    def identity(self) -> dict:
        inner = self.inner.identity() if callable(getattr(self.inner, "identity", None)) else {}
        return {**inner, "settings": self.settings}

    def reset(self, episode) -> None:
        self.inner.reset(episode)
        self._points = None

    def act(self, obs: dict) -> np.ndarray:
        if self._points is None:
            self._points = SceneRaster(np.asarray(obs["cloud"])).obstacles.numpy()
        w = np.asarray(self.inner.act(obs), float)
        return clear_sent(np.asarray(obs["position"], float), w, self._points, self.reach_m, self.clear_steps)


def l2(clear_steps: int = 40, clear_margin: float = 0.02) -> Cleared:
    return Cleared(L2NavPlanner(), clear_steps, clear_margin)


def bc(clear_steps: int = 40, clear_margin: float = 0.02) -> Cleared:
    from policies import shipped

    return Cleared(shipped.nav_bc(), clear_steps, clear_margin)
