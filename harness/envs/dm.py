"""dm_control interop: the two benchmarks as ``dm_control.rl.control.Environment``.

    from harness.envs import dm
    env = dm.load("clutter")                 # or dm.load("grasp", obj="box_00")
    ts = env.reset()                         # dm_env.TimeStep, observation an OrderedDict
    ts = env.step(action)

A ``control.Environment`` is a ``Physics`` and a ``Task``. Its physics wraps the very
``MjData`` the evaluator steps (the ``Executor``'s for clutter, the push protocol's for a
grasp), so ``dm_control.viewer.launch(env, policy)`` shows what is scored, and TorchRL's
``DMControlWrapper(env)`` wraps it. The task does all stepping in ``before_step`` through
the evaluators' own code (``Executor.advance``, ``GraspEnv.score``) and the environment adds
no physics steps of its own (``n_sub_steps=0``), so observations and rewards are those of
``FrankaClutterEnv`` and ``GraspEnv``:

clutter   one planning step per step; observations cloud, q, q_goal, goal_pose, history,
          step, scene_id, problem_id, collision, penetration_mm, invalid; reward
          -||q - q_goal||_2 (0 after an invalid action); the episode ends with discount 0
          when the goal is reached, the state is unstable or the action invalid, and with
          discount 1 at the step limit. A physics holds one scene, so the episodes are the
          problems of one scene (``scene``: its id in ``scenes``, default the first).
grasp     one step per episode, the push test of the action (a grasp vector) on ``obj``;
          observations cloud, object_id, episode, penetration_mm, displacement_mm, status;
          reward 1 for success, else 0; discount 0.
"""

from __future__ import annotations

import collections
from pathlib import Path

import mujoco
import numpy as np
from dm_control.mujoco import engine
from dm_control.mujoco.wrapper import core
from dm_control.rl import control
from dm_env import specs

from harness.arm.execute import ExecConfig, Executor, InvalidAction, check_action
from harness.arm.scene import ArmModel


class ClutterTask(control.Task):
    def __init__(self, episodes: list, config: ExecConfig):
        self.episodes, self.config = episodes, config
        self._next = 0
        self.executor: Executor | None = None
        self._pen, self._hit = 0.0, False

    def initialize_episode(self, physics) -> None:
        ep = self.episodes[self._next % len(self.episodes)]
        self._next += 1
        self.executor.start(ep)
        self._pen, self._hit = 0.0, False

    def before_step(self, action, physics) -> None:
        ex = self.executor
        self._pen, self._hit = 0.0, False
        if ex.status != "running":
            return
        try:
            target = check_action(action, ex.arm.limits, self.config.limit_tol)
        except InvalidAction as e:
            ex.status, ex.error = "invalid", f"action: {e}"
            return
        got = ex.advance(target)
        self._pen, self._hit = got.depth_m, got.steps > 0

    def get_observation(self, physics) -> collections.OrderedDict:
        ex = self.executor
        o = ex.observation()
        ep = ex.episode
        return collections.OrderedDict(
            cloud=np.asarray(o["cloud"], np.float32), q=o["q"], q_goal=np.asarray(o["q_goal"], float),
            goal_pose=np.asarray(o["goal_pose"], float), history=o["history"],
            step=np.asarray([int(o["step"])], np.int64), scene_id=np.asarray(ep.scene.scene_id, np.int64),
            problem_id=np.asarray(ep.problem.index, np.int64), collision=np.asarray([self._hit]),
            penetration_mm=np.asarray([self._pen * 1000], np.float32),
            invalid=np.asarray([ex.status == "invalid"]))

    def get_reward(self, physics) -> float:
        ex = self.executor
        if ex.status == "invalid":
            return 0.0
        from harness.envs.clutter_env import joint_error

        return float(-joint_error(ex.q(), ex.episode.problem.q_goal))

    def get_termination(self, physics):
        status = self.executor.status
        if status in ("reached", "unstable", "invalid"):
            return 0.0
        if status == "timeout":
            return 1.0  # truncated: the step limit
        return None

    def observation_spec(self, physics) -> collections.OrderedDict:
        n_cloud, h = len(self.episodes[0].cloud), self.config.history
        arr = lambda name, shape, dtype: specs.Array(shape, dtype, name=name)  # noqa: E731
        return collections.OrderedDict(
            cloud=arr("cloud", (n_cloud, 3), np.float32), q=arr("q", (7,), np.float64),
            q_goal=arr("q_goal", (7,), np.float64), goal_pose=arr("goal_pose", (7,), np.float64),
            history=arr("history", (h, 7), np.float64), step=arr("step", (1,), np.int64),
            scene_id=arr("scene_id", (), np.int64), problem_id=arr("problem_id", (), np.int64),
            collision=arr("collision", (1,), bool), penetration_mm=arr("penetration_mm", (1,), np.float32),
            invalid=arr("invalid", (1,), bool))

    def action_spec(self, physics) -> specs.BoundedArray:
        lim = self.executor.arm.limits
        return specs.BoundedArray((7,), np.float64, lim[:, 0], lim[:, 1], name="action")


class GraspTask(control.Task):
    def __init__(self, env, scene):
        self.env, self.scene = env, scene  # a one-object GraspEnv, whose scoring and observations this uses
        self._episode, self._row = 0, None

    def initialize_episode(self, physics) -> None:
        if self._row is not None:  # the episode after a scored one
            self._episode += 1
        self._row = None
        physics.data.mocap_pos[:] = 10.0  # the hand out of view until a grasp is tested

    def before_step(self, action, physics) -> None:
        self._row = self.env.score(self.env.objects[0], np.asarray(action, float))

    def get_observation(self, physics) -> collections.OrderedDict:
        td = self.env._obs(np.asarray([self._episode]), None if self._row is None else [self._row], None)
        return collections.OrderedDict((k, td[k].numpy()) for k in
                                       ("cloud", "object_id", "episode", "penetration_mm", "displacement_mm",
                                        "status"))

    def get_reward(self, physics) -> float:
        return float(self._row is not None and self._row["status"] == "success")

    def get_termination(self, physics):
        return 0.0 if self._row is not None else None

    def observation_spec(self, physics) -> collections.OrderedDict:
        obs = self.get_observation(physics)  # needs no episode: the object is fixed
        return collections.OrderedDict((k, specs.Array(v.shape, v.dtype, name=k)) for k, v in obs.items())

    def action_spec(self, physics) -> specs.Array:
        return specs.Array((self.env.hand.dim,), np.float64, name="action")


def _clutter(scenes: str | Path | None = None, split: str = "test", scene: int | None = None,
             problems_per_scene: int | None = None, config: ExecConfig = ExecConfig()) -> control.Environment:
    from harness.envs.clutter_env import builtin_episodes, dataset_episodes

    episodes = (dataset_episodes(scenes, split, problems_per_scene) if scenes is not None
                else builtin_episodes(n_scenes=1))
    sid = episodes[0].scene.scene_id if scene is None else scene
    episodes = [e for e in episodes if e.scene.scene_id == sid]
    if not episodes:
        raise ValueError(f"scene {sid} has no problems in split {split!r}")
    task = ClutterTask(episodes, config)
    arm = ArmModel.build(episodes[0].scene)
    physics = engine.Physics(core.MjData(mujoco.MjData(arm.model)))
    task.executor = Executor(arm, config, data=physics.data.ptr)
    return control.Environment(physics, task, n_sub_steps=0, legacy_step=False)


def _grasp(obj: str = "box_04", hand: str = "shadow", protocol=None, n_points: int = 2048) -> control.Environment:
    from harness.envs.grasp_env import GraspEnv
    from harness.grasp.physics import protocol_model
    from harness.grasp.protocol import DEFAULT
    from harness.sim.scene import scene_for

    env = GraspEnv(objects=[obj], hand=hand, protocol=protocol or DEFAULT, n_points=n_points)
    scene, _ = scene_for(env.hand, obj)
    _, data = protocol_model(scene, env.protocol)
    return control.Environment(engine.Physics(core.MjData(data)), GraspTask(env, scene), n_sub_steps=0,
                               legacy_step=False)


def load(task: str, **kwargs) -> control.Environment:
    """``load("clutter", scenes=None, split="test", scene=None, problems_per_scene=None,
    config=ExecConfig())`` or ``load("grasp", obj="box_04", hand="shadow", protocol=None)``."""
    if task == "clutter":
        return _clutter(**kwargs)
    if task == "grasp":
        return _grasp(**kwargs)
    raise ValueError(f"unknown dm task {task!r}; use 'clutter' or 'grasp'")
