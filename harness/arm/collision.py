"""MuJoCo collision queries for a static configuration of the arm.

A configuration is in collision when any contact with distance < ``tol`` joins an
arm geom to the table or an obstacle, or two arm geoms (self-collision; MuJoCo
already skips parent-child pairs). Finger slides are held open.
"""

from __future__ import annotations

import mujoco
import numpy as np

from harness.arm.scene import ArmModel
from harness.sim.franka import FINGERS_OPEN


class CollisionChecker:
    def __init__(self, arm: ArmModel, tol: float = 0.0, fingers: float = FINGERS_OPEN):
        self.arm, self.tol = arm, tol
        m = arm.model
        self.data = mujoco.MjData(m)
        self.data.qpos[:] = m.qpos0
        self.data.qpos[arm.finger_qpos] = fingers
        self.is_arm = np.zeros(m.ngeom, bool)
        self.is_arm[arm.arm_geoms] = True

    def _contacts(self, q7: np.ndarray) -> np.ndarray:
        d, m = self.data, self.arm.model
        d.qpos[self.arm.arm_qpos] = q7
        mujoco.mj_kinematics(m, d)
        mujoco.mj_collision(m, d)
        n = d.ncon
        if n == 0:
            return np.zeros(0, int)
        g1, g2, dist = d.contact.geom1[:n], d.contact.geom2[:n], d.contact.dist[:n]
        hit = (dist < self.tol) & (self.is_arm[g1] | self.is_arm[g2])
        return np.flatnonzero(hit)

    def is_valid(self, q7) -> bool:
        return len(self._contacts(np.asarray(q7, float))) == 0

    def first_collision(self, q7: np.ndarray) -> str | None:
        idx = self._contacts(q7)
        if len(idx) == 0:
            return None
        m, c = self.arm.model, self.data.contact
        i = idx[np.argmin(c.dist[idx])]
        name = lambda g: m.geom(g).name or m.body(m.geom_bodyid[g]).name  # noqa: E731
        return f"{name(c.geom1[i])} vs {name(c.geom2[i])} ({-c.dist[i] * 1000:.1f} mm)"
