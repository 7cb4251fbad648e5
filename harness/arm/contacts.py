"""Arm contacts at every physics step, read from MuJoCo contact sensors.

A collision is any contact MuJoCo generates between a geom of the arm (the subtree of
``panda0_link0``, fingers included) and a geom of the world body (the table and the
obstacles), or between two arm geoms that the model does not exclude (MuJoCo skips
parent-child pairs and bodies welded together). MuJoCo generates a contact, and pushes
the geoms apart, when their distance is below the pair's margin: 0 for every geom here
but the Franka finger pads, whose MJCF gives them 1 mm. So a collision is a distance
< 0, or < 1 mm for a finger pad; the penetration depth is max(0, -distance).

Four ``mjSENS_CONTACT`` sensors, each keeping its last ``nsample`` readings in MuJoCo's
sensor history, are evaluated inside every ``mj_step`` (at the state the step starts
from), so the stepping and the check both stay in C:

    env_dist    arm vs world, the deepest contact     (found, force[3], dist)
    env_force   arm vs world, the largest force       (found, force[3], dist)
    self_dist   arm vs arm,   the deepest contact
    self_force  arm vs arm,   the largest force

``force[0]`` is the normal force in the contact frame, the value ``mj_contactForce``
gives. After ``k <= nsample`` steps, ``ContactMonitor.read(data, k)`` reduces the last
``k`` readings; a physics step that began in contact counts once in ``steps``. The state
after an episode's last step is read once more from ``sensordata`` after ``mj_forward``
(``read_now``).
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

ARM_ROOT = "panda0_link0"
_FOUND, _FORCE, _DIST = 1, 2, 8  # mjtConDataField bits: found, force, dist
_REDUCE_MINDIST, _REDUCE_MAXFORCE = 1, 2
_WIDTH = 5  # found (1) + force (3) + dist (1)
SENSORS = (("env_dist", False, _REDUCE_MINDIST), ("env_force", False, _REDUCE_MAXFORCE),
           ("self_dist", True, _REDUCE_MINDIST), ("self_force", True, _REDUCE_MAXFORCE))


def add_contact_sensors(spec: mujoco.MjSpec, nsample: int) -> None:
    """Add the four contact sensors, with ``nsample`` readings of history each."""
    sub, world = mujoco.mjtObj.mjOBJ_XBODY, mujoco.mjtObj.mjOBJ_BODY
    for name, self_pair, reduce in SENSORS:
        s = spec.add_sensor(name=f"contact_{name}", type=mujoco.mjtSensor.mjSENS_CONTACT,
                            objtype=sub, objname=ARM_ROOT,
                            reftype=sub if self_pair else world, refname=ARM_ROOT if self_pair else "world")
        s.intprm[0], s.intprm[1], s.intprm[2] = _FOUND | _FORCE | _DIST, reduce, 1
        s.nsample = nsample


@dataclass
class StepContacts:
    """What the arm touched during a run of physics steps."""

    depth_m: float  # deepest penetration (0 if none)
    force_n: float  # largest normal contact force
    steps: int  # physics steps that began in contact
    self_contact: bool  # one of those contacts joined two arm links


NO_CONTACT = StepContacts(0.0, 0.0, 0, False)


class ContactMonitor:
    """Reads the contact sensors' history of one ``MjData``."""

    def __init__(self, model: mujoco.MjModel, data: mujoco.MjData):
        ids = [model.sensor(f"contact_{name}").id for name, _, _ in SENSORS]
        n = {int(model.sensor_history[i, 0]) for i in ids}
        if len(n) != 1 or n == {0}:
            raise ValueError("contact sensors need the same nonzero nsample (add_contact_sensors)")
        self.nsample = n = n.pop()
        h = data.history
        adr = [int(model.sensor_historyadr[i]) for i in ids]
        self._cursor = [adr_i + 1 for adr_i in adr]
        self._now = [int(model.sensor_adr[i]) for i in ids]
        self._h = h
        # (4, n, 5) views of the readings; the buffers are fixed for the data's life
        self._v = [h[a + 2 + n: a + 2 + n + n * _WIDTH].reshape(n, _WIDTH) for a in adr]

    def read(self, data: mujoco.MjData, k: int) -> StepContacts:
        """The contacts of the last ``k`` physics steps (``k <= nsample``) of this data."""
        env_d, env_f, self_d, self_f = self._v
        if k < self.nsample:  # the ring buffer's newest k slots end at its cursor
            idx = [(int(self._h[c]) - np.arange(k)) % self.nsample for c in self._cursor]
            env_d, env_f, self_d, self_f = (v[i] for v, i in zip(self._v, idx))
        hit_env, hit_self = env_d[:, 0] > 0, self_d[:, 0] > 0
        if not (hit_env.any() or hit_self.any()):
            return NO_CONTACT
        depth = -min(float(env_d[:, 4].min()), float(self_d[:, 4].min()), 0.0)
        force = max(float(env_f[:, 1].max()), float(self_f[:, 1].max()), 0.0)
        return StepContacts(depth, force, int((hit_env | hit_self).sum()), bool(hit_self.any()))

    def read_now(self, data: mujoco.MjData) -> StepContacts:
        """The contacts of the current state, from ``data.sensordata`` after ``mj_forward``."""
        env_d, env_f, self_d, self_f = (data.sensordata[a:a + _WIDTH] for a in self._now)
        if env_d[0] <= 0 and self_d[0] <= 0:
            return NO_CONTACT
        depth = -min(float(env_d[4]), float(self_d[4]), 0.0)
        return StepContacts(depth, max(float(env_f[1]), float(self_f[1]), 0.0), 1, bool(self_d[0] > 0))


def first_contact_pair(model: mujoco.MjModel, data: mujoco.MjData, arm_geom: np.ndarray,
                       world_geom: np.ndarray) -> str | None:
    """The deepest arm contact in ``data.contact`` now, named by body (arm) or geom (world),
    e.g. ``"panda0_link5 vs obstacle3"``; None when there is none."""
    n = data.ncon
    if n == 0:
        return None
    g1, g2, dist = data.contact.geom1[:n], data.contact.geom2[:n], data.contact.dist[:n]
    a1, a2 = arm_geom[g1], arm_geom[g2]
    hit = (a1 & world_geom[g2]) | (a2 & world_geom[g1]) | (a1 & a2)
    if not hit.any():
        return None
    i = int(np.flatnonzero(hit)[np.argmin(dist[hit])])
    return pair_name(model, arm_geom, int(g1[i]), int(g2[i]))


def pair_name(model: mujoco.MjModel, arm_geom: np.ndarray, g1: int, g2: int) -> str:
    """A contact pair named by body (an arm geom) or geom (the world's), e.g. ``"panda0_link5 vs obstacle3"``."""

    def name(g: int) -> str:
        return model.body(model.geom_bodyid[g]).name if arm_geom[g] else (model.geom(g).name or f"geom{g}")

    return f"{name(g1)} vs {name(g2)}"
