"""MuJoCo collision queries for a static configuration of the arm, with a clearance.

A configuration is in collision when an arm geom comes within ``clearance_m`` of the
table or an obstacle, or when MuJoCo generates a contact between two arm geoms
(self-collision; MuJoCo already skips parent-child pairs). Planning and the IK goals use
the default clearance (``CLEARANCE_M``, 1 cm), so the arm, which lags its targets while
its servos track them, still clears the obstacles when it executes the plan; execution
itself counts every contact (``harness.arm.contacts``). Finger slides are held open.

The clearance is a margin on the world geoms of a private copy of the model: MuJoCo then
reports every arm-world pair closer than ``clearance_m`` as a contact with its distance.
"""

from __future__ import annotations

import copy

import mujoco
import numpy as np

from harness.arm.scene import ArmModel
from harness.sim.franka import FINGERS_OPEN

CLEARANCE_M = 0.01


class CollisionChecker:
    def __init__(self, arm: ArmModel, clearance_m: float = CLEARANCE_M, fingers: float = FINGERS_OPEN):
        if not clearance_m >= 0:
            raise ValueError(f"clearance_m must be >= 0, got {clearance_m}")
        self.arm, self.clearance_m = arm, clearance_m
        self.model = m = copy.copy(arm.model)
        m.geom_margin[arm.obstacle_geoms] = np.maximum(m.geom_margin[arm.obstacle_geoms], clearance_m)
        self.data = mujoco.MjData(m)
        self.data.qpos[:] = m.qpos0
        self.data.qpos[arm.finger_qpos] = fingers
        self.is_arm, self.is_world = arm.is_arm_geom, arm.is_world_geom

    def _contacts(self, q7: np.ndarray) -> np.ndarray:
        d, m = self.data, self.model
        d.qpos[self.arm.arm_qpos] = q7
        mujoco.mj_kinematics(m, d)
        mujoco.mj_collision(m, d)
        n = d.ncon
        if n == 0:
            return np.zeros(0, int)
        g1, g2, dist = d.contact.geom1[:n], d.contact.geom2[:n], d.contact.dist[:n]
        a1, a2 = self.is_arm[g1], self.is_arm[g2]
        world = (a1 & self.is_world[g2]) | (a2 & self.is_world[g1])
        hit = (world & (dist < self.clearance_m)) | (a1 & a2)
        return np.flatnonzero(hit)

    def is_valid(self, q7) -> bool:
        return len(self._contacts(np.asarray(q7, float))) == 0

    def first_collision(self, q7: np.ndarray) -> str | None:
        idx = self._contacts(q7)
        if len(idx) == 0:
            return None
        m, c = self.model, self.data.contact
        i = idx[np.argmin(c.dist[idx])]
        name = lambda g: m.geom(g).name or m.body(m.geom_bodyid[g]).name  # noqa: E731
        gap = f"{-c.dist[i] * 1000:.1f} mm deep" if c.dist[i] < 0 else f"{c.dist[i] * 1000:.1f} mm apart"
        return f"{name(c.geom1[i])} vs {name(c.geom2[i])} ({gap})"
