"""A protocol's physics applied to a grasp scene: a private copy of the compiled model.

Each field of ``PushProtocol`` that describes the physics maps to MuJoCo model fields:

    object_density, object_mass   body_mass and body_inertia scaled by the same factor
                                  (uniform density: mass and inertia scale together)
    object_lin_damping c          dof_damping = c * m on the free joint's translations, so
                                  the damping force -c m v decelerates at c per unit speed,
                                  as PhysX's linear damping does
    object_ang_damping c          dof_damping = c * I_kk on its rotations, I_kk the diagonal
                                  of the inertia in the body frame (the free joint's angular
                                  velocity is in that frame; exact about principal axes)
    object_friction, hand_friction geom_friction (MuJoCo takes the larger of a pair's)
    hand_kp                       position actuators: gain kp, bias -kp q
    hand_kv                       the position actuators' velocity gain: bias -kp q - kv qdot,
                                  clamped with the rest of the drive by the force range, as
                                  PhysX clamps its PD drive (this large a gain next to small
                                  link inertias needs the implicitfast integrator)
    hand_effort                   actuator force range +-effort
    hand_armature                 dof_armature of the hand joints
    hand_condim, hand_solref, hand_solimp   the hand geoms' contact parameters
    object_solref, object_solimp  the object geoms' (MuJoCo averages a pair's solref and solimp)
    timestep, gravity, integrator, cone, noslip_iterations, impratio   model options

The constants MuJoCo derives from masses and armature at compile time (``body_invweight0``,
``dof_invweight0``, which scale the contact softness) are then recomputed (``mj_setConst``),
so the copy behaves as a model compiled with those values. The scene's own model is never
changed: the evaluator, the data engine's kinematics and
the penetration metric all read it.
"""

from __future__ import annotations

import copy

import mujoco
import numpy as np

from harness.grasp.protocol import PushProtocol
from harness.sim.scene import GraspScene
from harness.sim.transforms import quat_to_matrix

PHYSICS_FIELDS = ("object_density", "object_mass", "object_friction", "object_lin_damping", "object_ang_damping",
                  "object_solref", "object_solimp",
                  "hand_friction", "hand_kp", "hand_kv", "hand_effort", "hand_armature", "hand_condim",
                  "hand_solref", "hand_solimp", "timestep", "gravity", "integrator", "cone",
                  "noslip_iterations", "impratio")


def set_options(opt: mujoco.MjOption, p: PushProtocol) -> None:
    """The protocol's model options (timestep, gravity, integrator, cone, noslip, impratio)."""
    opt.timestep = p.timestep
    opt.gravity[:] = p.gravity
    if p.integrator is not None:
        opt.integrator = getattr(mujoco.mjtIntegrator, f"mjINT_{p.integrator.upper()}")
    if p.cone is not None:
        opt.cone = getattr(mujoco.mjtCone, f"mjCONE_{p.cone.upper()}")
    if p.noslip_iterations is not None:
        opt.noslip_iterations = p.noslip_iterations
    if p.impratio is not None:
        opt.impratio = p.impratio


def _configure(scene: GraspScene, p: PushProtocol) -> mujoco.MjModel:
    m = copy.copy(scene.model)
    set_options(m.opt, p)
    b, dof = scene.object_body, scene.object_dof
    scale = 1.0
    if p.object_mass is not None:
        scale = p.object_mass / m.body_mass[b]
    elif p.object_density is not None:
        scale = p.object_density / scene.obj.density
    m.body_mass[b] *= scale
    m.body_inertia[b] *= scale
    R = quat_to_matrix(m.body_iquat[b])
    inertia_body = np.diag(R @ np.diag(m.body_inertia[b]) @ R.T)
    m.dof_damping[dof:dof + 3] = p.object_lin_damping * m.body_mass[b]
    m.dof_damping[dof + 3:dof + 6] = p.object_ang_damping * inertia_body
    if p.object_friction is not None:
        m.geom_friction[scene.object_geoms] = p.object_friction
    if p.object_solref is not None:
        m.geom_solref[scene.object_geoms] = p.object_solref
    if p.object_solimp is not None:
        m.geom_solimp[scene.object_geoms, :len(p.object_solimp)] = p.object_solimp

    hand = scene.hand_geoms
    if p.hand_friction is not None:
        m.geom_friction[hand] = p.hand_friction
    if p.hand_condim is not None:
        m.geom_condim[hand] = p.hand_condim
    if p.hand_solref is not None:
        m.geom_solref[hand] = p.hand_solref
    if p.hand_solimp is not None:
        m.geom_solimp[hand, :len(p.hand_solimp)] = p.hand_solimp
    if p.hand_kp is not None:
        m.actuator_gainprm[:, 0] = p.hand_kp
        m.actuator_biasprm[:, 1] = -p.hand_kp
    if p.hand_effort is not None:
        m.actuator_forcelimited[:] = 1
        m.actuator_forcerange[:] = [-p.hand_effort, p.hand_effort]
    if p.hand_kv is not None:
        m.actuator_biasprm[:, 2] = -p.hand_kv
    if p.hand_armature is not None:
        m.dof_armature[scene.joint_dof] = p.hand_armature
    mujoco.mj_setConst(m, mujoco.MjData(m))  # the constants compiled from the old masses and armature
    return m


def protocol_model(scene: GraspScene, protocol: PushProtocol) -> tuple[mujoco.MjModel, mujoco.MjData]:
    """The model of ``scene`` under ``protocol``'s physics and a data for it (cached on the scene)."""
    key = tuple(repr(getattr(protocol, f)) for f in PHYSICS_FIELDS)
    cache = scene.protocol_models
    if key not in cache:
        m = _configure(scene, protocol)
        cache[key] = (m, mujoco.MjData(m))
    return cache[key]
