"""Closed-loop execution (``harness.arm.execute``) of many problems of one scene at once.

    one BatchSim of the scene's model (with its contact sensors); world w runs episode w
    start: each world at its problem's start, the servos holding it; status per world
    each planning step: every running world's planner acts on that world's observation
        -> its target (checked as on the CPU) -> ``physics_steps`` steps of every world,
        the arm's contacts reduced on the device after each (``harness.warp.contacts``)
        -> the measured joints, path length, history and status of each running world
    a world whose episode ended: its state once more after a forward, its numbers frozen

A world that ended holds its last target while the others run; nothing it does then counts.
The rows have the CPU evaluator's fields and rules (``Executor.result``); what differs is the
arithmetic: Warp steps in float32 (docs/warp.md).
"""

from __future__ import annotations

import copy
import time

import numpy as np

from harness.arm.contacts import pair_name
from harness.arm.execute import Episode, ExecConfig, InvalidAction, check_action, episode_row
from harness.arm.scene import ArmModel
from harness.warp.contacts import ContactReducer
from harness.warp.sim import BatchSim, WarpConfig


class BatchExecutor:
    """Runs up to ``n`` episodes of one scene's ``ArmModel`` as the worlds of one batch.

    A step that overflows the contact or constraint buffers raises ``Overflow`` (plan-eval then
    runs the batch again with more room)."""

    def __init__(self, arm: ArmModel, n: int, config: ExecConfig = ExecConfig(), warp: WarpConfig = WarpConfig(),
                 wmodel=None):
        self.arm, self.config, self.n = arm, config, n
        self.sim = BatchSim(arm.model, n, warp, wmodel=wmodel)
        self.contacts = ContactReducer(self.sim, arm.is_arm_geom, arm.is_world_geom)
        self.final = ContactReducer(self.sim, arm.is_arm_geom, arm.is_world_geom)
        self._lo, self._hi = arm.limits[:, 0] - config.limit_tol, arm.limits[:, 1] + config.limit_tol
        H = config.history  # every world idle until started
        self.episodes: list[Episode | None] = [None] * n
        self.q, self.history = np.zeros((n, 7)), np.zeros((n, H, 7))
        self.path_len, self.think = np.zeros(n), np.zeros(n)
        self.steps = np.zeros(n, int)
        self.status = ["idle"] * n
        self.error: list[str | None] = [None] * n
        self.first_contact: list[str | None] = [None] * n
        self.first_contact_step: list[int | None] = [None] * n
        self.totals = {"depth_m": np.zeros(n), "force_n": np.zeros(n), "steps": np.zeros(n, int),
                       "self_contact": np.zeros(n, bool)}
        self.ee = np.full((n, 3), np.nan)
        self.ctrl = np.zeros((n, arm.model.nu))

    # -- the episodes, all worlds at once (the TorchRL env drives these directly) --

    def start(self, episodes: list[Episode]) -> None:
        """Every world at the start of its episode (``episodes[w]``)."""
        if len(episodes) != self.n:
            raise ValueError(f"a batch of {self.n} worlds runs {self.n} episodes, not {len(episodes)}")
        self.start_worlds(np.arange(self.n), episodes)

    def start_worlds(self, worlds: np.ndarray, episodes: list[Episode]) -> None:
        """Worlds ``worlds`` at the start of ``episodes`` (one each); the other worlds go on as they were."""
        c, arm, m = self.config, self.arm, self.arm.model
        worlds = np.asarray(worlds, int)
        q0 = np.stack([e.problem.q_start for e in episodes]).astype(float)
        state = dict(zip(("qpos", "qvel", "act", "qacc_warmstart", "time"),
                         self.sim.get("qpos", "qvel", "act", "qacc_warmstart", "time")))
        flags = self.sim.wd.overflow.numpy()
        flags[worlds] = 0  # a world's bad-acceleration bit is its own episode's, not the next one's
        self.sim.wd.overflow.assign(flags)
        state["qpos"][worlds] = m.qpos0
        state["qpos"][worlds[:, None], arm.arm_qpos[None]] = q0
        state["qpos"][worlds[:, None], arm.finger_qpos[None]] = c.fingers
        for k in ("qvel", "act", "qacc_warmstart", "time"):
            state[k][worlds] = 0.0
        self.ctrl[worlds] = 0.0
        self.ctrl[worlds[:, None], arm.arm_act[None]] = q0
        self.ctrl[worlds[:, None], arm.finger_act[None]] = c.fingers
        self.sim.set(ctrl=self.ctrl, **state)
        self.contacts.clear(worlds)
        (qpos,) = self.sim.get("qpos")
        for w, ep in zip(worlds, episodes):
            self.episodes[w] = ep
            self.q[w] = qpos[w, arm.arm_qpos]
            self.history[w] = self.q[w]
            self.path_len[w] = self.think[w] = 0.0
            self.steps[w] = 0
            self.status[w], self.error[w] = "running", None
            self.first_contact[w] = self.first_contact_step[w] = None
            for t in self.totals.values():
                t[w] = 0
            self.ee[w] = np.nan
            self._settle(w)
        done = np.zeros(self.n, bool)
        done[worlds] = [self.status[w] != "running" for w in worlds]
        self._end(done, final=False)

    def running(self) -> np.ndarray:
        return np.array([s == "running" for s in self.status])

    def _settle(self, w: int) -> None:
        e = self.q[w] - self.episodes[w].problem.q_goal
        if np.sqrt(e @ e) < self.config.success_tol:
            self.status[w] = "reached"
        elif self.steps[w] >= self.config.max_steps:
            self.status[w] = "timeout"

    def observation(self, w: int) -> dict[str, np.ndarray]:
        ep = self.episodes[w]
        return {"cloud": ep.cloud, "q": self.q[w].copy(), "q_goal": ep.problem.q_goal,
                "goal_pose": ep.problem.goal_pose, "history": self.history[w].copy(),
                "step": np.asarray(self.steps[w])}

    def checked(self, target) -> np.ndarray:
        a = np.asarray(target, dtype=float)
        if a.shape == (7,) and ((a >= self._lo) & (a <= self._hi)).all():
            return a
        return check_action(a, self.arm.limits, self.config.limit_tol)

    def invalidate(self, w: int, error: str) -> None:
        self.status[w], self.error[w] = "invalid", error
        self._end(np.arange(self.n) == w, final=False)

    def advance(self, targets: np.ndarray) -> dict[str, np.ndarray]:
        """Execute the validated (n, 7) ``targets`` of the running worlds (the rows of the
        others are ignored); return each world's contacts during this planning step."""
        arm, c = self.arm, self.config
        live = self.running()
        if not live.any():
            raise RuntimeError("advance() with every episode ended")
        for w in np.flatnonzero(live):
            self.ctrl[w, arm.arm_act] = targets[w]
        before = self.contacts.read()
        self.contacts.window()
        self.sim.set(forward=False, ctrl=self.ctrl)
        self.sim.step(c.physics_steps, after=self.contacts)
        now = self.contacts.read()
        step = {"depth_m": now["window_depth_m"], "force_n": now["window_force_n"],
                "steps": now["steps"] - before["steps"], "self_contact": now["window_self_contact"]}
        for k in ("depth_m", "force_n", "steps", "self_contact"):
            self.totals[k] = np.where(live, now[k], self.totals[k])
        for w in np.flatnonzero(live & (now["first"][:, 0] >= 0) & (before["first"][:, 0] < 0)):
            self.first_contact[w] = pair_name(arm.model, arm.is_arm_geom, *map(int, now["first"][w]))
            self.first_contact_step[w] = int(self.steps[w])
        self.steps[live] += 1
        (qpos,) = self.sim.get("qpos")
        q_new = qpos[:, arm.arm_qpos]
        bad = self.sim.bad_qacc()
        ended = np.zeros(self.n, bool)
        for w in np.flatnonzero(live):
            if not np.isfinite(q_new[w]).all() or bad[w]:
                self.status[w], self.error[w] = "unstable", "MuJoCo Warp reported a bad state during tracking"
                ended[w] = True
                continue
            dq = q_new[w] - self.q[w]
            self.path_len[w] += float(np.sqrt(dq @ dq))
            self.q[w] = q_new[w]
            self.history[w, :-1] = self.history[w, 1:]
            self.history[w, -1] = q_new[w]
            self._settle(w)
            ended[w] = self.status[w] != "running"
        unstable = ended & np.array([s == "unstable" for s in self.status])
        self._end(unstable, final=False)  # first: the end effector where the last step left it
        last = self._end(ended & ~unstable, final=True)
        if last is not None:  # the end state's contacts belong to this step too, as on the CPU
            w = np.flatnonzero(ended & ~unstable & (last["steps"] > 0))
            step["depth_m"][w] = np.maximum(step["depth_m"][w], last["depth_m"][w])
            step["force_n"][w] = np.maximum(step["force_n"][w], last["force_n"][w])
            step["steps"][w] += 1
            step["self_contact"][w] |= last["self_contact"][w]
        step["collision"] = live & (step["steps"] > 0)
        step["live"] = live
        return step

    def _end(self, worlds: np.ndarray, final: bool) -> dict[str, np.ndarray] | None:
        """``worlds`` ended: read their end effector; ``final`` (an episode that reached its goal or
        ran out of steps): first a forward, and the contacts of that end state count once more
        (returned, per world)."""
        if not worlds.any():
            return None
        arm, last = self.arm, None
        if final:
            self.final.clear()
            self.sim.forward()
            self.final(self.sim)
            last = self.final.read()
        (site,) = self.sim.get("site_xpos")
        for w in np.flatnonzero(worlds):
            self.ee[w] = site[w, arm.ee_site]
            if final and last["steps"][w]:
                if self.first_contact[w] is None:
                    self.first_contact[w] = pair_name(arm.model, arm.is_arm_geom, *map(int, last["first"][w]))
                    self.first_contact_step[w] = int(self.steps[w])
                t = self.totals
                t["depth_m"][w] = max(t["depth_m"][w], last["depth_m"][w])
                t["force_n"][w] = max(t["force_n"][w], last["force_n"][w])
                t["steps"][w] += 1
                t["self_contact"][w] |= last["self_contact"][w]
        return last

    def result(self, w: int) -> dict:
        t = self.totals
        return episode_row(self.config, self.episodes[w].problem, self.status[w], self.steps[w], t["steps"][w],
                           t["self_contact"][w], t["depth_m"][w], t["force_n"][w], self.first_contact[w],
                           self.first_contact_step[w], self.path_len[w], self.q[w], self.ee[w], self.think[w],
                           self.error[w])

    def run(self, episodes: list[Episode], planner) -> list[dict]:
        """Every episode with its own copy of ``planner`` (reset/act), acting world by world."""
        self.start(episodes)
        planners = []
        for w, ep in enumerate(episodes):
            planners.append(copy.deepcopy(planner))
            if self.status[w] != "running":
                continue
            try:
                planners[w].reset(ep)
            except Exception as e:  # noqa: BLE001 - a planner's own failure is this episode's result
                self.invalidate(w, f"planner.reset raised {type(e).__name__}: {e}")
        while self.running().any():
            targets = np.zeros((self.n, 7))
            for w in np.flatnonzero(self.running()):
                t = time.perf_counter()
                try:
                    targets[w] = self.checked(planners[w].act(self.observation(w)))
                except InvalidAction as e:
                    self.invalidate(w, str(e))
                except Exception as e:  # noqa: BLE001
                    self.invalidate(w, f"planner.act raised {type(e).__name__}: {e}")
                finally:
                    self.think[w] += time.perf_counter() - t
            if self.running().any():
                self.advance(targets)
        return [self.result(w) for w in range(self.n)]
