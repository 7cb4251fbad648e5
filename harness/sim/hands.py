"""Hand descriptions: what any MJCF hand must state to be tested by the harness.

A ``HandSpec`` names the joints in grasp-vector order, the mocap body that holds
the floating root, the body whose zero-pose frame *is* the grasp root, the palm
geometry the data engine aims with, and which way each joint closes. Limits and
actuators are read from the compiled model, never restated here.

Grasp vector layout (D = 9 + J):  [ t (3) | rot6d (6) | joints (J) ], the root
pose in the object frame followed by the joint angles in ``joint_names`` order.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from typing import Callable

import mujoco
import numpy as np

from harness.sim import assets
from harness.sim.franka import franka_spec

MOUNT = "hand_mount"


@dataclass(frozen=True)
class HandSpec:
    name: str
    joint_names: tuple[str, ...]
    root_body: str
    palm_body: str
    palm_point: tuple[float, float, float]
    """Centre of the grasping surface, in the palm body frame."""
    approach_axis: tuple[float, float, float]
    """Unit direction, in the palm frame, from the palm toward a grasped object."""
    close_direction: tuple[float, ...]
    """Per joint: +1 or -1 for the sign that closes the hand, 0 for spread joints."""
    coupled: tuple[tuple[str, str], ...]
    """(follower, leader) pairs: the follower has no actuator and moves with the leader."""
    open_pose: tuple[float, ...]
    closed_pose: tuple[float, ...]
    flat_pose: tuple[float, ...]
    """The flat, fully open hand: DexGraspBench-style pre-grasps scale the joints toward it."""
    builder: Callable[[], mujoco.MjSpec]
    fingers: tuple[tuple[str, ...], ...] = ()
    """Each finger's bodies from its base to its tip, DexGraspBench's finger grouping; the last
    body of each is its fingertip, and a hand's opposing finger (the thumb) comes last."""
    contact_bodies: tuple[str, ...] = ()
    """The palm and phalanx bodies that DexGraspBench's ``contact_num`` counts."""

    @property
    def tip_bodies(self) -> tuple[str, ...]:
        return tuple(f[-1] for f in self.fingers)

    @property
    def n_joints(self) -> int:
        return len(self.joint_names)

    @property
    def dim(self) -> int:
        return 9 + self.n_joints

    @cached_property
    def joint_limits(self) -> np.ndarray:
        """(n_joints, 2): each joint's [lower, upper] range in rad, in ``joint_names`` order, from the compiled MJCF."""
        m = self.build().compile()
        return np.array([m.joint(n).range for n in self.joint_names])

    def build(self) -> mujoco.MjSpec:
        """A fresh MjSpec with the hand hung from the mocap body ``hand_mount``."""
        spec = self.builder()
        assert spec.body(MOUNT).mocap, f"{self.name}: {MOUNT} must be a mocap body"
        return spec


_SHADOW_JOINTS = (
    "WRJ1 WRJ0 FFJ3 FFJ2 FFJ1 FFJ0 MFJ3 MFJ2 MFJ1 MFJ0 RFJ3 RFJ2 RFJ1 RFJ0 "
    "LFJ4 LFJ3 LFJ2 LFJ1 LFJ0 THJ4 THJ3 THJ2 THJ1 THJ0"
).split()


def _build_shadow() -> mujoco.MjSpec:
    spec = mujoco.MjSpec.from_file(str(assets.shadow_hand_xml()))
    spec.delete(spec.geom("floor0"))
    spec.delete(spec.body("floor0"))
    for g in ("robot0:V_forearm", "robot0:C_forearm"):
        spec.delete(spec.geom(g))
    mount = spec.body("robot0:hand mount")
    mount.name = MOUNT
    mount.mocap = True
    return spec


def _shadow_close_direction() -> tuple[float, ...]:
    thumb = {"THJ4": 1.0, "THJ3": 1.0, "THJ2": 1.0, "THJ1": 1.0, "THJ0": -1.0}
    flex = ("J2", "J1", "J0")
    return tuple(
        thumb[j] if j in thumb else float(j[:2] != "WR" and j[2:] in flex) for j in _SHADOW_JOINTS
    )


def _shadow_pose(finger: dict[str, float], thumb: tuple[float, ...]) -> tuple[float, ...]:
    q = dict.fromkeys(_SHADOW_JOINTS, 0.0)
    for f in ("FF", "MF", "RF", "LF"):
        for k, v in finger.items():
            q[f + k] = v
    for k, v in zip(("THJ4", "THJ3", "THJ2", "THJ1", "THJ0"), thumb):
        q[k] = v
    return tuple(q[j] for j in _SHADOW_JOINTS)


def _shadow_fingers() -> tuple[tuple[str, ...], ...]:
    links = {"ff": "knuckle proximal middle distal", "mf": "knuckle proximal middle distal",
             "rf": "knuckle proximal middle distal", "lf": "metacarpal knuckle proximal middle distal",
             "th": "base proximal hub middle distal"}
    return tuple(tuple(f"robot0:{f}{link}" for link in v.split()) for f, v in links.items())


_SHADOW_CONTACT_BODIES = ("robot0:palm",) + tuple(
    f"robot0:{f}{link}" for f in ("ff", "mf", "rf", "lf", "th") for link in ("proximal", "middle", "distal")
) + ("robot0:lfmetacarpal",)


SHADOW = HandSpec(
    name="shadow",
    joint_names=tuple("robot0:" + j for j in _SHADOW_JOINTS),
    root_body="robot0:wrist",
    palm_body="robot0:palm",
    palm_point=(0.011, -0.0111, 0.10),
    approach_axis=(0.0, -1.0, 0.0),
    close_direction=_shadow_close_direction(),
    coupled=tuple(("robot0:" + f + "J0", "robot0:" + f + "J1") for f in ("FF", "MF", "RF", "LF")),
    open_pose=_shadow_pose({"J2": 0.1, "J1": 0.1, "J0": 0.1}, (0.0, 1.2, 0.0, 0.0, 0.0)),
    closed_pose=_shadow_pose({"J2": 1.45, "J1": 1.45, "J0": 1.45}, (1.0, 1.15, 0.2, 0.45, -1.0)),
    flat_pose=(0.0,) * 24,
    builder=_build_shadow,
    fingers=_shadow_fingers(),
    contact_bodies=_SHADOW_CONTACT_BODIES,
)


def _build_panda_gripper() -> mujoco.MjSpec:
    src = franka_spec()
    link7 = src.body("panda0_link7")
    src.delete(src.actuator("panda0_joint7"))
    src.delete(src.joint("robot:panda0_joint7"))
    for g in list(link7.geoms):
        if g.meshname in ("link7_viz", "link7_col"):
            src.delete(g)
    link7.name = "gripper_flange"
    spec = mujoco.MjSpec()
    spec.modelname = "panda_gripper"
    spec.nuser_actuator = src.nuser_actuator
    spec.compiler.degree = False
    mount = spec.worldbody.add_body(name=MOUNT, mocap=True)
    mount.add_frame().attach_body(link7, "panda/", "")
    # The grasp root is the hand frame of the Franka description: 0.107 m past the
    # flange, yawed -45 degrees, with the fingers sliding along its y axis.
    root = spec.body("panda/gripper_flange").add_body(name="gripper_root", pos=[0, 0, 0.107],
                                                quat=[0.92388, 0, 0, -0.382683])
    root.add_site(name="grasp_center", pos=[0, 0, 0.1034])
    return spec


PANDA_GRIPPER = HandSpec(
    name="panda-gripper",
    joint_names=("panda/robot:panda0_finger_joint1", "panda/robot:panda0_finger_joint2"),
    root_body="gripper_root",
    palm_body="gripper_root",
    palm_point=(0.0, 0.0, 0.1034),
    approach_axis=(0.0, 0.0, 1.0),
    close_direction=(-1.0, -1.0),
    coupled=(),
    open_pose=(0.04, 0.04),
    closed_pose=(0.0, 0.0),
    flat_pose=(0.04, 0.04),
    builder=_build_panda_gripper,
    fingers=(("panda/panda0_leftfinger",), ("panda/panda0_rightfinger",)),
    contact_bodies=("panda/gripper_flange", "panda/panda0_leftfinger", "panda/panda0_rightfinger"),
)

HANDS: dict[str, HandSpec] = {h.name: h for h in (SHADOW, PANDA_GRIPPER)}


def get_hand(name: str) -> HandSpec:
    try:
        return HANDS[name]
    except KeyError:
        raise ValueError(f"unknown hand {name!r}; known hands: {', '.join(HANDS)}") from None
