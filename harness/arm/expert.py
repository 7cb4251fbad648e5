"""The expert: OMPL RRTConnect in the 7-D joint space, checked by MuJoCo collisions.

States are checked by ``CollisionChecker`` with ``clearance_m`` (1 cm) to the table
and obstacles, so the executed arm, which lags its waypoints, still clears them; motions by OMPL's discrete motion validator
at ``resolution`` (a fraction of the space's extent; the default gives steps of about
``check_step`` rad). The solution is simplified (``simplifyMax``, deterministic) and
resampled to waypoints at most ``waypoint_step`` rad apart.

OMPL's random seed can be set once per process, before its first random draw
(``seed_process``); the data engine therefore plans each scene in a fresh process
seeded from the scene, so the same scene gives the same paths.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from harness.arm.collision import CLEARANCE_M, CollisionChecker


@dataclass(frozen=True)
class ExpertConfig:
    time_limit_s: float = 5.0
    check_step: float = 0.01  # rad between collision checks along a motion
    waypoint_step: float = 0.05  # rad between output waypoints
    range_: float = 0.0  # RRTConnect extension length; 0 lets OMPL choose
    clearance_m: float = CLEARANCE_M  # states must clear the table and obstacles by this much


def seed_process(seed: int) -> None:
    """Seed OMPL for this process; must run before any planner is made."""
    from ompl import util as ou

    ou.RNG.setSeed(int(seed) % (2**31 - 1) + 1)


def _quiet_ompl() -> None:
    from ompl import util as ou

    ou.setLogLevel(ou.LogLevel.LOG_ERROR)


class Expert:
    """Plans with ``checker``; build it with ``config.clearance_m`` (``Expert.for_arm`` does)."""

    @classmethod
    def for_arm(cls, arm, config: ExpertConfig = ExpertConfig()) -> "Expert":
        return cls(CollisionChecker(arm, config.clearance_m), config)

    def __init__(self, checker: CollisionChecker, config: ExpertConfig = ExpertConfig()):
        from ompl import base as ob

        _quiet_ompl()
        self.checker, self.config = checker, config
        lim = checker.arm.limits
        self.space = ob.RealVectorStateSpace(7)
        bounds = ob.RealVectorBounds(7)
        for i in range(7):
            bounds.setLow(i, float(lim[i, 0]))
            bounds.setHigh(i, float(lim[i, 1]))
        self.space.setBounds(bounds)
        self.resolution = config.check_step / self.space.getMaximumExtent()

    def _state(self, q):
        s = self.space.allocState()
        for i in range(7):
            s[i] = float(q[i])
        return s

    def plan(self, q_start: np.ndarray, q_goal: np.ndarray) -> tuple[np.ndarray | None, str | None]:
        """A waypoint path (T, 7) from start to goal, or None and the reason."""
        from ompl import geometric as og

        for name, q in (("start", q_start), ("goal", q_goal)):
            hit = self.checker.first_collision(np.asarray(q, float))
            if hit:
                return None, f"{name} in collision: {hit}"
        ss = og.SimpleSetup(self.space)
        ss.setStateValidityChecker(lambda s: bool(self.checker.is_valid([s[i] for i in range(7)])))
        si = ss.getSpaceInformation()
        si.setStateValidityCheckingResolution(self.resolution)
        planner = og.RRTConnect(si)
        if self.config.range_ > 0:
            planner.setRange(self.config.range_)
        ss.setPlanner(planner)
        ss.setStartAndGoalStates(self._state(q_start), self._state(q_goal))
        status = ss.solve(self.config.time_limit_s)
        if not ss.haveExactSolutionPath():
            return None, f"no path within {self.config.time_limit_s} s ({status})"
        path = ss.getSolutionPath()
        og.PathSimplifier(si).simplifyMax(path)
        corners = np.array([[s[i] for i in range(7)] for s in path.getStates()])
        corners[0], corners[-1] = q_start, q_goal
        return resample(corners, self.config.waypoint_step), None


def resample(corners: np.ndarray, step: float) -> np.ndarray:
    """The polyline through ``corners`` (K, 7) with each segment cut evenly into pieces at
    most ``step`` long (OMPL's ``interpolate(count)`` spreads a count over segments and can
    leave a piece longer than the step)."""
    out = [corners[:1]]
    for a, b in zip(corners[:-1], corners[1:]):
        n = max(1, int(np.ceil(np.linalg.norm(b - a) / step)))
        out.append(a + (b - a) * (np.arange(1, n + 1)[:, None] / n))
    return np.concatenate(out)


def path_is_valid(checker: CollisionChecker, path: np.ndarray, step: float) -> bool:
    """Every waypoint and every point between them, ``step`` rad apart, is collision-free."""
    for a, b in zip(path[:-1], path[1:]):
        n = max(1, int(np.ceil(np.linalg.norm(b - a) / step)))
        for t in np.linspace(0.0, 1.0, n + 1):
            if not checker.is_valid(a + t * (b - a)):
                return False
    return True
