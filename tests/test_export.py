"""Exported scenes open on their own and hold the evaluator's state; with the protocol's
physics applied, the push test on them gives the evaluator's verdict."""

import shutil

import mujoco
import numpy as np
import pytest

from harness.cli import main
from harness.contract import load_grasp_file
from harness.grasp.protocol import get_protocol
from harness.grasp.push_test import push_test
from harness.grasp.squeeze import closing, start_targets
from harness.sim.hands import SHADOW, get_hand
from harness.sim.objects import resolve_object
from harness.sim.scene import scene_for, scene_from_model


def _poses(m, d):
    return {m.body(b).name: (d.xpos[b].copy(), d.xquat[b].copy()) for b in range(m.nbody)}


def _load_moved(folder, tmp_path):
    moved = tmp_path / "moved"
    shutil.move(str(folder), moved)  # self-contained: it loads from anywhere
    return mujoco.MjModel.from_xml_path(str(moved / "scene.xml"))


@pytest.mark.parametrize("protocol", ["strict", "scenediffuser"])
def test_an_exported_grasp_has_the_evaluators_state_and_verdict(known_good, tmp_path, protocol):
    p = get_protocol(protocol)
    assert main(["export-scene", "--grasps", str(known_good), "--row", "1", "--protocol", protocol,
                 "--out", str(tmp_path / "g")]) == 0
    m2 = _load_moved(tmp_path / "g", tmp_path)
    d2 = mujoco.MjData(m2)
    mujoco.mj_resetDataKeyframe(m2, d2, m2.key("grasp").id)
    mujoco.mj_forward(m2, d2)
    gf = load_grasp_file(known_good)
    q, obj = gf.qpos[1], gf.objects[1]
    scene, d = scene_for(SHADOW, obj)
    scene.set_grasp(d, q)
    plan = closing(scene, d, q, p)
    scene.set_grasp(d, q, joints=plan.start, targets=start_targets(plan, p))
    ours, theirs = _poses(scene.model, d), _poses(m2, d2)
    assert set(ours) == set(theirs)
    for name, (pos, quat) in ours.items():
        assert np.abs(theirs[name][0] - pos).max() < 1e-6, name
        # MJCF holds about 7 significant digits: orientations agree to 1e-5
        assert min(np.abs(theirs[name][1] - quat).max(), np.abs(theirs[name][1] + quat).max()) < 1e-5, name
    assert np.allclose(d2.ctrl, d.ctrl, atol=1e-9)
    # the targets the test starts with, in closed form: strict squeezes each closing joint by
    # 0.05 rad at once; scenediffuser's targets start at the grasp and move at 0.8 rad/s
    hand = get_hand("shadow")
    act = scene.act_joint
    squeeze = 0.05 * np.asarray(hand.close_direction) if protocol == "strict" else np.zeros(24)
    expected = np.clip((q[9:] + squeeze)[act], scene.ctrl_range[:, 0], scene.ctrl_range[:, 1])
    assert np.allclose(d2.ctrl, expected, atol=1e-9)
    exported = scene_from_model(get_hand("shadow"), resolve_object(obj), m2)
    a, b = push_test(scene, q, p), push_test(exported, q, p)
    assert a["status"] == b["status"]
    # MJCF keeps 7 digits; scenediffuser's rigid contacts turn a 1e-7 m change of the root into
    # up to about 1 mm of displacement (docs/scenes.md: export-scene), strict's soft ones into 1e-3 mm
    tol_mm = 1e-3 if protocol == "strict" else 5.0
    assert a["displacement_mm"] == pytest.approx(b["displacement_mm"], abs=tol_mm)


def test_an_exported_clutter_problem_has_the_executors_start_and_goal(tmp_path):
    from harness.arm.dataset import load_problems, load_scene, make_dataset
    from harness.arm.execute import Executor
    from harness.arm.scene import ArmModel

    ds = tmp_path / "ds"
    make_dataset(ds, n_scenes=1, n_test=0, trajectories_per_scene=2, workers=1, progress=False)
    assert main(["export-scene", "--scenes", str(ds), "--scene", "0", "--problem", "1", "--out", str(tmp_path / "c")]) == 0
    m2 = _load_moved(tmp_path / "c", tmp_path)
    scene, _ = load_scene(ds, 0)
    problem = load_problems(ds, 0)[1]
    ex = Executor(ArmModel.build(scene))
    for key, q in (("start", problem.q_start), ("goal", problem.q_goal)):
        ex.reset(q)
        d2 = mujoco.MjData(m2)
        mujoco.mj_resetDataKeyframe(m2, d2, m2.key(key).id)
        mujoco.mj_forward(m2, d2)
        ours, theirs = _poses(ex.arm.model, ex.data), _poses(m2, d2)
        for name, (pos, _) in ours.items():
            assert np.abs(theirs[name][0] - pos).max() < 1e-6, (key, name)
    site = m2.site("goal").id
    assert np.allclose(d2.site_xpos[site], problem.goal_pose[:3], atol=1e-6)
    assert np.linalg.norm(d2.site_xpos[m2.site("end_effector").id] - problem.goal_pose[:3]) < 2e-3  # IK within 1 mm
