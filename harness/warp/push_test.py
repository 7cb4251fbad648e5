"""The push test of ``harness.grasp.push_test`` over many grasps of one object at once.

    per grasp, on the CPU model: the row's static fields, the closing, the start state
        (``start_test``; a pre-grasp failure ends its row there)
    the rest as the worlds of one ``BatchSim`` of the protocol's model:
        track each closing target -> hold ``settle_s``
        for each direction d: [reset to the held state]
                              F = m * accel * d on every world's object
                              track each world's displacement and rotation every ``check_every`` steps
    verdict per world (``harness.grasp.push_test.verdict``)

Every world runs the same phases for the same number of steps, as one CPU test does, with its
own mount pose, joints, targets and force. A world turns ``unstable`` as on the CPU (non-finite
state, a bad acceleration, a speed past ``max_speed``); it is then parked at its start state with
no force, so it cannot fill the contact buffer the others share. What differs from the CPU test
is the arithmetic: Warp steps in float32 (docs/warp.md measures the agreement).
"""

from __future__ import annotations

import numpy as np

from harness.grasp.physics import protocol_model
from harness.grasp.protocol import PushProtocol
from harness.grasp.push_test import direction_vector, start_test, verdict
from harness.sim.scene import GraspScene
from harness.warp.sim import BatchSim, WarpConfig, put_model, with_room



class _Batch:
    """The phases of the test over the worlds of one ``BatchSim``."""

    def __init__(self, scene: GraspScene, sim: BatchSim, protocol: PushProtocol, start: dict[str, np.ndarray]):
        self.scene, self.sim, self.p, self.start = scene, sim, protocol, start
        n, m = sim.n, sim.model
        b = scene.object_body
        self.b = b
        self.lin = np.arange(scene.object_dof, scene.object_dof + 3)
        self.rest = np.setdiff1d(np.arange(m.nv), self.lin)
        self.free_flight = protocol.accel * protocol.push_s * len(protocol.directions)
        self.force = np.zeros((n, 3))
        self.targets = self.goal = None
        self.error: list[str | None] = [None] * n
        self.alive = np.ones(n, bool)
        self.xfrc = np.zeros((n, m.nbody, 6))

    def _set_ctrl(self) -> None:
        s = self.scene
        ctrl = np.clip(self.targets[:, s.act_joint], s.ctrl_range[:, 0], s.ctrl_range[:, 1])
        self.sim.set(forward=False, ctrl=ctrl)

    def aim(self, goal: np.ndarray) -> None:
        self.goal = np.asarray(goal, float)
        if self.p.hand_max_speed is None or self.targets is None:
            self.targets = self.goal.copy()
        self._set_ctrl()

    def _ramp(self, k: int) -> None:
        if self.p.hand_max_speed is None or self.goal is None:
            return
        reach = self.p.hand_max_speed * k * self.sim.model.opt.timestep
        self.targets = self.targets + np.clip(self.goal - self.targets, -reach, reach)
        self._set_ctrl()

    def pose(self) -> tuple[np.ndarray, np.ndarray]:
        name = "xipos" if self.p.measure_at == "com" else "xpos"
        point, quat = self.sim.get(name, "xquat")
        return point[:, self.b], quat[:, self.b]

    def _apply_force(self) -> None:
        self.xfrc[:, self.b, :3] = self.force
        if self.p.force_at == "origin":
            xpos, xipos = self.sim.get("xpos", "xipos")
            self.xfrc[:, self.b, 3:] = np.cross(xpos[:, self.b] - xipos[:, self.b], self.force)
        self.sim.set(forward=False, xfrc_applied=self.xfrc)

    def _park(self, worlds: np.ndarray, why: list[str]) -> None:
        """Mark ``worlds`` unstable and put them back at their start state, at rest, unpushed."""
        for w, msg in zip(worlds, why):
            self.alive[w], self.error[w] = False, msg
        self.force[worlds] = 0.0
        qpos, qvel, warm = self.sim.get("qpos", "qvel", "qacc_warmstart")
        qpos[worlds], qvel[worlds], warm[worlds] = self.start["qpos"][worlds], 0.0, 0.0
        self.sim.set(forward=False, qpos=qpos, qvel=qvel, qacc_warmstart=warm)

    def steps(self, n: int, ref: tuple[np.ndarray, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
        """Step every world n times; each world's displacement (m) and rotation (deg) from ``ref``."""
        p, sim = self.p, self.sim
        p0, q0 = ref
        count = sim.n
        worst_d, worst_dot = np.zeros(count), np.ones(count)
        cur_d, cur_dot = np.zeros(count), np.ones(count)
        max_speed = np.zeros(count)
        tracking = self.alive.copy()
        done = 0
        while done < n and tracking.any():
            k = min(p.check_every, n - done)
            self._apply_force()
            self._ramp(k)
            sim.step(k)
            done += k
            point, quat = self.pose()
            qvel, time = sim.get("qvel", "time")
            d = np.linalg.norm(point - p0, axis=1)
            dot = np.abs(np.einsum("wi,wi->w", quat, q0))
            cur_d = np.where(tracking, d, cur_d)
            cur_dot = np.where(tracking, dot, cur_dot)
            worst_d = np.where(tracking, np.maximum(worst_d, d), worst_d)
            worst_dot = np.where(tracking, np.minimum(worst_dot, dot), worst_dot)
            speed = np.maximum(np.abs(qvel[:, self.rest]).max(axis=1, initial=0.0),
                               np.linalg.norm(qvel[:, self.lin], axis=1) - self.free_flight)
            bad_acc = sim.bad_qacc()
            finite = np.isfinite(qvel).all(axis=1) & np.isfinite(point).all(axis=1)
            fast = ~(speed <= p.max_speed)
            max_speed = np.where(tracking & ~fast, np.maximum(max_speed, speed), max_speed)
            stop = tracking & (bad_acc | ~finite | fast)
            if stop.any():
                worlds = np.flatnonzero(stop)
                why = []
                for w in worlds:
                    if bad_acc[w]:
                        why.append(f"MuJoCo Warp: bad qacc (non-finite or huge) by t={time[w]:.3f}s")
                    elif not finite[w]:
                        why.append(f"non-finite state at t={time[w]:.3f}s")
                    else:
                        s = speed[w] if np.isfinite(speed[w]) else np.inf
                        why.append(f"speed {s:.1f} exceeds max_speed {p.max_speed} by t={time[w]:.3f}s")
                self._park(worlds, why)
                tracking &= ~stop
        dist, dot = (worst_d, worst_dot) if p.displacement == "max" else (cur_d, cur_dot)
        return dist, np.degrees(2 * np.arccos(np.minimum(1.0, dot)))


def _run(scene: GraspScene, protocol: PushProtocol, plans: list, start: dict[str, np.ndarray],
         config: WarpConfig, wmodel) -> list[dict]:
    """The simulated part of each world's test: its settle, pushes and verdict fields."""
    p = protocol
    m, _ = protocol_model(scene, p)
    n = len(plans)
    schedule = [steps for _, steps in plans[0].targets]
    assert all([steps for _, steps in pl.targets] == schedule for pl in plans), "closings of unequal lengths"
    sim = BatchSim(m, n, config, wmodel=wmodel)
    sim.set(**start)
    run = _Batch(scene, sim, p, start)
    if p.hand_max_speed is not None:
        run.targets = np.stack([np.asarray(pl.start, float) for pl in plans])
    initial = run.pose()
    settle_d, settle_r = np.zeros(n), np.zeros(n)
    for j in range(len(plans[0].targets)):
        run.aim(np.stack([pl.targets[j][0] for pl in plans]))
        steps = plans[0].targets[j][1]
        if steps:
            dd, rr = run.steps(steps, initial)
            settle_d, settle_r = np.maximum(settle_d, dd), np.maximum(settle_r, rr)
    dd, rr = run.steps(p.settle_steps, initial)
    settle_d, settle_r = np.maximum(settle_d, dd), np.maximum(settle_r, rr)
    settled = run.alive.copy()  # a world parked while settling has no settle_mm, as on the CPU
    held = sim.state()
    disp: list[dict] = [{} for _ in range(n)]
    rot: list[dict] = [{} for _ in range(n)]
    mass = scene.object_mass_in(m)
    for direction in p.directions:
        if p.reset_between:
            sim.set(**held | {"qpos": np.where(run.alive[:, None], held["qpos"], start["qpos"]),
                                  "qvel": np.where(run.alive[:, None], held["qvel"], 0.0)})
        alive = run.alive.copy()
        ref = initial if p.reference == "initial" else run.pose()
        run.force = np.where(alive[:, None], mass * p.accel * direction_vector(direction), 0.0)
        dd, rr = run.steps(p.push_steps, ref)
        run.force = np.zeros((n, 3))
        for w in np.flatnonzero(alive & run.alive):
            disp[w][direction], rot[w][direction] = round(float(dd[w]) * 1000, 4), round(float(rr[w]), 4)
    out = []
    for w in range(n):
        row = {"settle_mm": round(float(settle_d[w]) * 1000, 4) if settled[w] else None}
        if run.error[w] is not None:
            row.update(status="unstable", displacement_mm=disp[w], rotation_deg=rot[w], error=run.error[w])
        else:
            row.update(status=verdict(p, disp[w], rot[w], float(settle_d[w]) * 1000, float(settle_r[w])),
                       displacement_mm=disp[w], rotation_deg=rot[w], error=None)
        out.append(row)
    return out


def push_test_batch(scene: GraspScene, grasps: list[np.ndarray], protocol: PushProtocol,
                    config: WarpConfig, wmodel=None) -> tuple[list[dict], WarpConfig]:
    """``push_test`` of every (validated) grasp of one scene, as the worlds of one batch.

    Returns one row per grasp, in order, with the fields ``push_test`` gives, and the config
    whose buffers were enough (``config``, or a grown one: pass it to the next batch).
    ``wmodel``: the protocol model already on the device (``put_model``), to reuse across
    batches of a scene."""
    p = protocol
    m, d = protocol_model(scene, p)
    rows, plans, live = [], [], []
    start: dict[str, list] = {k: [] for k in ("qpos", "ctrl", "mocap_pos", "mocap_quat")}
    for i, grasp in enumerate(grasps):
        row, plan = start_test(scene, m, d, np.asarray(grasp, float), p)
        rows.append(row)
        if "status" in row:
            continue
        live.append(i)
        plans.append(plan)
        for k in start:
            start[k].append(getattr(d, k).copy())
    if not live:
        return rows, config
    state = {k: np.stack(v) for k, v in start.items()}
    wmodel = put_model(m, config) if wmodel is None else wmodel
    sim_rows, config = with_room(config, lambda c: _run(scene, p, plans, state, c, wmodel))
    for i, sim_row in zip(live, sim_rows):
        rows[i].update(sim_row)
    return rows, config


class BatchScorer:
    """``push_test_batch`` over any scene's grasps in batches of at most ``config.worlds``: each
    scene's protocol model goes on the device once, and buffers grown for one batch stay grown."""

    def __init__(self, protocol: PushProtocol, config: WarpConfig):
        self.protocol, self.config = protocol, config
        self._models: dict[int, tuple[GraspScene, object]] = {}  # id(scene) -> (scene, its device model)

    def batches(self, scene: GraspScene, grasps: list[np.ndarray]):
        """The rows of ``grasps``, in order, one list per batch as each finishes."""
        if id(scene) not in self._models:
            self._models[id(scene)] = (scene, put_model(protocol_model(scene, self.protocol)[0], self.config))
        wmodel = self._models[id(scene)][1]
        for k in range(0, len(grasps), self.config.worlds):
            rows, self.config = push_test_batch(scene, grasps[k:k + self.config.worlds], self.protocol, self.config,
                                                wmodel=wmodel)
            yield rows
