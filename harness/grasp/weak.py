"""Weak kinds of a good grasp: what a test should fail, each made from the grasp itself.

Each kind changes one thing of a grasp row q = (t, rot6d, joints), seeded per file:

``opened``  every closing joint opened by U(0.1, 0.3) rad, or a slide by U(5, 15) mm
            (clipped to the joint limits); the root stays.
``moved``   the root moved U(1, 3) cm away from the object along the palm normal n (the
            hand's ``approach_axis`` in the world at the grasp): t' = t - s n. The joints stay.
``turned``  the whole hand turned U(15, 30) degrees, of random sign, about the palm normal
            through the palm point c: R' = Rot(n, a) R, t' = c + Rot(n, a) (t - c).
``pinch``   a two-finger pinch kept from the full grasp: the thumb and the other finger
            nearest the object (the smallest geom distance at the grasp) keep their joints,
            the other fingers' joints go to the flat open hand. Hands of fewer than three
            fingers have no pinch.

A test that separates good from weak passes the grasp and fails its weak kinds; where it
passes one, what it forgives is that kind's change.
"""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np

from harness.contract import GraspFile, load_grasp_file
from harness.sim.hands import HandSpec, get_hand
from harness.sim.scene import GraspScene, root_to_palm
from harness.sim.transforms import axis_angle, make_T, matrix_to_rot6d, rot6d_to_matrix

KINDS = ("opened", "moved", "turned", "pinch")
OPENED_RAD = (0.1, 0.3)
OPENED_M = (0.005, 0.015)  # slides (a gripper's fingers)
MOVED_M = (0.01, 0.03)
TURNED_DEG = (15.0, 30.0)


def palm_frame(scene: GraspScene, grasp: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The palm normal (unit, toward the object) and the palm point, in the object frame."""
    T_root = make_T(rot6d_to_matrix(grasp[3:9]), grasp[:3])
    T_palm = T_root @ root_to_palm(scene, np.asarray(grasp[9:], float))
    n = T_palm[:3, :3] @ np.asarray(scene.hand.approach_axis, float)
    c = T_palm[:3, :3] @ np.asarray(scene.hand.palm_point, float) + T_palm[:3, 3]
    return n / np.linalg.norm(n), c


def opened(hand: HandSpec, grasp: np.ndarray, rng: np.random.Generator, is_slide: np.ndarray) -> np.ndarray:
    q = np.array(grasp, float)
    lim = hand.joint_limits
    u = rng.uniform(0.0, 1.0, hand.n_joints)
    lo, hi = np.where(is_slide, OPENED_M[0], OPENED_RAD[0]), np.where(is_slide, OPENED_M[1], OPENED_RAD[1])
    amount = lo + u * (hi - lo)
    q[9:] = np.clip(q[9:] - np.asarray(hand.close_direction) * amount, lim[:, 0], lim[:, 1])
    return q


def moved(scene: GraspScene, grasp: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    q = np.array(grasp, float)
    n, _ = palm_frame(scene, q)
    q[:3] -= rng.uniform(*MOVED_M) * n
    return q


def turned(scene: GraspScene, grasp: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    q = np.array(grasp, float)
    n, c = palm_frame(scene, q)
    angle = np.deg2rad(rng.uniform(*TURNED_DEG)) * rng.choice([-1.0, 1.0])
    R = axis_angle(n, angle)
    q[:3] = c + R @ (q[:3] - c)
    q[3:9] = matrix_to_rot6d(R @ rot6d_to_matrix(q[3:9]))
    return q


def finger_joints(scene: GraspScene) -> list[np.ndarray]:
    """For each of the hand's fingers, the indices of its joints in the grasp vector."""
    m = scene.model
    jids = [m.joint(n).id for n in scene.hand.joint_names]
    out = []
    for bodies in scene.hand.fingers:
        ids = {m.body(b).id for b in bodies}
        out.append(np.array([k for k, j in enumerate(jids) if m.jnt_bodyid[j] in ids], int))
    return out


def _finger_distance(scene: GraspScene, data: mujoco.MjData, bodies: tuple[str, ...]) -> float:
    m = scene.model
    ids = {m.body(b).id for b in bodies}
    geoms = [g for g in scene.hand_geoms if m.geom_bodyid[g] in ids]
    fromto = np.zeros(6)
    return min(mujoco.mj_geomDistance(m, data, int(g), int(o), 0.1, fromto)
               for g in geoms for o in scene.object_geoms)


def pinch(scene: GraspScene, grasp: np.ndarray) -> np.ndarray:
    hand = scene.hand
    if not has_pinch(hand):
        raise ValueError(f"hand {hand.name!r} has {len(hand.fingers)} fingers: no pinch to keep")
    thumb = len(hand.fingers) - 1
    data = mujoco.MjData(scene.model)
    scene.set_grasp(data, np.asarray(grasp, float))
    others = [i for i in range(len(hand.fingers)) if i != thumb]
    keep = min(others, key=lambda i: _finger_distance(scene, data, hand.fingers[i]))
    q = np.array(grasp, float)
    flat = np.asarray(hand.flat_pose, float)
    for i, joints in enumerate(finger_joints(scene)):
        if i not in (thumb, keep):
            q[9 + joints] = flat[joints]
    return q


def has_pinch(hand: HandSpec) -> bool:
    return len(hand.fingers) >= 3


def _slide_joints(hand: HandSpec) -> np.ndarray:
    m = hand.build().compile()
    return np.array([int(m.jnt_type[m.joint(n).id]) == int(mujoco.mjtJoint.mjJNT_SLIDE) for n in hand.joint_names])


def weaken(kind: str, src: str | Path, out: str | Path, seed: int = 0) -> Path:
    """Write ``kind`` of every row of the grasp file ``src`` to ``out``: the same arrays (objects,
    scales, import records) with the rows changed. A row whose object cannot be loaded gets NaN
    joints and an ``import_error``, so grasp-eval counts it invalid. The file is written whole
    or not at all."""
    from harness.sim.scene import scene_for

    if kind not in KINDS:
        raise ValueError(f"unknown weak kind {kind!r}; use one of {', '.join(KINDS)}")
    gf: GraspFile = load_grasp_file(src)
    hand = get_hand(gf.hand or "shadow")
    if kind == "pinch" and not has_pinch(hand):
        raise ValueError(f"hand {hand.name!r} has {len(hand.fingers)} fingers: no pinch to keep")
    rng = np.random.default_rng([seed, KINDS.index(kind)])
    slides = _slide_joints(hand)
    errors = list(gf.import_errors or [""] * len(gf.qpos))
    rows = []
    for i, (q, obj, scale) in enumerate(zip(gf.qpos, gf.objects, gf.scales)):
        if kind == "opened":
            rows.append(opened(hand, q, rng, slides))
            continue
        try:
            scene, _ = scene_for(hand, obj, scale)
        except (ValueError, OSError) as e:
            rows.append(np.full_like(np.asarray(q, float), np.nan))
            errors[i] = errors[i] or f"weak {kind}: object {obj!r}: {e}"
            continue
        rows.append(moved(scene, q, rng) if kind == "moved" else turned(scene, q, rng) if kind == "turned"
                    else pinch(scene, q))
    with np.load(src, allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    arrays.update(qpos=np.asarray(rows, float), hand=np.asarray(hand.name))
    if any(errors):
        arrays["import_error"] = np.asarray(errors)
    out = Path(out)
    tmp = out.with_name(out.name + ".tmp.npz")
    np.savez(tmp, **arrays)
    tmp.replace(out)
    return out
