"""Closed-loop navigation: how a planner is scored.

Each planning step the planner sees the observation and returns the next 2-D waypoint, at
most ``max_step_m`` (0.08 m, the paper's) from the measured position; a farther one, or one
of the wrong shape or not finite, is an invalid action and ends the episode (``invalid``).
The robot's servos track the waypoint for ``physics_steps`` MuJoCo steps (0.1 s), and every
one of them is checked for contact (``harness.nav.robot``). The episode is ``reached`` when
the robot is within ``success_tol_m`` of the target, and times out after ``max_steps``
(150, the paper's) planning steps. A success is reached with no contact at any physics step.

``success_tol_m`` is 0.1 m: more than one step (0.08 m), so a planner that steps straight at a
target it can see always lands inside it, and less than the robot's diameter (0.16 m).

Observation (``dict`` of NumPy arrays; the TensorDict keys of ``NavEnv``):
    cloud     (32768, 3)  the scene's surface points, world frame (floor, walls, furniture)
    position  (2,)        measured robot position
    target    (2,)        the target position
    history   (H, 2)      the last H measured positions, oldest first (padded with the start)
    step      ()          planning-step index, from 0
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass
from typing import Callable, Protocol

import mujoco
import numpy as np

from harness.errors import HarnessError
from harness.nav.expert import MAX_STEP_M, NavProblem
from harness.nav.robot import NavModel
from harness.nav.scene import NavScene
from harness.sim.stability import BAD_STATE_WARNINGS


@dataclass(frozen=True)
class NavConfig:
    max_steps: int = 150
    max_step_m: float = MAX_STEP_M
    step_tol_m: float = 1e-6  # a waypoint this far past max_step_m still counts as within it
    success_tol_m: float = 0.1
    physics_steps: int = 20  # MuJoCo steps (of 5 ms) per planning step
    history: int = 8

    def __post_init__(self) -> None:
        for name in ("max_steps", "physics_steps", "history"):
            v = getattr(self, name)
            if not isinstance(v, int) or isinstance(v, bool) or v < 1:
                raise ValueError(f"{name} must be an integer >= 1, not {v!r}")
        for name in ("max_step_m", "step_tol_m", "success_tol_m"):
            v = getattr(self, name)
            if not isinstance(v, (int, float)) or isinstance(v, bool) or not math.isfinite(v) or v < 0 or \
                    (v == 0 and name != "step_tol_m"):
                raise ValueError(f"{name} must be a finite number > 0, not {v!r}")

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass
class NavEpisode:
    """What a planner may know about the episode before its first step (``trajectory``: the
    stored expert path, for ``replay``)."""

    scene: NavScene
    problem: NavProblem
    cloud: np.ndarray
    trajectory: np.ndarray | None = None


class NavPlanner(Protocol):
    def reset(self, episode: NavEpisode) -> None: ...

    def act(self, obs: dict[str, np.ndarray]) -> np.ndarray: ...


class InvalidWaypoint(HarnessError):
    """A waypoint that cannot be executed (wrong shape, not finite, too far); the episode is invalid."""


def check_waypoint(waypoint, position: np.ndarray, config: NavConfig) -> np.ndarray:
    """``waypoint`` as a (2,) float array at most ``max_step_m`` (+ ``step_tol_m``) from ``position``,
    or ``InvalidWaypoint`` saying why not."""
    a = np.asarray(waypoint, dtype=float)
    if a.shape != (2,):
        raise InvalidWaypoint(f"planner returned shape {a.shape}, expected (2,)")
    if not np.isfinite(a).all():
        raise InvalidWaypoint("planner returned a non-finite waypoint")
    step = float(np.hypot(*(a - position)))
    if step > config.max_step_m + config.step_tol_m:
        raise InvalidWaypoint(f"waypoint {step:.4f} m from the robot, more than the {config.max_step_m} m step limit")
    return a


def _finite(x: float, digits: int = 4) -> float | None:
    return round(x, digits) if np.isfinite(x) else None


class NavExecutor:
    """Runs navigation episodes on one scene's compiled model."""

    def __init__(self, nav: NavModel, config: NavConfig = NavConfig()):
        if nav.nsample != config.physics_steps:
            raise ValueError(f"the model keeps {nav.nsample} contact readings; physics_steps is {config.physics_steps}")
        self.nav, self.config = nav, config
        self.data = mujoco.MjData(nav.model)
        n, a = nav.nsample, nav.history_adr
        self._readings = self.data.history[a + 2 + n: a + 2 + n + 2 * n].reshape(n, 2)  # (found, dist) per step
        self._now = int(nav.model.sensor_adr[nav.model.sensor("robot_contact").id])
        self._warnings = self.data.warning.number  # a view: MuJoCo's warning counters
        a = int(nav.qpos[0])
        if list(nav.qpos) != [a, a + 1]:
            raise ValueError("the robot's x and y slides must be adjacent in qpos")
        self._xy = slice(a, a + 2)
        self._reach = config.max_step_m + config.step_tol_m
        self._found = self._readings[:, 0]

    def position(self) -> np.ndarray:
        return self.data.qpos[self._xy].copy()

    def start(self, episode: NavEpisode) -> None:
        m, d, c = self.nav.model, self.data, self.config
        mujoco.mj_resetData(m, d)
        d.qpos[self.nav.qpos] = episode.problem.start_m
        d.ctrl[:] = episode.problem.start_m
        mujoco.mj_forward(m, d)
        self.episode = episode
        self._pos = self.position()
        self._target = np.asarray(episode.problem.target_m, float)
        self.history = np.tile(self._pos, (c.history, 1))
        self.path_length_m = self.think_s = 0.0
        self.deepest_m = 0.0
        self.steps = self.contact_steps = 0
        self.first_contact, self.first_contact_step, self.error = None, None, None
        self.status = "running"
        self._settle()
        if self.status != "running" and self._contact_now():  # no step will read this state
            self._count_now()

    def _settle(self) -> None:
        if math.hypot(self._pos[0] - self._target[0], self._pos[1] - self._target[1]) < self.config.success_tol_m:
            self.status = "reached"
        elif self.steps >= self.config.max_steps:
            self.status = "timeout"

    def observation(self) -> dict[str, np.ndarray]:
        return {"cloud": self.episode.cloud, "position": self._pos.copy(), "target": self._target.copy(),
                "history": self.history.copy(), "step": np.asarray(self.steps)}

    def checked(self, waypoint) -> np.ndarray:
        """``waypoint`` as a (2,) float array within the step limit, or ``InvalidWaypoint``."""
        a = np.asarray(waypoint, dtype=float)
        if a.shape == (2,) and math.hypot(a[0] - self._pos[0], a[1] - self._pos[1]) <= self._reach:  # NaN: False
            return a
        return check_waypoint(a, self._pos, self.config)

    def advance(self, waypoint: np.ndarray) -> int:
        """Track one validated waypoint; return the physics steps of it that began in contact."""
        if self.status != "running":
            raise RuntimeError(f"advance() on an episode that has ended ({self.status})")
        m, d = self.nav.model, self.data
        d.ctrl[:] = waypoint
        if self.first_contact is None:  # the state this step starts from, to replay it on a first contact
            self._saved = (d.time, d.qpos.copy(), d.qvel.copy(), d.qacc_warmstart.copy())
        mujoco.mj_step(m, d, self.config.physics_steps)
        n_hit = 0
        if self._found.any():
            hit = self._found > 0
            n_hit = int(hit.sum())
            self.contact_steps += n_hit
            self.deepest_m = max(self.deepest_m, -float(self._readings[hit, 1].min()))
            if self.first_contact is None:
                self._name_first_contact()
                self.first_contact_step = self.steps
        self.steps += 1
        pos = d.qpos[self._xy].copy()
        w = self._warnings
        if not (math.isfinite(pos[0]) and math.isfinite(pos[1])) or any(w[i] for i in BAD_STATE_WARNINGS):
            self.status, self.error = "unstable", "MuJoCo reported a bad state during tracking"
            return n_hit
        self.path_length_m += math.hypot(pos[0] - self._pos[0], pos[1] - self._pos[1])
        self._pos = pos
        self.history[:-1] = self.history[1:]
        self.history[-1] = pos
        self._settle()
        if self.status != "running":  # the end state is checked too: no step starts from it
            mujoco.mj_forward(m, d)
            if self._contact_now():
                n_hit += 1
                self._count_now()
        return n_hit

    def _contact_now(self) -> bool:
        return bool(self.data.sensordata[self._now] > 0)

    def _count_now(self) -> None:
        self.contact_steps += 1
        self.deepest_m = max(self.deepest_m, -float(self.data.sensordata[self._now + 1]))
        if self.first_contact is None:
            self.first_contact, self.first_contact_step = self._pair_now(), self.steps

    def _pair_now(self) -> str | None:
        d, g = self.data, self.nav.robot_geom
        n = d.ncon
        for k in np.argsort(d.contact.dist[:n]):
            g1, g2 = int(d.contact.geom1[k]), int(d.contact.geom2[k])
            if g in (g1, g2):
                return self.nav.piece_name(g2 if g1 == g else g1)
        return None

    def _name_first_contact(self) -> None:
        """Replay this planning step one physics step at a time, from its saved state, to name the
        first piece touched; the replay ends in the same state."""
        m, d = self.nav.model, self.data
        d.time, d.qpos[:], d.qvel[:], d.qacc_warmstart[:] = self._saved
        for _ in range(self.config.physics_steps):
            mujoco.mj_step(m, d)
            if self.first_contact is None:
                self.first_contact = self._pair_now()

    def invalidate(self, error: str) -> None:
        self.status, self.error = "invalid", error

    def result(self) -> dict:
        c, p = self.config, self.episode.problem
        status = "timeout" if self.status == "running" else self.status
        final = float(np.hypot(*(self._pos - self._target)))
        success = status == "reached" and self.contact_steps == 0
        return {
            "status": status,
            "success": bool(success),
            "steps": int(self.steps) if success else c.max_steps,  # a failure counts as max_steps
            "steps_run": int(self.steps),
            "collision": bool(self.contact_steps > 0),
            "contact_steps": int(self.contact_steps),
            "max_penetration_mm": _finite(self.deepest_m * 1000),
            "first_contact": self.first_contact,
            "first_contact_step": self.first_contact_step,
            "path_length_m": round(self.path_length_m, 6),
            "expert_length_m": p.expert_length_m,
            "spl": round(spl(success, p.expert_length_m, self.path_length_m), 6),
            "final_distance_m": _finite(final, 6),
            "planning_time_ms_per_step": round(self.think_s * 1000 / max(self.steps, 1), 4),
            "error": self.error,
        }

    def run(self, episode: NavEpisode, planner: NavPlanner,
            on_step: Callable[["NavExecutor"], None] | None = None) -> dict:
        """A whole episode with ``planner``; ``on_step(self)`` is called at the start and after
        every executed planning step (video)."""
        self.start(episode)
        t = time.perf_counter()
        try:
            planner.reset(episode)
        except Exception as e:  # noqa: BLE001 - a planner's own failure is this episode's result
            self.invalidate(f"planner.reset raised {type(e).__name__}: {e}")
        self.think_s += time.perf_counter() - t  # a planner that plans at reset pays for it here
        if on_step is not None:
            on_step(self)
        while self.status == "running":
            obs = self.observation()
            t = time.perf_counter()
            try:
                waypoint = self.checked(planner.act(obs))
            except InvalidWaypoint as e:
                self.invalidate(str(e))
                break
            except Exception as e:  # noqa: BLE001
                self.invalidate(f"planner.act raised {type(e).__name__}: {e}")
                break
            finally:
                self.think_s += time.perf_counter() - t
            self.advance(waypoint)
            if on_step is not None:
                on_step(self)
        return self.result()


def spl(success: bool, shortest_m: float, taken_m: float) -> float:
    """Success weighted by path length (Anderson et al. 2018): S l / max(p, l)."""
    if not success:
        return 0.0
    return shortest_m / max(taken_m, shortest_m) if shortest_m > 0 else 1.0
