"""One grasp under one push protocol: the physics of the benchmark.

    model, data <- the scene under the protocol's physics (harness.grasp.physics)
    set the grasp pose -> measure penetration, self-penetration, links in contact and
                          DexGraspBench's contact and force-closure metrics (harness.grasp.analysis)
    closing <- the protocol's squeeze mode (harness.grasp.squeeze)
    reset to the closing's start -> [pre-grasp penetration check]
    track each closing target -> hold ``settle_s``
    for each direction d: [reset to the held state]
                          apply F = m * accel * d at the centre of mass or the body origin
                          track the displacement and rotation of the measured point

A row is ``unstable`` when MuJoCo reports bad qacc/qpos/qvel, the state turns
non-finite, or a speed exceeds ``protocol.max_speed``; it is never a success.
"""

from __future__ import annotations

from typing import Callable

import mujoco
import numpy as np

from harness.errors import HarnessError
from harness.grasp.analysis import analysis_metrics
from harness.grasp.physics import protocol_model
from harness.grasp.protocol import PushProtocol
from harness.grasp.squeeze import Closing, closing, start_targets
from harness.sim.scene import GraspScene
from harness.sim.stability import bad_state_warning

_AXES = {"x": 0, "y": 1, "z": 2}
_STATE = mujoco.mjtState.mjSTATE_INTEGRATION

Observer = Callable[[mujoco.MjData, str, np.ndarray], None]


class Unstable(HarnessError):
    """The simulation diverged (non-finite state or a runaway speed); the grasp is marked unstable."""


def direction_vector(d: str) -> np.ndarray:
    v = np.zeros(3)
    v[_AXES[d[1]]] = 1.0 if d[0] == "+" else -1.0
    return v


def _check(data: mujoco.MjData, protocol: PushProtocol, max_speed: float) -> None:
    if (warning := bad_state_warning(data)) is not None:
        raise Unstable(f"MuJoCo warning {warning} at t={data.time:.3f}s")
    if not (np.isfinite(data.qpos).all() and np.isfinite(data.qvel).all()):
        raise Unstable(f"non-finite state at t={data.time:.3f}s")
    if max_speed > protocol.max_speed:
        raise Unstable(f"speed {max_speed:.1f} exceeds max_speed {protocol.max_speed} by t={data.time:.3f}s")


class _Run:
    """Steps one test, tracking the measured point against a reference pose."""

    def __init__(self, scene: GraspScene, model: mujoco.MjModel, data: mujoco.MjData, protocol: PushProtocol,
                 observer: Observer | None):
        self.scene, self.m, self.d, self.p, self.observer = scene, model, data, protocol, observer
        b = scene.object_body
        self.point = data.xipos[b] if protocol.measure_at == "com" else data.xpos[b]  # live views
        lin = np.arange(scene.object_dof, scene.object_dof + 3)
        self.lin, self.rest = lin, np.setdiff1d(np.arange(model.nv), lin)
        # The pushed object may fly off at up to accel * (push time) under the protocol's own
        # force: that is a failed grasp, not a blow-up, so its linear speed gets that allowance.
        self.free_flight = protocol.accel * protocol.push_s * len(protocol.directions)
        self.force = np.zeros(3)
        self.targets = self.goal = None

    def aim(self, goal: np.ndarray) -> None:
        """New closing targets: taken at once, or approached at ``hand_max_speed``."""
        self.goal = np.asarray(goal, float)
        if self.p.hand_max_speed is None or self.targets is None:
            self.targets = self.goal.copy()
        self.scene.set_targets(self.d, self.targets)

    def _ramp(self, k: int) -> None:
        if self.p.hand_max_speed is None or self.goal is None:
            return
        reach = self.p.hand_max_speed * k * self.m.opt.timestep
        self.targets = self.targets + np.clip(self.goal - self.targets, -reach, reach)
        self.scene.set_targets(self.d, self.targets)

    def pose(self) -> tuple[np.ndarray, np.ndarray]:
        return self.point.copy(), self.d.xquat[self.scene.object_body].copy()

    def _apply_force(self) -> None:
        b = self.scene.object_body
        self.d.xfrc_applied[b, :3] = self.force
        if self.p.force_at == "origin":  # xfrc_applied acts at the COM: add the moment of the offset
            self.d.xfrc_applied[b, 3:] = np.cross(self.d.xpos[b] - self.d.xipos[b], self.force)

    def steps(self, n: int, phase: str, ref: tuple[np.ndarray, np.ndarray]) -> tuple[float, float]:
        """Step n times; return the displacement (m) and rotation (deg) of the measured point
        from ``ref``: the largest over the checks or the final one (``protocol.displacement``)."""
        p, d = self.p, self.d
        p0, q0 = ref
        worst_d, worst_dot, max_speed = 0.0, 1.0, 0.0
        cur_d, cur_dot = 0.0, 1.0
        done = 0
        while done < n:
            k = min(p.check_every, n - done)
            self._apply_force()
            self._ramp(k)
            mujoco.mj_step(self.m, d, k)
            done += k
            disp = self.point - p0
            cur_d = float(np.linalg.norm(disp))
            cur_dot = abs(float(d.xquat[self.scene.object_body] @ q0))
            worst_d, worst_dot = max(worst_d, cur_d), min(worst_dot, cur_dot)
            if self.observer is not None:
                self.observer(d, phase, disp)
            speed = max(float(np.abs(d.qvel[self.rest]).max(initial=0.0)),
                        float(np.linalg.norm(d.qvel[self.lin])) - self.free_flight)
            if not speed <= p.max_speed:  # also true for NaN
                max_speed = speed if np.isfinite(speed) else np.inf
                break
            max_speed = max(max_speed, speed)
        _check(d, p, max_speed)
        dist, dot = (worst_d, worst_dot) if p.displacement == "max" else (cur_d, cur_dot)
        return dist, float(np.degrees(2 * np.arccos(min(1.0, dot))))


def _hand_object_depth_mm(scene: GraspScene, data: mujoco.MjData) -> float:
    """Deepest hand-object contact MuJoCo finds now (0 if none)."""
    n = data.ncon
    if n == 0:
        return 0.0
    g1, g2, dist = data.contact.geom1[:n], data.contact.geom2[:n], data.contact.dist[:n]
    obj = np.isin(g1, scene.object_geoms) != np.isin(g2, scene.object_geoms)
    return float(max(0.0, -dist[obj].min(initial=0.0)) * 1000)


def start_test(scene: GraspScene, model: mujoco.MjModel, data: mujoco.MjData, grasp: np.ndarray,
               protocol: PushProtocol) -> tuple[dict, Closing]:
    """The row's static fields at the grasp pose and the protocol's closing; ``data`` is left at
    the closing's start. A row that already has a ``status`` failed the pre-grasp check."""
    p, m, d = protocol, model, data
    scene.set_grasp(d, grasp, model=m)
    row: dict = {"penetration_mm": round(scene.penetration_mm(d), 4),
                 "self_penetration_mm": round(scene.self_penetration_mm(d), 4),
                 "contact_links": scene.contact_links(d),
                 "coupling_rad": round(scene.coupling_rad(np.asarray(grasp[9:], float)), 4),
                 **analysis_metrics(scene, grasp)}
    plan = closing(scene, d, grasp, p)
    scene.set_grasp(d, grasp, joints=plan.start, targets=start_targets(plan, p), model=m)
    if p.pregrasp_max_penetration_mm is not None:
        depth = _hand_object_depth_mm(scene, d)
        if depth > p.pregrasp_max_penetration_mm:
            row.update(status="fail", displacement_mm={}, rotation_deg={}, settle_mm=None,
                       error=f"pre-grasp penetration {depth:.1f} mm > {p.pregrasp_max_penetration_mm} mm")
    return row, plan


def verdict(protocol: PushProtocol, disp_mm: dict, rot_deg: dict, settle_mm: float, settle_deg: float) -> str:
    """success or fail, from every push's displacement and rotation and the hold's drift."""
    p = protocol
    limit_mm = p.max_displacement_m * 1000
    ok = all(v < limit_mm for v in disp_mm.values())
    if p.check_settle:
        ok = ok and settle_mm < limit_mm
    if p.max_rotation_deg is not None:
        ok = ok and all(v < p.max_rotation_deg for v in rot_deg.values())
        if p.check_settle:
            ok = ok and settle_deg < p.max_rotation_deg
    return "success" if ok else "fail"


def push_test(scene: GraspScene, grasp: np.ndarray, protocol: PushProtocol, observer: Observer | None = None) -> dict:
    """Run the protocol on one (validated) grasp vector. Returns the row's measured fields.

    ``observer(data, phase, displacement)``, if given, is called every ``check_every``
    steps with the phase ("close", "settle" or a direction) and the measured point's
    displacement from its reference; it must not change ``data`` (video uses it).
    """
    p = protocol
    m, d = protocol_model(scene, p)
    row, plan = start_test(scene, m, d, grasp, p)
    if "status" in row:
        return row
    disp: dict = {}
    rot: dict = {}
    run = _Run(scene, m, d, p, observer)
    if p.hand_max_speed is not None:
        run.targets = np.asarray(plan.start, float)
    initial = run.pose()
    try:
        settle_d = settle_r = 0.0
        for targets, n in plan.targets:
            run.aim(targets)
            if n:
                dd, rr = run.steps(n, "close", initial)
                settle_d, settle_r = max(settle_d, dd), max(settle_r, rr)
        dd, rr = run.steps(p.settle_steps, "settle", initial)
        settle_d, settle_r = max(settle_d, dd), max(settle_r, rr)
        row["settle_mm"] = round(settle_d * 1000, 4)
        held = np.empty(mujoco.mj_stateSize(m, _STATE))
        mujoco.mj_getState(m, d, held, _STATE)
        for direction in p.directions:
            if p.reset_between:
                mujoco.mj_setState(m, d, held, _STATE)
                mujoco.mj_forward(m, d)
            ref = initial if p.reference == "initial" else run.pose()
            run.force = scene.object_mass_in(m) * p.accel * direction_vector(direction)
            dd, rr = run.steps(p.push_steps, direction, ref)
            run.force = np.zeros(3)
            d.xfrc_applied[scene.object_body] = 0.0
            disp[direction], rot[direction] = round(dd * 1000, 4), round(rr, 4)
    except Unstable as e:
        row.update(status="unstable", displacement_mm=disp, rotation_deg=rot, error=str(e))
        row.setdefault("settle_mm", None)
        return row
    row.update(status=verdict(p, disp, rot, settle_d * 1000, settle_r), displacement_mm=disp, rotation_deg=rot,
               error=None)
    return row
