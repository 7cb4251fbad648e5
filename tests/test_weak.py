"""The weak kinds of a good grasp (harness.grasp.weak), each against its definition."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from harness.contract import load_grasp_file
from harness.grasp.weak import KINDS, _finger_distance, finger_joints, palm_frame, weaken
from harness.sim.hands import SHADOW, get_hand
from harness.sim.scene import scene_for
from harness.sim.transforms import rot6d_to_matrix


@pytest.fixture(scope="module")
def kinds(known_good, tmp_path_factory):
    out = tmp_path_factory.mktemp("weak")
    return load_grasp_file(known_good), {k: load_grasp_file(weaken(k, known_good, out / f"{k}.npz")) for k in KINDS}


def test_moved_backs_the_palm_off_1_to_3_cm_along_its_normal(kinds):
    good, weak = kinds
    for q, w, obj, s in zip(good.qpos, weak["moved"].qpos, good.objects, good.scales):
        scene, _ = scene_for(SHADOW, obj, s)
        n, c = palm_frame(scene, q)
        n2, c2 = palm_frame(scene, w)
        back = c - c2
        assert np.allclose(np.cross(back, n), 0, atol=1e-9) and 0.01 <= back @ n <= 0.03
        assert np.allclose(n2, n) and np.array_equal(w[9:], q[9:])
        com = scene.model.body_ipos[scene.object_body]  # the object lies in front of the palm: back is away
        assert (com - c) @ n > 0 and np.linalg.norm(com - c2) > np.linalg.norm(com - c)


def test_turned_rotates_the_hand_15_to_30_degrees_about_the_palm_normal(kinds):
    good, weak = kinds
    signs = set()
    for q, w, obj, s in zip(good.qpos, weak["turned"].qpos, good.objects, good.scales):
        scene, _ = scene_for(SHADOW, obj, s)
        n, c = palm_frame(scene, q)
        n2, c2 = palm_frame(scene, w)
        assert np.allclose(n2, n, atol=1e-9) and np.allclose(c2, c, atol=1e-9)  # the axis line stays
        R = rot6d_to_matrix(w[3:9]) @ rot6d_to_matrix(q[3:9]).T
        angle = np.degrees(np.arccos(np.clip((np.trace(R) - 1) / 2, -1, 1)))
        axis = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
        assert 15 <= angle <= 30 and abs(abs(axis @ n) - np.linalg.norm(axis)) < 1e-9
        signs.add(np.sign(axis @ n))
    assert len(good.qpos) < 3 or signs == {-1.0, 1.0}


def test_opened_turns_every_closing_joint_back_0_1_to_0_3_rad(kinds):
    good, weak = kinds
    close = np.asarray(get_hand("shadow").close_direction)
    lim = SHADOW.joint_limits
    for q, w in zip(good.qpos, weak["opened"].qpos):
        back = (q[9:] - w[9:]) * close
        assert np.array_equal(w[:9], q[:9]) and np.all(back[close == 0] == 0)
        clipped = (w[9:] <= lim[:, 0] + 1e-12) | (w[9:] >= lim[:, 1] - 1e-12)
        free = (close != 0) & ~clipped
        assert np.all((back[free] >= 0.1) & (back[free] <= 0.3)) and np.all(back[close != 0] >= 0)


def test_pinch_keeps_the_thumb_and_the_nearest_finger(kinds):
    good, weak = kinds
    hand = get_hand("shadow")
    for q, w, obj, s in zip(good.qpos, weak["pinch"].qpos, good.objects, good.scales):
        scene, _ = scene_for(SHADOW, obj, s)
        groups = finger_joints(scene)
        kept = [i for i, j in enumerate(groups) if np.array_equal(w[9 + j], q[9 + j])]
        assert len(groups) - 1 in kept  # the thumb (last)
        opened = [i for i in range(len(groups)) if i not in kept]
        assert len(kept) == 2 and all(np.all(w[9 + groups[i]] == 0) for i in opened)
        d = mujoco.MjData(scene.model)
        scene.set_grasp(d, q)
        dist = [_finger_distance(scene, d, hand.fingers[i]) for i in range(len(groups) - 1)]
        assert min(dist) in [dist[i] for i in kept if i < len(groups) - 1]


def test_weak_kinds_are_seeded(known_good, tmp_path):
    a = np.load(weaken("turned", known_good, tmp_path / "a.npz"))["qpos"]
    b = np.load(weaken("turned", known_good, tmp_path / "b.npz"))["qpos"]
    c = np.load(weaken("turned", known_good, tmp_path / "c.npz", seed=1))["qpos"]
    assert np.array_equal(a, b) and not np.array_equal(a, c)
    with pytest.raises(ValueError, match="unknown weak kind"):
        weaken("bent", known_good, tmp_path / "d.npz")


def test_a_gripper_opens_its_slides_by_millimetres_and_has_no_pinch(tmp_path):
    from tests.conftest import write_grasps

    hand = get_hand("panda-gripper")
    q = np.concatenate([[0, 0, 0.1], [1, 0, 0, 0, 1, 0], [0.02, 0.02]])
    src = write_grasps(tmp_path / "g.npz", [q, q], ["box_00", "box_00"], hand="panda-gripper")
    w = load_grasp_file(weaken("opened", src, tmp_path / "o.npz")).qpos
    back = np.array([q[9:] - r[9:] for r in w]) * np.asarray(hand.close_direction)
    assert np.all((back >= 0.005) & (back <= 0.015))
    with pytest.raises(ValueError, match="no pinch"):
        weaken("pinch", src, tmp_path / "p.npz")


def test_a_row_whose_object_cannot_load_stays_a_row_marked_invalid(known_good, tmp_path):
    gf = load_grasp_file(known_good)
    from tests.conftest import write_grasps

    src = write_grasps(tmp_path / "g.npz", [gf.qpos[0], gf.qpos[0]], [gf.objects[0], "no_such_object"])
    w = load_grasp_file(weaken("moved", src, tmp_path / "m.npz"))
    assert np.isfinite(w.qpos[0]).all() and np.isnan(w.qpos[1]).all()
    assert w.import_errors[0] == "" and "no_such_object" in w.import_errors[1]
