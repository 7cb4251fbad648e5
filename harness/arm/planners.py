"""Planners that come with the benchmark. Learned planners use the same interface.

l2      The paper's deterministic baseline: a capped step toward the goal in joint space,
        q_target = clip(q + min(1, delta / ||q_goal - q||) (q_goal - q), joint limits);
        it ignores the scene. (The clip matters only when the measured joints sit a hair
        past a soft MuJoCo limit.)
goal    The blind lower reference: commands q_goal at every step, clipped to the joint limits
        (the PD controller does the rest); it ignores the scene and the path.
ompl    The expert as an upper reference: plans once per episode with RRTConnect on the
        episode's scene, then plays the waypoints, one per planning step.
replay  Plays the stored expert trajectory of the problem.

Every planner, these and anyone else's (the learned ones of ``policies/`` among them), is
named through ``harness.registry``; ``resolve_planner`` turns a name and its options into a
planner that plan-eval can run.
"""

from __future__ import annotations

import numpy as np

from harness.arm.execute import Episode
from harness.sim.franka import arm_joint_limits


class L2Planner:
    def __init__(self, max_step: float = 0.1):
        self.max_step = max_step
        self.limits = arm_joint_limits()
        self._lo, self._hi = self.limits[:, 0].copy(), self.limits[:, 1].copy()

    def reset(self, episode: Episode) -> None:
        pass

    def act(self, obs: dict) -> np.ndarray:
        q = obs["q"]
        delta = obs["q_goal"] - q
        n = float(np.sqrt(delta @ delta))
        target = q + delta * min(1.0, self.max_step / n) if n > 0 else q.copy()
        return np.minimum(np.maximum(target, self._lo), self._hi)


class GoalPlanner:
    def __init__(self):
        limits = arm_joint_limits()
        self._lo, self._hi = limits[:, 0].copy(), limits[:, 1].copy()

    def reset(self, episode: Episode) -> None:
        pass

    def act(self, obs: dict) -> np.ndarray:
        return np.minimum(np.maximum(np.asarray(obs["q_goal"], float), self._lo), self._hi)


class _Follower:
    """Plays a waypoint path: waypoint k + 1 at planning step k, then holds the last."""

    path: np.ndarray

    def act(self, obs: dict) -> np.ndarray:
        return self.path[min(int(obs["step"]) + 1, len(self.path) - 1)].copy()


class ReplayPlanner(_Follower):
    def reset(self, episode: Episode) -> None:
        if episode.trajectory is None:
            raise ValueError(f"scene {episode.scene.scene_id} problem {episode.problem.index} has no stored trajectory")
        self.path = episode.trajectory


class OMPLPlanner(_Follower):
    """Plans at its first act(), so the planning time counts toward the episode's.

    OMPL's seed can be set once per process, so plan-eval runs each scene of this
    planner in a fresh process seeded from the scene id (``seeded_per_scene``)."""

    seeded_per_scene = True

    def __init__(self):
        self._expert = None
        self._scene = None

    def reset(self, episode: Episode) -> None:
        self.episode, self.path = episode, None

    def act(self, obs: dict) -> np.ndarray:
        if self.path is None:
            from harness.arm.expert import Expert
            from harness.arm.scene import ArmModel

            scene = self.episode.scene
            if self._scene != scene:  # the whole scene, not its id: ids repeat across datasets
                self._expert = Expert.for_arm(ArmModel.build(scene))
                self._scene = scene
            path, _ = self._expert.plan(obs["q"], obs["q_goal"])
            self.path = path if path is not None else np.stack([obs["q"]])  # no plan: hold still
        return super().act(obs)


def resolve_planner(spec: str, options: dict | None = None):
    """A registered planner name or ``module:factory``, called with ``options``, as a planner
    (reset/act); a factory may also return a TensorDict module that honours the arm contract
    (``harness.contract``), which is wrapped in ``ModulePlanner``."""
    from harness.registry import RegistryError, make

    obj = make("planner", spec, options)
    if callable(getattr(obj, "act", None)) and callable(getattr(obj, "reset", None)):
        return obj
    from tensordict.nn import TensorDictModuleBase

    if isinstance(obj, TensorDictModuleBase):
        from harness.arm.module_planner import ModulePlanner

        return ModulePlanner(obj)
    raise RegistryError(f"{spec!r} returned a {type(obj).__name__}: neither a planner (reset/act) nor a "
                        "TensorDict module")
