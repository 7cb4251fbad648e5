"""How the hand closes on the object before the pushes: the three ``squeeze`` modes.

A ``Closing`` is the joint state the test starts from and a list of (joint targets, physics
steps) that the position servos then track in turn; the hold (``settle_s``) follows.

``fixed``   start at the grasp; one target: the grasp plus ``squeeze_rad`` (hinges) or
            ``squeeze_slide`` (slides) along each joint's closing direction.
``normal``  SceneDiffuser's ``_set_normal_force_pose``. The hand surface points p_i whose
            nearest of ``normal_object_points`` object surface samples lies within
            ``normal_contact_m`` get targets p_i + 0.2 n_i along their outward normals, and
            the loss L = sum_i ||p_i - target_i|| takes one Adam step of lr 0.5 on the finger
            joints (the wrist and the root stay). Adam's first step moves each parameter by
            lr * sign(dL/dq), so with dL/dq_j = -sum_i n_i . dp_i/dq_j every finger joint that
            moves a touching point turns ``normal_step_rad`` the way that pushes those points
            outward, into the object; the others keep their angle. Start at the grasp.
``scale``   DexGraspBench's pre-grasp -> grasp -> squeeze: start at the pre-grasp
            f + pregrasp_scale (q - f) (f: the hand's flat pose), then ``approach_waypoints``
            targets on the line to the grasp q, then as many to the squeeze
            f + squeeze_scale (q - f), each held for ``approach_s / approach_waypoints``.
Every target is clipped to the joint ranges.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np
from scipy.spatial import cKDTree

from harness.grasp.protocol import PushProtocol
from harness.sim.scene import GraspScene


@dataclass
class Closing:
    start: np.ndarray  # (J,) joint angles at t = 0
    targets: list[tuple[np.ndarray, int]]  # (J,) position targets and the physics steps each is held


def _clip(scene: GraspScene, q: np.ndarray) -> np.ndarray:
    return np.clip(q, scene.joint_range[:, 0], scene.joint_range[:, 1])


def _object_tree(scene: GraspScene, n: int) -> cKDTree:
    key = ("object_tree", n)
    if key not in scene.protocol_models:
        scene.protocol_models[key] = cKDTree(scene.obj.point_cloud(n, seed=0)[0])
    return scene.protocol_models[key]


def normal_step(scene: GraspScene, data: mujoco.MjData, protocol: PushProtocol) -> np.ndarray:
    """The joint targets of SceneDiffuser's normal-force step, ``data`` at the grasp pose."""
    m = scene.model
    q = data.qpos[scene.joint_qpos].copy()
    pts, nrm = scene.hand_points(data), scene.hand_normals(data)
    dist, _ = _object_tree(scene, protocol.normal_object_points).query(pts)
    touching = np.flatnonzero(dist < protocol.normal_contact_m)
    if len(touching) == 0:
        return q
    geoms = scene.hand_point_geoms()
    push = np.zeros(m.nv)  # sum_i n_i . dp_i/dq over the touching points
    jacp = np.zeros((3, m.nv))
    for i in touching:
        mujoco.mj_jac(m, data, jacp, None, pts[i], int(m.geom_bodyid[geoms[i]]))
        push += nrm[i] @ jacp
    g = push[scene.joint_dof]
    g[[k for k, n in enumerate(scene.hand.joint_names) if n.split(":")[-1].startswith("WR")]] = 0.0  # wrist fixed
    step = np.where(np.abs(g) > 1e-12, np.sign(g), 0.0) * protocol.normal_step_rad
    return _clip(scene, q + step)


def closing(scene: GraspScene, data: mujoco.MjData, grasp: np.ndarray, protocol: PushProtocol) -> Closing:
    """The closing of ``protocol`` for ``grasp``; ``data`` holds the grasp pose."""
    q = np.asarray(grasp[9:], float)
    if protocol.squeeze == "fixed":
        close = np.asarray(scene.hand.close_direction)
        amount = np.where(scene.joint_is_slide, protocol.squeeze_slide, protocol.squeeze_rad)
        return Closing(q, [(q + amount * close, 0)])
    if protocol.squeeze == "normal":
        return Closing(q, [(normal_step(scene, data, protocol), 0)])
    flat = np.asarray(scene.hand.flat_pose, float)
    pre = _clip(scene, flat + protocol.pregrasp_scale * (q - flat))
    squeeze = _clip(scene, flat + protocol.squeeze_scale * (q - flat))
    w = protocol.approach_waypoints
    hold = max(1, protocol.steps(protocol.approach_s / w))
    targets = [(a + (k / w) * (b - a), hold) for a, b in ((pre, q), (q, squeeze)) for k in range(1, w + 1)]
    return Closing(pre, targets)


def start_targets(plan: Closing, protocol: PushProtocol) -> np.ndarray:
    """The position targets a test starts with: the first closing target, or, when targets
    move at ``hand_max_speed``, the starting joints they move from."""
    return plan.start if protocol.hand_max_speed is not None else plan.targets[0][0]
