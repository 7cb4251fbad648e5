"""Closed-loop execution: how a planner is scored.

Each planning step the planner sees the observation and returns the next joint target;
the arm's position servos track it for ``physics_steps`` MuJoCo steps, and the measured
joints become the next observation. An episode succeeds when ||q - q_goal||_2 <
``success_tol`` (SceneDiffuser: 0.2 rad) within ``max_steps`` planning steps (300).

Observation (``dict`` of NumPy arrays; the TensorDict keys of the arm environment):
    cloud      (4096, 3)  scene point cloud, world frame
    q          (7,)       measured arm joints
    q_goal     (7,)       goal joints (mink IK of the goal pose)
    goal_pose  (7,)       goal end-effector position and quaternion (w, x, y, z)
    history    (H, 7)     the last H measured joint states, oldest first (padded with the start)
    step       ()         planning-step index, from 0
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass
from typing import Callable, Protocol

import mujoco
import numpy as np

from harness.arm.problems import Problem
from harness.arm.scene import ArmModel, ClutterScene
from harness.sim.franka import FINGERS_OPEN
from harness.sim.stability import bad_state_warning


@dataclass(frozen=True)
class ExecConfig:
    max_steps: int = 300
    physics_steps: int = 20  # MuJoCo steps (of 2 ms) per planning step
    success_tol: float = 0.2
    history: int = 8
    check_every: int = 5  # physics steps between contact checks
    collision_depth_mm: float = 1.0
    limit_tol: float = 1e-6
    fingers: float = FINGERS_OPEN

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass
class Episode:
    """What a planner may know about the episode before its first step."""

    scene: ClutterScene
    problem: Problem
    cloud: np.ndarray
    trajectory: np.ndarray | None = None  # the stored expert path, where there is one


class Planner(Protocol):
    def reset(self, episode: Episode) -> None: ...

    def act(self, obs: dict[str, np.ndarray]) -> np.ndarray: ...


class InvalidAction(Exception):
    pass


def _finite(x: float, digits: int = 4) -> float | None:
    """Rounded, or None where an unstable episode left a non-finite value (rows are strict JSON)."""
    return round(x, digits) if np.isfinite(x) else None


def check_action(target, limits: np.ndarray, tol: float) -> np.ndarray:
    a = np.asarray(target, dtype=float)
    if a.shape != (7,):
        raise InvalidAction(f"planner returned shape {a.shape}, expected (7,)")
    if not np.isfinite(a).all():
        raise InvalidAction(f"planner returned non-finite joints at {np.flatnonzero(~np.isfinite(a)).tolist()}")
    out = np.flatnonzero((a < limits[:, 0] - tol) | (a > limits[:, 1] + tol))
    if len(out):
        k = int(out[0])
        raise InvalidAction(f"planner target joint {k + 1} = {a[k]:.4g} is outside [{limits[k, 0]:.4g}, {limits[k, 1]:.4g}]")
    return a


class Executor:
    """Runs episodes on one scene's compiled model."""

    def __init__(self, arm: ArmModel, config: ExecConfig = ExecConfig()):
        self.arm, self.config = arm, config
        m = arm.model
        self.data = mujoco.MjData(m)
        moving = np.zeros(m.ngeom, bool)
        moving[arm.moving_geoms] = True
        obstacle = np.zeros(m.ngeom, bool)
        obstacle[arm.obstacle_geoms] = True
        self.moving, self.obstacle = moving, obstacle

    def reset(self, q: np.ndarray) -> None:
        m, d, arm = self.arm.model, self.data, self.arm
        mujoco.mj_resetData(m, d)
        d.qpos[arm.arm_qpos] = q
        d.qpos[arm.finger_qpos] = self.config.fingers
        d.ctrl[arm.arm_act] = q
        d.ctrl[arm.finger_act] = self.config.fingers
        mujoco.mj_forward(m, d)

    def penetration(self) -> float:
        """Deepest arm-obstacle (or arm-table) penetration now, in metres (0 if none)."""
        d = self.data
        n = d.ncon
        if n == 0:
            return 0.0
        g1, g2, dist = d.contact.geom1[:n], d.contact.geom2[:n], d.contact.dist[:n]
        pair = (self.moving[g1] & self.obstacle[g2]) | (self.moving[g2] & self.obstacle[g1])
        return float(max(0.0, -dist[pair].min(initial=0.0)))

    def track(self, target: np.ndarray) -> float:
        """Track ``target`` for one planning step; return the deepest penetration seen."""
        c, m, d = self.config, self.arm.model, self.data
        d.ctrl[self.arm.arm_act] = target
        deepest, done = 0.0, 0
        while done < c.physics_steps:
            k = min(c.check_every, c.physics_steps - done)
            mujoco.mj_step(m, d, k)
            done += k
            deepest = max(deepest, self.penetration())
        return deepest

    def q(self) -> np.ndarray:
        return self.data.qpos[self.arm.arm_qpos].copy()

    def ee(self) -> np.ndarray:
        return self.data.site_xpos[self.arm.ee_site].copy()

    # -- one episode, step by step (the TorchRL env drives these directly) --------

    def start(self, episode: Episode) -> None:
        c, p = self.config, episode.problem
        self.reset(p.q_start)
        self.episode = episode
        self._q = self.q()
        self.history = np.tile(self._q, (c.history, 1))
        self.path_len = self.deepest = self.think = 0.0
        self.steps, self.error = 0, None
        self.status = "running"
        self._settle()

    def _settle(self) -> None:
        if np.linalg.norm(self._q - self.episode.problem.q_goal) < self.config.success_tol:
            self.status = "success"
        elif self.steps >= self.config.max_steps:
            self.status = "fail"

    def observation(self) -> dict[str, np.ndarray]:
        p = self.episode.problem
        return {"cloud": self.episode.cloud, "q": self._q.copy(), "q_goal": p.q_goal, "goal_pose": p.goal_pose,
                "history": self.history.copy(), "step": np.asarray(self.steps)}

    def advance(self, target: np.ndarray) -> float:
        """Execute one validated target; return the deepest penetration (m) during it."""
        if self.status != "running":
            raise RuntimeError(f"advance() on an episode that has ended ({self.status})")
        pen = self.track(target)
        self.deepest = max(self.deepest, pen)
        self.steps += 1
        q_new = self.q()
        if not np.isfinite(q_new).all() or bad_state_warning(self.data) is not None:
            self.status, self.error = "unstable", "MuJoCo reported a bad state during tracking"
            return pen
        self.path_len += float(np.linalg.norm(q_new - self._q))
        self._q = q_new
        self.history[:-1] = self.history[1:]
        self.history[-1] = q_new
        self._settle()
        return pen

    def result(self) -> dict:
        c, p = self.config, self.episode.problem
        status = "fail" if self.status == "running" else self.status
        return {
            "status": status,
            "steps": self.steps if status == "success" else c.max_steps,
            "steps_run": self.steps,
            "collision": self.deepest * 1000 > c.collision_depth_mm,
            "max_penetration_mm": round(self.deepest * 1000, 4),
            "path_length_rad": round(self.path_len, 6),
            "final_joint_error_rad": round(float(np.linalg.norm(self._q - p.q_goal)), 6),
            "final_ee_position_error_mm": _finite(float(np.linalg.norm(self.ee() - p.goal_pose[:3])) * 1000),
            "planning_time_ms_per_step": round(self.think * 1000 / max(self.steps, 1), 4),
            "error": self.error,
        }

    def run(self, episode: Episode, planner: Planner, on_step: Callable[["Executor"], None] | None = None) -> dict:
        """A whole episode with ``planner``: the direct evaluator's loop.

        ``on_step(self)``, if given, is called once at the start and after every executed
        planning step (video)."""
        self.start(episode)
        try:
            planner.reset(episode)
        except Exception as e:  # noqa: BLE001 - a planner's own failure is this episode's result
            self.status, self.error = "invalid", f"planner.reset raised {type(e).__name__}: {e}"
        if on_step is not None:
            on_step(self)
        while self.status == "running":
            obs = self.observation()
            t = time.perf_counter()
            try:
                target = check_action(planner.act(obs), self.arm.limits, self.config.limit_tol)
            except InvalidAction as e:
                self.status, self.error = "invalid", str(e)
                break
            except Exception as e:  # noqa: BLE001
                self.status, self.error = "invalid", f"planner.act raised {type(e).__name__}: {e}"
                break
            finally:
                self.think += time.perf_counter() - t
            self.advance(target)
            if on_step is not None:
                on_step(self)
        return self.result()
