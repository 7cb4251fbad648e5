"""The cylinder robot in a scene's compiled MuJoCo model.

The robot is a vertical cylinder of radius ``ROBOT_RADIUS_M`` (0.08 m, the paper's) and, in
effect, infinite height: it spans the floor to above the walls, so any wall or piece of
furniture it overlaps in the plan touches it. (Its collision geom is drawn in group 3, hidden by
default; a short cylinder that collides with nothing shows where it is.) It moves on two slide joints, ``robot_x`` and
``robot_y``, each driven by a position servo with a stiffness and damping chosen for a
critically damped response of natural frequency ``SERVO_HZ``:

    kp = m w^2,  kv = 2 m w,  w = 2 pi SERVO_HZ

integrated by ``implicitfast`` at 5 ms, a full 0.08 m step ends 0.14 mm short of its waypoint
after one planning step (0.1 s). The floor
neither collides with the robot nor with anything else; every other geom is the world's.

Collisions are read from one ``mjSENS_CONTACT`` sensor (the robot geom against the world
body, the deepest contact: found and distance) with a history of one planning step, so
``mj_step(m, d, physics_steps)`` steps and checks every physics step in C.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from harness.nav.scene import ROBOT_RADIUS_M, NavScene

ROBOT_MASS_KG = 10.0
SERVO_HZ = 9.5  # w = 60 rad/s
TIMESTEP_S = 0.005
_FOUND, _DIST = 1, 8
_REDUCE_MINDIST = 1


@dataclass
class NavModel:
    """A scene's compiled model with the robot, and the addresses the executor reads."""

    scene: NavScene
    model: mujoco.MjModel
    qpos: np.ndarray  # the two slide joints' qpos addresses (x, y)
    robot_geom: int
    history_adr: int
    nsample: int

    @classmethod
    def build(cls, scene: NavScene, physics_steps: int = 20) -> "NavModel":
        spec = build_spec(scene, physics_steps)
        m = spec.compile()
        sensor = m.sensor("robot_contact").id
        return cls(scene, m, np.array([m.joint("robot_x").qposadr[0], m.joint("robot_y").qposadr[0]]),
                   m.geom("robot").id, int(m.sensor_historyadr[sensor]), physics_steps)

    def piece_name(self, geom: int) -> str:
        return self.model.geom(geom).name or f"geom{geom}"


def build_spec(scene: NavScene, physics_steps: int = 20, contact_sensor: bool = True) -> mujoco.MjSpec:
    """The scene's MJCF with the robot, its servos and (unless not ``contact_sensor``: the bare
    physics of ``scripts/bench_nav.py``) its contact sensor."""
    spec = mujoco.MjSpec.from_string(scene.mjcf())
    spec.option.timestep = TIMESTEP_S
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    spec.option.gravity = [0, 0, -9.81]
    height = scene.config.wall_height_m + 0.5
    body = spec.worldbody.add_body(name="robot")
    for axis, name in (((1, 0, 0), "robot_x"), ((0, 1, 0), "robot_y")):
        body.add_joint(name=name, type=mujoco.mjtJoint.mjJNT_SLIDE, axis=list(axis))
    body.add_geom(name="robot", type=mujoco.mjtGeom.mjGEOM_CYLINDER, size=[ROBOT_RADIUS_M, height / 2, 0],
                  pos=[0, 0, height / 2 + 0.01], mass=ROBOT_MASS_KG, rgba=[0.9, 0.3, 0.2, 0.15], group=3,
                  contype=1, conaffinity=1)
    body.add_geom(name="robot_visual", type=mujoco.mjtGeom.mjGEOM_CYLINDER, size=[ROBOT_RADIUS_M, 0.25, 0],
                  pos=[0, 0, 0.26], mass=0, rgba=[0.9, 0.3, 0.2, 1], contype=0, conaffinity=0)
    w = 2 * np.pi * SERVO_HZ
    for name in ("robot_x", "robot_y"):
        a = spec.add_actuator(name=name, target=name, trntype=mujoco.mjtTrn.mjTRN_JOINT)
        a.set_to_position(kp=ROBOT_MASS_KG * w * w, kv=2 * ROBOT_MASS_KG * w)
    spec.visual.headlight.diffuse = [0.5, 0.5, 0.5]
    spec.visual.headlight.ambient = [0.35, 0.35, 0.35]
    spec.worldbody.add_light(name="ceiling", pos=[scene.size_m[0] / 2, scene.size_m[1] / 2, 6], dir=[0, 0, -1],
                             diffuse=[0.4, 0.4, 0.4], castshadow=False)
    if not contact_sensor:
        return spec
    s = spec.add_sensor(name="robot_contact", type=mujoco.mjtSensor.mjSENS_CONTACT,
                        objtype=mujoco.mjtObj.mjOBJ_GEOM, objname="robot",
                        reftype=mujoco.mjtObj.mjOBJ_BODY, refname="world")
    s.intprm[0], s.intprm[1], s.intprm[2] = _FOUND | _DIST, _REDUCE_MINDIST, 1
    s.nsample = physics_steps
    return spec
