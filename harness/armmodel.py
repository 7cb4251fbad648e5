"""The public description of the Franka arm, for planners and other code outside the harness.

``arm_description()`` gives what a learned planner needs to know about the arm without
reaching into the simulator: the joint order and limits of the 7-D joint vector that
observations and actions use, the compiled MJCF of the arm alone (the same wheel model the
clutter scenes compose, its base ``panda0_link0`` at the world origin, which is the scenes'
frame), the finger slides' fixed opening, and the collision geoms of the moving links with
surface samples in each geom's frame (the samples a sphere model of the arm is fitted to).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import mujoco
import numpy as np

from harness.handmodel import CollisionGeom
from harness.sim.franka import ARM_JOINTS, EE_SITE, FINGERS_OPEN, franka_spec


@dataclass(frozen=True)
class ArmDescription:
    joint_names: tuple[str, ...]
    joint_limits: np.ndarray  # (7, 2), from the model
    model: mujoco.MjModel  # the arm alone, its base at the origin
    joint_ids: np.ndarray  # (7,) model joint ids in the joint vector's order
    fixed_qpos: dict[int, float]  # model joint id -> value held (the finger slides, open)
    base_body: int
    ee_site: int
    geoms: tuple[CollisionGeom, ...]  # collision geoms of the moving links

    @property
    def n_joints(self) -> int:
        return len(self.joint_names)


@lru_cache(maxsize=None)
def arm_description(n_points: int = 4000) -> ArmDescription:
    """The Franka Panda of the clutter benchmark; ``n_points`` surface samples in all, by area."""
    from harness.sim.scene import sample_collision_geoms

    m = franka_spec().compile()
    jids = np.array([m.joint(n).id for n in ARM_JOINTS])
    base = m.body("panda0_link0").id
    fixed = {j: FINGERS_OPEN for j in range(m.njnt) if j not in set(jids.tolist())}
    picked, pts, nrm = sample_collision_geoms(m, lambda g: m.geom_bodyid[g] != base, n_points, min_per_geom=4)
    geoms = [CollisionGeom(g, int(m.geom_bodyid[g]), p, n) for g, p, n in zip(picked, pts, nrm)]
    return ArmDescription(joint_names=ARM_JOINTS, joint_limits=m.jnt_range[jids].copy(), model=m, joint_ids=jids,
                          fixed_qpos=fixed, base_body=base, ee_site=m.site(EE_SITE).id, geoms=tuple(geoms))
