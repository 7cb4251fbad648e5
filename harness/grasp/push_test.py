"""One grasp under one push protocol: the physics of the benchmark.

    reset -> set grasp (mocap root, joint qpos, PD targets = q + squeeze)
          -> measure penetration at the grasp pose
          -> settle -> for each direction d: [reset to settled state]
                                             apply F = m * accel * d at the object's COM
                                             track displacement and rotation

A row is ``unstable`` when MuJoCo reports bad qacc/qpos/qvel, the state turns
non-finite, or a speed exceeds ``protocol.max_speed``; it is never a success.
"""

from __future__ import annotations

from typing import Callable

import mujoco
import numpy as np

from harness.grasp.protocol import PushProtocol
from harness.sim.scene import GraspScene
from harness.sim.stability import bad_state_warning

_AXES = {"x": 0, "y": 1, "z": 2}


Observer = Callable[[mujoco.MjData, str, np.ndarray], None]


class Unstable(Exception):
    pass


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


def _run(scene: GraspScene, data: mujoco.MjData, n: int, protocol: PushProtocol,
         observer: Observer | None = None, phase: str = "") -> tuple[float, float]:
    """Step n times; return the max displacement (m) and rotation (deg) from the start.

    Pose and speed are sampled every ``check_every`` steps; MuJoCo's warning counters
    and finiteness, which persist, are checked once at the end.
    """
    m, b = scene.model, scene.object_body
    p0, q0 = data.xpos[b].copy(), data.xquat[b].copy()
    # The pushed object may fly off at up to accel * (push time) under the protocol's own
    # force: that is a failed grasp, not a blow-up, so its linear speed gets that allowance.
    lin = np.arange(scene.object_dof, scene.object_dof + 3)
    rest = np.setdiff1d(np.arange(m.nv), lin)
    free_flight = protocol.accel * protocol.push_s * len(protocol.directions)
    max_d = max_speed = 0.0
    min_dot = 1.0
    done = 0
    while done < n:
        k = min(protocol.check_every, n - done)
        mujoco.mj_step(m, data, k)
        done += k
        max_d = max(max_d, float(np.linalg.norm(data.xpos[b] - p0)))
        if observer is not None:
            observer(data, phase, data.xpos[b] - p0)
        min_dot = min(min_dot, abs(float(data.xquat[b] @ q0)))
        speed = max(float(np.abs(data.qvel[rest]).max(initial=0.0)),
                    float(np.linalg.norm(data.qvel[lin])) - free_flight)
        if not speed <= protocol.max_speed:  # also true for NaN
            max_speed = speed if np.isfinite(speed) else np.inf
            break
        max_speed = max(max_speed, speed)
    _check(data, protocol, max_speed)
    return max_d, float(np.degrees(2 * np.arccos(min(1.0, min_dot))))


def push_test(scene: GraspScene, data: mujoco.MjData, grasp: np.ndarray, protocol: PushProtocol,
              observer: Observer | None = None) -> dict:
    """Run the protocol on one (validated) grasp vector. Returns the row's measured fields.

    ``observer(data, phase, displacement)``, if given, is called every ``check_every``
    steps with the phase ("settle" or a direction) and the object's displacement from
    the start of that phase; it must not change ``data`` (video uses it).
    """
    m = scene.model
    m.opt.timestep = protocol.timestep
    m.opt.gravity[:] = protocol.gravity
    scene.set_grasp(data, grasp, protocol.squeeze, protocol.squeeze_slide)
    row: dict = {"penetration_mm": round(scene.penetration_mm(data), 4),
                 "coupling_rad": round(scene.coupling_rad(np.asarray(grasp[9:], float)), 4)}
    disp, rot = {}, {}
    try:
        settle_d, settle_r = _run(scene, data, protocol.settle_steps, protocol, observer, "settle")
        row["settle_mm"] = round(settle_d * 1000, 4)
        settled = np.empty(mujoco.mj_stateSize(m, mujoco.mjtState.mjSTATE_FULLPHYSICS))
        mujoco.mj_getState(m, data, settled, mujoco.mjtState.mjSTATE_FULLPHYSICS)
        force = scene.object_mass * protocol.accel
        for d in protocol.directions:
            if protocol.reset_between:
                mujoco.mj_setState(m, data, settled, mujoco.mjtState.mjSTATE_FULLPHYSICS)
                mujoco.mj_forward(m, data)
            data.xfrc_applied[scene.object_body, :3] = force * direction_vector(d)
            dd, rr = _run(scene, data, protocol.push_steps, protocol, observer, d)
            data.xfrc_applied[scene.object_body, :3] = 0.0
            disp[d], rot[d] = round(dd * 1000, 4), round(rr, 4)
    except Unstable as e:
        row.update(status="unstable", displacement_mm=disp, rotation_deg=rot, error=str(e))
        return row
    limit_mm = protocol.max_displacement_m * 1000
    ok = settle_d * 1000 < limit_mm and all(v < limit_mm for v in disp.values())
    if protocol.max_rotation_deg is not None:
        ok = ok and settle_r < protocol.max_rotation_deg
        ok = ok and all(v < protocol.max_rotation_deg for v in rot.values())
    row.update(status="success" if ok else "fail", displacement_mm=disp, rotation_deg=rot, error=None)
    return row
