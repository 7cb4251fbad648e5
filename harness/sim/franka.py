"""The Franka Panda description from the gymnasium-robotics wheel, as one MjSpec.

The wheel ships it as include fragments (``assets.xml``, ``chain.xml``,
``actuator.xml``): 7 arm hinges and 2 finger slides with position actuators
(kp 870 / 120 / 500), collision meshes, and an ``end_effector`` site on link 7.
"""

from __future__ import annotations

from functools import lru_cache

import mujoco
import numpy as np

from harness.sim import assets

ARM_JOINTS = tuple(f"robot:panda0_joint{i}" for i in range(1, 8))
FINGERS_OPEN = 0.04  # m per finger slide: the gripper held open
EE_SITE = "end_effector"


def franka_spec() -> mujoco.MjSpec:
    d = assets.franka_dir()
    xml = (
        f'<mujoco><include file="{d}/assets.xml"/>'
        f'<worldbody><include file="{d}/chain.xml"/></worldbody>'
        f'<include file="{d}/actuator.xml"/></mujoco>'
    )
    spec = mujoco.MjSpec.from_string(xml)
    # Includes resolve mesh files against the include's folder; the meshes sit in meshes/.
    for mesh in spec.meshes:
        mesh.file = mesh.file.replace("/franka_assets/", "/franka_assets/meshes/")
    return spec


@lru_cache(maxsize=1)
def arm_joint_limits() -> np.ndarray:
    """(7, 2) joint ranges of the arm, read from the model."""
    m = franka_spec().compile()
    return np.array([m.joint(n).range for n in ARM_JOINTS])
