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

from harness.arm.contacts import NO_CONTACT, ContactMonitor, StepContacts, first_contact_pair
from harness.arm.problems import Problem
from harness.arm.scene import ArmModel, ClutterScene
from harness.errors import HarnessError
from harness.sim.franka import FINGERS_OPEN
from harness.sim.stability import bad_state_warning


@dataclass(frozen=True)
class ExecConfig:
    max_steps: int = 300
    physics_steps: int = 20  # MuJoCo steps (of 2 ms) per planning step
    success_tol: float = 0.2
    history: int = 8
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


_STATE = mujoco.mjtState.mjSTATE_INTEGRATION  # everything mj_step reads, warm start included


class InvalidAction(HarnessError):
    """A planner's action that cannot be executed (wrong shape, not finite, too far); the episode is invalid."""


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


def episode_row(config: ExecConfig, problem: Problem, status: str, steps: int, contact_steps: int,
                self_contact: bool, depth_m: float, force_n: float, first_contact: str | None,
                first_contact_step: int | None, path_len_rad: float, q: np.ndarray, ee: np.ndarray,
                think_s: float, error: str | None) -> dict:
    """An episode's row from what its execution measured (an episode still running is a timeout)."""
    status = "timeout" if status == "running" else status
    return {
        "status": status,
        "steps": int(steps) if status == "reached" else config.max_steps,
        "steps_run": int(steps),
        "collision": bool(contact_steps > 0),
        "self_collision": bool(self_contact),
        "contact_steps": int(contact_steps),
        "max_penetration_mm": _finite(float(depth_m) * 1000),
        "max_contact_force_n": _finite(float(force_n), 3),
        "first_contact": first_contact,
        "first_contact_step": first_contact_step,
        "path_length_rad": round(float(path_len_rad), 6),
        "final_joint_error_rad": round(float(np.linalg.norm(q - problem.q_goal)), 6),
        "final_ee_position_error_mm": _finite(float(np.linalg.norm(ee - problem.goal_pose[:3])) * 1000),
        "planning_time_ms_per_step": round(float(think_s) * 1000 / max(int(steps), 1), 4),
        "error": error,
    }


class Executor:
    """Runs episodes on one scene's compiled model (built with its contact sensors)."""

    def __init__(self, arm: ArmModel, config: ExecConfig = ExecConfig(), data: mujoco.MjData | None = None):
        """``data``: an ``MjData`` of ``arm.model`` to run in (a dm_control ``Physics``'s, say)."""
        self.arm, self.config = arm, config
        m = arm.model
        self.data = mujoco.MjData(m) if data is None else data
        self.contacts = ContactMonitor(m, self.data)
        self._lo, self._hi = arm.limits[:, 0] - config.limit_tol, arm.limits[:, 1] + config.limit_tol
        self._is_arm, self._is_world = arm.is_arm_geom, arm.is_world_geom
        self._saved = np.empty(mujoco.mj_stateSize(m, _STATE))

    def reset(self, q: np.ndarray) -> None:
        m, d, arm = self.arm.model, self.data, self.arm
        mujoco.mj_resetData(m, d)
        d.qpos[arm.arm_qpos] = q
        d.qpos[arm.finger_qpos] = self.config.fingers
        d.ctrl[arm.arm_act] = q
        d.ctrl[arm.finger_act] = self.config.fingers
        mujoco.mj_forward(m, d)

    def track(self, target: np.ndarray) -> StepContacts:
        """Track ``target`` for one planning step; return its contacts, every physics step."""
        c, m, d = self.config, self.arm.model, self.data
        d.ctrl[self.arm.arm_act] = target
        if self.first_contact is None:
            mujoco.mj_getState(m, d, self._saved, _STATE)
        n = self.contacts.nsample
        total, done = NO_CONTACT, 0
        while done < c.physics_steps:
            k = min(n, c.physics_steps - done)
            mujoco.mj_step(m, d, k)
            done += k
            got = self.contacts.read(d, k)
            if got.steps:
                total = StepContacts(max(total.depth_m, got.depth_m), max(total.force_n, got.force_n),
                                     total.steps + got.steps, total.self_contact or got.self_contact)
        if total.steps and self.first_contact is None:
            self._name_first_contact()
        return total

    def checked(self, target) -> np.ndarray:
        """``target`` as a (7,) float array inside the joint limits, or ``InvalidAction``."""
        a = np.asarray(target, dtype=float)
        if a.shape == (7,) and ((a >= self._lo) & (a <= self._hi)).all():  # False for NaN
            return a
        return check_action(a, self.arm.limits, self.config.limit_tol)

    def _name_first_contact(self) -> None:
        """Replay this planning step one physics step at a time, from its saved state, to name
        the first pair in contact; the replay ends in the same state."""
        m, d = self.arm.model, self.data
        mujoco.mj_setState(m, d, self._saved, _STATE)
        for _ in range(self.config.physics_steps):
            mujoco.mj_step(m, d)  # d.contact now holds the contacts of the state this step began at
            if self.first_contact is None:
                self.first_contact = first_contact_pair(m, d, self._is_arm, self._is_world)

    def invalidate(self, error: str) -> None:
        """End the episode as ``invalid``: an action that cannot be executed."""
        self.status, self.error = "invalid", error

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
        self.path_len = self.deepest = self.max_force = self.think = 0.0
        self.steps, self.contact_steps, self.error = 0, 0, None
        self.self_contact = False
        self.first_contact, self.first_contact_step = None, None
        self.status = "running"
        self._settle()

    def _settle(self) -> None:
        e = self._q - self.episode.problem.q_goal
        if np.sqrt(e @ e) < self.config.success_tol:
            self.status = "reached"
        elif self.steps >= self.config.max_steps:
            self.status = "timeout"

    def observation(self) -> dict[str, np.ndarray]:
        p = self.episode.problem
        return {"cloud": self.episode.cloud, "q": self._q.copy(), "q_goal": p.q_goal, "goal_pose": p.goal_pose,
                "history": self.history.copy(), "step": np.asarray(self.steps)}

    def advance(self, target: np.ndarray) -> StepContacts:
        """Execute one validated target; return the arm's contacts during it."""
        if self.status != "running":
            raise RuntimeError(f"advance() on an episode that has ended ({self.status})")
        had_contact = self.first_contact is not None
        pen = self.track(target)
        self.deepest = max(self.deepest, pen.depth_m)
        self.max_force = max(self.max_force, pen.force_n)
        self.contact_steps += pen.steps
        self.self_contact |= pen.self_contact
        if self.first_contact is not None and not had_contact:
            self.first_contact_step = self.steps
        self.steps += 1
        q_new = self.q()
        if not np.isfinite(q_new).all() or bad_state_warning(self.data) is not None:
            self.status, self.error = "unstable", "MuJoCo reported a bad state during tracking"
            return pen
        dq = q_new - self._q
        self.path_len += float(np.sqrt(dq @ dq))
        self._q = q_new
        self.history[:-1] = self.history[1:]
        self.history[-1] = q_new
        self._settle()
        if self.status != "running":
            pen = self._final_contacts(pen)
        return pen

    def _final_contacts(self, pen: StepContacts) -> StepContacts:
        """Check the state the episode ends in (every other state is checked by the step that
        starts from it); ``mj_forward`` also brings the end effector's site up to date."""
        mujoco.mj_forward(self.arm.model, self.data)
        last = self.contacts.read_now(self.data)
        if not last.steps:
            return pen
        if self.first_contact is None:
            self.first_contact = first_contact_pair(self.arm.model, self.data, self._is_arm, self._is_world)
            self.first_contact_step = self.steps
        self.deepest = max(self.deepest, last.depth_m)
        self.max_force = max(self.max_force, last.force_n)
        self.contact_steps += 1
        self.self_contact |= last.self_contact
        return StepContacts(max(pen.depth_m, last.depth_m), max(pen.force_n, last.force_n), pen.steps + 1,
                            pen.self_contact or last.self_contact)

    def result(self) -> dict:
        return episode_row(self.config, self.episode.problem, self.status, self.steps, self.contact_steps,
                           self.self_contact, self.deepest, self.max_force, self.first_contact,
                           self.first_contact_step, self.path_len, self._q, self.ee(), self.think, self.error)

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
                target = self.checked(planner.act(obs))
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
