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

The learned planners (``diffusion``, ``diffusion_no_guidance``, ``bc``) live in ``policies/``
(``policies.plan``) and are imported when named; they take options (``checkpoint`` and their
keyword arguments), the built-in ones none.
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


PLANNERS = {"l2": L2Planner, "goal": GoalPlanner, "ompl": OMPLPlanner, "replay": ReplayPlanner}


LEARNED = ("diffusion", "diffusion_no_guidance", "bc")


def make_planner(name: str, options: dict | None = None):
    """A planner by name; ``options`` (``checkpoint`` and keyword arguments) for a learned one."""
    options = dict(options or {})
    if name in LEARNED:
        from policies.plan import make

        ckpt = options.pop("checkpoint", None)
        try:
            return make(name, ckpt, **options)
        except TypeError as e:
            raise ValueError(f"planner {name}: {e}") from None
    if name not in PLANNERS:
        raise ValueError(f"unknown planner {name!r}; built in: {', '.join((*PLANNERS, *LEARNED))}")
    if options:
        raise ValueError(f"planner {name} takes no options (got {', '.join(sorted(options))})")
    return PLANNERS[name]()
