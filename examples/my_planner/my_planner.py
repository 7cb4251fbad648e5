"""A harness plug-in: a greedy joint-space planner that takes random detours when it stalls.

At each planning step it moves the joint target a capped step toward the goal,

    q_target = q + min(1, max_step / ||q_goal - q||) (q_goal - q),

like the benchmark's ``l2``. When the last ``window`` steps brought the arm less than
``stall_rad`` closer to the goal (it is pressed against an obstacle), it instead takes
``detour_steps`` steps of ``max_step`` in one random direction, then heads for the goal again.
The detours are drawn from a generator seeded by (seed, scene id, problem index), so a rerun
gives the same rows.

It reads only the observation plan-eval gives every planner (``q``, ``q_goal``, ``step``) and
harness's public API; ``make`` is the factory the entry point names, and its keyword
arguments are plan-eval's ``--param`` options.
"""

from __future__ import annotations

import numpy as np

from harness.api import arm_description


class GreedyDetourPlanner:
    def __init__(self, max_step: float = 0.1, window: int = 10, stall_rad: float = 0.05, detour_steps: int = 8,
                 seed: int = 0):
        if max_step <= 0 or window < 1 or detour_steps < 1:
            raise ValueError("max_step must be > 0, window and detour_steps at least 1")
        limits = arm_description().joint_limits
        self.lo, self.hi = limits[:, 0], limits[:, 1]
        self.max_step, self.window, self.stall_rad, self.detour_steps, self.seed = (
            max_step, window, stall_rad, detour_steps, seed)

    def reset(self, episode) -> None:
        ids = [self.seed, int(episode.scene.scene_id), int(episode.problem.index)]
        self.rng = np.random.default_rng(ids)
        self.errors: list[float] = []
        self.detour: np.ndarray | None = None
        self.detour_left = 0

    def act(self, obs: dict) -> np.ndarray:
        q, goal = np.asarray(obs["q"], float), np.asarray(obs["q_goal"], float)
        delta = goal - q
        error = float(np.linalg.norm(delta))
        self.errors.append(error)
        stalled = len(self.errors) > self.window and self.errors[-self.window - 1] - error < self.stall_rad
        if self.detour_left == 0 and stalled and error > self.max_step:
            d = self.rng.normal(size=q.shape)
            self.detour, self.detour_left = d / np.linalg.norm(d), self.detour_steps
            self.errors.clear()  # judge progress afresh after the detour
        if self.detour_left > 0:
            self.detour_left -= 1
            target = q + self.max_step * self.detour
        else:
            target = q + delta * min(1.0, self.max_step / error) if error > 0 else q
        return np.clip(target, self.lo, self.hi)


def make(**options) -> GreedyDetourPlanner:
    """The entry point's factory: ``--param max_step=0.05`` arrives as ``make(max_step=0.05)``."""
    return GreedyDetourPlanner(**options)
