"""Whether a protocol's contacts stand in for rigid ones: a box held between two pads.

MuJoCo's contacts are soft. A contact at depth r > 0 (penetration) carries a force f where
the solver's regularisation balances its reference acceleration (R f = a_ref, at rest):

    r d(r)^2 = (1 - d(r)) A f (d_max tau zeta)^2                            (1)

(for elliptic cones, where the normal force is one constraint row; a pyramidal cone spreads
it over the cone's edges and sinks deeper)
with d(r) the impedance that ``solimp`` = (d_0, d_max, width, midpoint, power) gives at depth
r, (tau, zeta) = ``solref`` and A the pair's inverse weight (``body_invweight0`` of the two
bodies: 1/m each for a free box and a pad on a slide). MuJoCo raises tau to at least two
time steps (its ``refsafe``), so a stiff contact needs a short step as well. A pair's solref
and solimp are the mean of its two geoms'.

A rigid contact holds any tangential force below the Coulomb limit mu N and slides above it.
A soft one creeps below the limit (at v = R_t T / b), unless noslip iterations remove the
creep; a pyramidal cone's limit is |f_1| + |f_2| <= mu N, below mu N off its axes.

``pad_check`` puts a free box of ``box_mass_kg`` between two spherical pads of
``pad_mass_kg`` on slides, each pressed with ``force_n``, the protocol's hand contact
parameters on the pads and its object parameters on the box, its options and friction.
After ``SETTLE_S`` it reads the steady depth; then, from that state, it pushes the box
tangentially at 0.9 x the limit 2 mu F along y and along y+z, and at 1.2 x along y, for the
protocol's whole push time (directions x push_s). It passes when the depth is under
``MAX_DEPTH_MM``, the box moves less than ``MAX_SLIP_MM`` below the limit and more than the
protocol's displacement limit above it. ``end_of_hold_depth_mm`` reads the same depth limit in
the grasp test itself.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import mujoco
import numpy as np
from scipy.optimize import brentq

from harness.grasp.physics import set_options
from harness.grasp.protocol import PushProtocol
from harness.sim.hands import SHADOW, HandSpec

SETTLE_S = 0.5
MAX_DEPTH_MM = 1.0
MAX_SLIP_MM = 1.0
BELOW_LIMIT = 0.9  # tangential loads of the check, as fractions of the friction limit
ABOVE_LIMIT = 1.2
LEVER_M = 0.02  # a fingertip contact's distance from its joint: the drive's torque limit over it is the check's force
BOX_HALF_M = 0.02
PAD_RADIUS_M = 0.01

_MJCF_SOLREF = (0.02, 1.0)
_MJCF_SOLIMP = (0.9, 0.95, 0.001, 0.5, 2.0)


def impedance(depth_m: float, solimp: tuple[float, ...]) -> float:
    """MuJoCo's impedance d(r) of ``solimp`` at penetration ``depth_m``."""
    d0, dmax, width, mid, power = _solimp(solimp)
    x = min(abs(depth_m) / width, 1.0)
    if x >= 1.0:
        return dmax
    y = x ** power / mid ** (power - 1) if x <= mid else 1 - (1 - x) ** power / (1 - mid) ** (power - 1)
    return d0 + y * (dmax - d0)


def _solimp(s: tuple[float, ...] | None) -> list[float]:
    s = () if s is None else tuple(float(v) for v in s)
    return list(s + _MJCF_SOLIMP[len(s):])[:5]


def pair_parameters(p: PushProtocol, hand_solref: tuple[float, ...] = _MJCF_SOLREF,
                    hand_solimp: tuple[float, ...] = _MJCF_SOLIMP) -> tuple[np.ndarray, np.ndarray]:
    """The solref and solimp of a hand-object contact under ``p``: the mean of the two geoms'
    (``hand_*``: the hand MJCF's own, where the protocol keeps them)."""
    h_ref = np.array(p.hand_solref or hand_solref, float)
    o_ref = np.array(p.object_solref or _MJCF_SOLREF, float)
    h_imp = np.array(_solimp(p.hand_solimp or hand_solimp), float)
    o_imp = np.array(_solimp(p.object_solimp), float)
    return (h_ref + o_ref) / 2, (h_imp + o_imp) / 2


def closed_form_depth_m(force_n: float, inv_weight: float, solref, solimp, timestep: float) -> float:
    """The depth r of equation (1) at which one contact carries ``force_n``."""
    tau, zeta = max(solref[0], 2 * timestep), solref[1]
    dmax = solimp[1]

    def residual(r: float) -> float:
        d = impedance(r, solimp)
        return r * d * d - (1 - d) * inv_weight * force_n * (dmax * tau * zeta) ** 2

    if residual(10.0) < 0:  # no depth within 10 m carries it: the pads pass through
        return float("inf")
    return float(brentq(residual, 0.0, 10.0, xtol=1e-12))


@dataclass(frozen=True)
class PadCheck:
    depth_mm: float  # steady penetration of each pad, simulated (inf: the box was squeezed out)
    depth_closed_form_mm: float  # equation (1), for elliptic cones
    slip_mm: dict[str, float]  # box displacement under each tangential load, e.g. "0.9 y"
    max_displacement_mm: float  # the protocol's success limit

    @property
    def failures(self) -> list[str]:
        out = []
        if not self.depth_mm < MAX_DEPTH_MM:
            out.append(f"depth {self.depth_mm:.3f} mm >= {MAX_DEPTH_MM} mm")
        for load, slip in self.slip_mm.items():
            below = float(load.split()[0]) < 1
            if below and not slip < MAX_SLIP_MM:
                out.append(f"slips {slip:.3g} mm at {load} x the friction limit")
            if not below and not slip > self.max_displacement_mm:
                out.append(f"holds ({slip:.3g} mm) at {load} x the friction limit")
        return out

    @property
    def passed(self) -> bool:
        return not self.failures


def _pad_model(p: PushProtocol, box_mass_kg: float, pad_mass_kg: float) -> mujoco.MjModel:
    spec = mujoco.MjSpec()
    hand_friction = list(p.hand_friction or (1.0, 0.005, 0.0001))
    box = spec.worldbody.add_body(name="box")
    box.add_freejoint()
    box.add_geom(name="box", type=mujoco.mjtGeom.mjGEOM_BOX, size=[BOX_HALF_M] * 3, mass=box_mass_kg, condim=4,
                 friction=list(p.object_friction or (1.0, 0.005, 0.0001)),
                 solref=list(p.object_solref or _MJCF_SOLREF), solimp=_solimp(p.object_solimp))
    for side in (-1, 1):
        pad = spec.worldbody.add_body(name=f"pad{side:+d}", pos=[side * (BOX_HALF_M + PAD_RADIUS_M), 0, 0])
        pad.add_joint(name=f"slide{side:+d}", type=mujoco.mjtJoint.mjJNT_SLIDE, axis=[1, 0, 0])
        pad.add_geom(type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[PAD_RADIUS_M, 0, 0], mass=pad_mass_kg,
                     condim=p.hand_condim or 3, friction=hand_friction, solref=list(p.hand_solref or _MJCF_SOLREF),
                     solimp=_solimp(p.hand_solimp))
        spec.add_actuator(target=f"slide{side:+d}", trntype=mujoco.mjtTrn.mjTRN_JOINT, gear=[-side, 0, 0, 0, 0, 0])
    m = spec.compile()
    set_options(m.opt, p)  # as the evaluator's model (harness.grasp.physics)
    return m


def pad_check(p: PushProtocol, force_n: float, box_mass_kg: float, pad_mass_kg: float) -> PadCheck:
    """The box between two pads under ``p``'s contacts (module docstring)."""
    m = _pad_model(p, box_mass_kg, pad_mass_kg)
    d = mujoco.MjData(m)
    d.ctrl[:] = force_n
    mujoco.mj_step(m, d, int(round(SETTLE_S / p.timestep)))
    pads = {int(m.geom_bodyid[g]) for c in d.contact[:d.ncon] for g in (c.geom1, c.geom2)} - {m.body("box").id}
    depth_m = float(-d.contact.dist[:d.ncon].min()) if len(pads) == 2 else float("inf")  # else squeezed out
    box = m.body("box").id
    A = m.body_invweight0[box, 0] + m.body_invweight0[m.body("pad+1").id, 0]
    ref, imp = pair_parameters(p)
    mu = max((p.hand_friction or (1.0,))[0], (p.object_friction or (1.0,))[0])
    state = np.empty(mujoco.mj_stateSize(m, mujoco.mjtState.mjSTATE_INTEGRATION))
    mujoco.mj_getState(m, d, state, mujoco.mjtState.mjSTATE_INTEGRATION)
    push_steps = int(round(len(p.directions) * p.push_s / p.timestep))
    slip = {}
    for k, axis, name in ((BELOW_LIMIT, (0, 1, 0), "y"), (BELOW_LIMIT, (0, 1, 1), "y+z"), (ABOVE_LIMIT, (0, 1, 0), "y")):
        mujoco.mj_setState(m, d, state, mujoco.mjtState.mjSTATE_INTEGRATION)
        mujoco.mj_forward(m, d)
        start = d.xpos[box].copy()
        d.xfrc_applied[box, :3] = k * mu * 2 * force_n * np.asarray(axis, float) / np.linalg.norm(axis)
        mujoco.mj_step(m, d, push_steps)
        d.xfrc_applied[box] = 0.0
        slip[f"{k} {name}"] = float(np.linalg.norm((d.xpos[box] - start)[1:]) * 1000)  # across the pads
    return PadCheck(depth_mm=depth_m * 1000,
                    depth_closed_form_mm=closed_form_depth_m(force_n, A, ref, imp, p.timestep) * 1000,
                    slip_mm=slip, max_displacement_mm=p.max_displacement_m * 1000)


def closing_rad(p: PushProtocol, joint_range_rad: float) -> float:
    """How far the closing drives a touching joint past the grasp: ``squeeze_rad`` (fixed),
    ``normal_step_rad`` (normal) or (``squeeze_scale`` - 1) x the widest joint range (scale)."""
    if p.squeeze == "fixed":
        return p.squeeze_rad
    if p.squeeze == "normal":
        return p.normal_step_rad
    return (p.squeeze_scale - 1.0) * joint_range_rad


def preset_load(p: PushProtocol, hand: HandSpec = SHADOW, objects: list[str] | None = None
                ) -> tuple[float, float, float]:
    """The check's (force_n, box_mass_kg, pad_mass_kg) for ``p``. The force: the largest
    torque the closing asks of a joint, min(kp x ``closing_rad``, the force range), over
    ``LEVER_M``, with the protocol's gains and efforts or the MJCF's largest. The box: the
    lightest of ``objects`` (default: the test split) under ``p``. The pad: the most mobile
    hand link, of mass 1 / its largest ``body_invweight0`` under ``p``."""
    from harness.grasp.physics import protocol_model
    from harness.sim.objects import object_names
    from harness.sim.scene import scene_for

    box_kg, pad_kg, torque = np.inf, np.inf, 0.0
    for name in objects or list(object_names("test")):
        scene, _ = scene_for(hand, name)
        m, _ = protocol_model(scene, p)
        box_kg = min(box_kg, float(m.body_mass[scene.object_body]))
        links = np.unique(m.geom_bodyid[scene.hand_geoms])
        pad_kg = min(pad_kg, 1.0 / float(m.body_invweight0[links, 0].max()))
        kp = float(m.actuator_gainprm[:, 0].max())
        effort = float(np.abs(m.actuator_forcerange).max()) if m.actuator_forcelimited.any() else np.inf
        widest = float(np.ptp(scene.joint_range, axis=1).max())
        torque = max(torque, min(kp * closing_rad(p, widest), effort))
    return torque / LEVER_M, box_kg, pad_kg


def end_of_hold_depth_mm(scene, grasp: np.ndarray, p: PushProtocol) -> float:
    """The deepest hand-object contact of ``scene`` (a ``GraspScene``) at the end of the hold
    of ``grasp`` under ``p``: the check's depth limit, read in the test itself (no pushes)."""
    from harness.grasp.push_test import push_test

    geoms = set(scene.object_geoms.tolist())
    last = {"mm": 0.0}

    def observe(data: mujoco.MjData, phase: str, _disp) -> None:
        if phase == "settle":
            depth = [-c.dist for c in data.contact[:data.ncon] if (c.geom1 in geoms) != (c.geom2 in geoms)]
            last["mm"] = max(depth, default=0.0) * 1000

    push_test(scene, np.asarray(grasp, float), dataclasses.replace(p, directions=()), observer=observe)
    return last["mm"]
