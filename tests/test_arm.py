import json
import shutil

import mujoco
import numpy as np
import pytest

from harness.api import DatasetError
from harness.arm.collision import CollisionChecker
from harness.arm.dataset import load_problems, load_trajectories, make_dataset, scene_dir
from harness.arm.evaluate import evaluate_planner
from harness.arm.execute import Episode, ExecConfig, Executor
from harness.arm.expert import Expert, ExpertConfig, path_is_valid
from harness.arm.ik import HOME, GoalIK, IKConfig, pose_error
from harness.arm.planners import L2Planner
from harness.arm.problems import Problem
from harness.arm.scene import ArmModel, ClutterScene, Obstacle, make_scene
from harness.cli import main


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    root = tmp_path_factory.mktemp("clutter") / "ds"
    report = make_dataset(root, n_scenes=3, n_test=1, trajectories_per_scene=3, workers=1, progress=False)
    assert report["n_trajectories"] == 9
    return root


def _fk(arm, q):
    d = mujoco.MjData(arm.model)
    d.qpos[arm.arm_qpos] = q
    mujoco.mj_kinematics(arm.model, d)
    quat = np.empty(4)
    mujoco.mju_mat2Quat(quat, d.site_xmat[arm.ee_site])
    return np.concatenate([d.site_xpos[arm.ee_site], quat])


def _problem(arm, q0, q1):
    return Problem(arm.scene.scene_id, 0, _fk(arm, q0), _fk(arm, q1), np.asarray(q0), np.asarray(q1))


def _run(arm, problem, planner):
    return Executor(arm).run(Episode(arm.scene, problem, np.zeros((8, 3))), planner)


def test_straight_line_in_empty_scene_succeeds():
    arm = ArmModel.build(ClutterScene(900, 0, ()))
    goal = HOME + np.array([0.8, 0.3, -0.3, 0.4, 0.2, -0.3, 0.5])
    row = _run(arm, _problem(arm, HOME, goal), L2Planner(max_step=0.1))
    assert row["status"] == "reached" and not row["collision"]
    assert row["final_joint_error_rad"] < 0.2 and row["steps"] < 300


def _ik_pose(ik, arm, pos):
    quat = _fk(arm, HOME)[3:]
    r = ik.solve(np.asarray(pos), quat, np.random.default_rng(0))
    assert r.reason is None, r.reason
    return r.q


def test_plan_through_a_box_is_flagged_as_collision():
    free = ArmModel.build(ClutterScene(901, 0, ()))
    ik = GoalIK(free)
    q0, q1 = _ik_pose(ik, free, [0.5, -0.3, 0.2]), _ik_pose(ik, free, [0.5, 0.3, 0.2])
    wall = ClutterScene(902, 0, (Obstacle("box", (0.15, 0.03, 0.2), (0.5, 0.0, 0.2), 0.0),))
    arm = ArmModel.build(wall)
    row = _run(arm, _problem(arm, q0, q1), L2Planner(max_step=0.1))
    assert row["collision"] and row["max_penetration_mm"] > 1.0 and "obstacle0" in row["first_contact"]


class _Hold:
    """Commands one joint target for the whole episode."""

    def __init__(self, target):
        self.target, self.sent = np.asarray(target, float), 0

    def reset(self, episode):
        pass

    def act(self, obs):
        self.sent += 1
        return self.target.copy()


def _reference_contacts(arm, q0, targets, physics_steps=20):
    """The same execution stepped one physics step at a time, contacts read from MuJoCo's
    contact list and mj_contactForce (not the contact sensors the executor reads)."""
    m, d = arm.model, mujoco.MjData(arm.model)
    d.qpos[arm.arm_qpos], d.ctrl[arm.arm_act] = q0, q0
    d.qpos[arm.finger_qpos], d.ctrl[arm.finger_act] = 0.04, 0.04
    mujoco.mj_forward(m, d)
    is_arm, is_world = arm.is_arm_geom, arm.is_world_geom
    steps, depth, force, self_hit, f6 = 0, 0.0, 0.0, False, np.zeros(6)
    for t in targets:
        d.ctrl[arm.arm_act] = t
        for _ in range(physics_steps):
            mujoco.mj_step(m, d)
            hit = False
            for i in range(d.ncon):
                c = d.contact[i]
                a1, a2 = is_arm[c.geom1], is_arm[c.geom2]
                if (a1 and is_world[c.geom2]) or (a2 and is_world[c.geom1]) or (a1 and a2):
                    hit = True
                    self_hit |= bool(a1 and a2)
                    depth = max(depth, -c.dist)
                    mujoco.mj_contactForce(m, d, i, f6)
                    force = max(force, f6[0])
            steps += hit
    mujoco.mj_forward(m, d)  # the state the episode ends in
    for i in range(d.ncon):
        c = d.contact[i]
        a1, a2 = is_arm[c.geom1], is_arm[c.geom2]
        if (a1 and is_world[c.geom2]) or (a2 and is_world[c.geom1]) or (a1 and a2):
            steps += 1
            break
    return steps, depth, force, self_hit


def _hold_episode(arm, q0, target, max_steps=40):
    planner = _Hold(target)
    row = Executor(arm, ExecConfig(max_steps=max_steps)).run(
        Episode(arm.scene, Problem(arm.scene.scene_id, 0, np.zeros(7), np.zeros(7), q0, q0 + 5.0),
                np.zeros((8, 3))), planner)
    return row, [target] * planner.sent


@pytest.mark.parametrize("samples", [20, 7])  # 7: planning steps read from part of the sensor history
def test_a_shallow_hard_contact_is_a_collision_at_every_physics_step(samples):
    """Link 6 pressed against a wall by the base servo: about 0.5 mm deep at about 20 N,
    which the old check (deeper than 1 mm, every 5 steps) called no collision."""
    wall = Obstacle("box", (0.3, 0.02, 0.4), (0.2, -0.25, 0.4), 0.0)
    arm = ArmModel.build(ClutterScene(905, 0, (wall,)), contact_samples=samples)
    touch = np.array([HOME[0] - 0.655, *HOME[1:]])  # the base yaw at which link 6 meets the wall
    assert not CollisionChecker(arm).is_valid(touch)
    row, targets = _hold_episode(arm, touch + [0.05, 0, 0, 0, 0, 0, 0], touch - [0.02, 0, 0, 0, 0, 0, 0])
    assert row["collision"] and not row["self_collision"]
    assert 0.0 < row["max_penetration_mm"] < 1.0 and row["max_contact_force_n"] > 10.0
    assert row["first_contact"] == "obstacle0 vs panda0_link6"
    steps, depth, force, self_hit = _reference_contacts(arm, touch + [0.05, 0, 0, 0, 0, 0, 0], targets)
    assert row["contact_steps"] == steps > 500
    assert row["max_penetration_mm"] == pytest.approx(depth * 1000, abs=1e-4)
    assert row["max_contact_force_n"] == pytest.approx(force, abs=1e-3)


def test_planning_clearance_matches_the_geometric_distance():
    """The checker's verdict against mj_geomDistance, an independent distance query."""
    wall = Obstacle("box", (0.3, 0.02, 0.4), (0.2, -0.25, 0.4), 0.0)
    arm = ArmModel.build(ClutterScene(905, 0, (wall,)))
    m, d = arm.model, mujoco.MjData(arm.model)
    tight, free = CollisionChecker(arm, clearance_m=0.01), CollisionChecker(arm, clearance_m=0.0)
    wall_geom = arm.obstacle_geoms[1]
    checked = 0
    for yaw in np.linspace(-0.70, -0.55, 31):
        q = np.array([HOME[0] + yaw, *HOME[1:]])
        d.qpos[arm.arm_qpos], d.qpos[arm.finger_qpos] = q, 0.04
        mujoco.mj_kinematics(m, d)
        dist = min(mujoco.mj_geomDistance(m, d, int(g), int(wall_geom), 0.1, None) for g in arm.arm_geoms)
        if abs(dist - 0.01) > 1e-4 and abs(dist) > 1e-4:
            assert tight.is_valid(q) == (dist > 0.01), (yaw, dist)
            assert free.is_valid(q) == (dist > 0.0), (yaw, dist)
            checked += 1
    assert checked > 20


def test_self_collision_is_counted():
    arm = ArmModel.build(ClutterScene(906, 0, ()))
    folded = np.array([0.0, -0.785, 0.0, -3.0, 0.0, -0.25, 0.785])  # the fingers fold onto link 1
    row, targets = _hold_episode(arm, HOME, folded, max_steps=30)
    assert row["collision"] and row["self_collision"]
    assert "panda0_link1" in row["first_contact"] and "finger" in row["first_contact"]
    steps, depth, force, self_hit = _reference_contacts(arm, HOME, targets)
    assert self_hit and row["contact_steps"] == steps > 0
    assert row["max_penetration_mm"] == pytest.approx(depth * 1000, abs=1e-4)
    assert row["max_contact_force_n"] == pytest.approx(force, abs=1e-3)


def test_ik_meets_tolerance_and_reports_failures():
    arm = ArmModel.build(make_scene(3))
    ik = GoalIK(arm)
    cfg = IKConfig()
    from harness.arm.problems import PoseSampler

    rng = np.random.default_rng(1)
    sampler = PoseSampler(arm)
    solved = 0
    for _ in range(4):
        pose = sampler.sample(rng)
        r = ik.solve(pose[:3], pose[3:], rng)
        if r.reason is None:
            solved += 1
            d = mujoco.MjData(arm.model)
            d.qpos[arm.arm_qpos] = r.q
            mujoco.mj_kinematics(arm.model, d)
            pos_err, rot_err = pose_error(d, arm.ee_site, pose[:3], pose[3:])
            assert pos_err < cfg.pos_tol and rot_err < cfg.rot_tol_deg
            assert CollisionChecker(arm).is_valid(r.q)
            assert ((r.q >= arm.limits[:, 0]) & (r.q <= arm.limits[:, 1])).all()
    assert solved >= 2
    quat = _fk(arm, HOME)[3:]
    far = ik.solve(np.array([2.0, 0.0, 0.5]), quat, rng)
    assert far.q is None and "no convergence" in far.reason
    o = arm.scene.obstacles[0]
    inside = ik.solve(np.array([o.pos[0], o.pos[1], o.pos[2] * 0.5]), quat, rng)
    assert inside.q is None and inside.reason


def test_expert_paths_pass_the_collision_check_at_their_resolution(dataset):
    step = ExpertConfig().check_step
    for sid in range(3):
        scene = make_scene(sid)
        checker = CollisionChecker(ArmModel.build(scene))
        paths, problems = load_trajectories(dataset, sid), load_problems(dataset, sid)
        assert len(paths) == len(problems) == 3
        for path, p in zip(paths, problems):
            assert np.allclose(path[0], p.q_start, atol=1e-6) and np.allclose(path[-1], p.q_goal, atol=1e-6)
            assert path_is_valid(checker, path, step)
            assert np.linalg.norm(np.diff(path, axis=0), axis=1).max() <= ExpertConfig().waypoint_step + 1e-6


def test_expert_reports_a_start_in_collision():
    arm = ArmModel.build(ClutterScene(904, 0, (Obstacle("box", (0.1, 0.1, 0.1), (0.5, 0.0, 0.1), 0.0),)))
    expert = Expert(CollisionChecker(arm))
    free = ArmModel.build(ClutterScene(903, 0, ()))
    q_bad = _ik_pose(GoalIK(free), free, [0.5, 0.0, 0.15])
    path, why = expert.plan(q_bad, HOME)
    assert path is None and "start in collision" in why


def test_generator_is_deterministic(dataset, tmp_path):
    again = tmp_path / "again"
    make_dataset(again, n_scenes=3, n_test=1, trajectories_per_scene=3, workers=2, progress=False)
    files = lambda root: sorted(p.relative_to(root) for p in root.rglob("*") if p.is_file())  # noqa: E731
    assert files(dataset) == files(again)
    for f in files(dataset):
        assert (dataset / f).read_bytes() == (again / f).read_bytes(), f
    assert make_scene(7, seed=1) == make_scene(7, seed=1) and make_scene(7, seed=1) != make_scene(7, seed=2)


def test_replay_of_expert_trajectories_succeeds(dataset, tmp_path):
    s = evaluate_planner("replay", dataset, "all", tmp_path / "replay", progress=False)
    assert s["n_problems"] == 9 and s["success_rate"] == 1.0 and s["collision_rate"] == 0.0
    rows = [json.loads(x) for x in (tmp_path / "replay" / "plans.jsonl").read_text().splitlines()]
    assert [r["index"] for r in rows] == sorted(r["index"] for r in rows)


def test_plan_eval_on_chosen_scenes_only(dataset, tmp_path):
    from harness.arm.dataset import scene_ids

    ids = scene_ids(dataset, "all")
    s = evaluate_planner("l2", dataset, "all", tmp_path / "some", progress=False, only_scenes=ids[1:])
    rows = [json.loads(x) for x in (tmp_path / "some" / "plans.jsonl").read_text().splitlines()]
    assert s["n_problems"] == 6 and {r["scene_id"] for r in rows} == set(ids[1:])
    with pytest.raises(DatasetError, match=r"only_scenes \[99\]: use scenes of split 'all'"):
        evaluate_planner("l2", dataset, "all", tmp_path / "bad", progress=False, only_scenes=[99])


def test_plan_eval_resumes_after_a_torn_row(dataset, tmp_path):
    full = evaluate_planner("l2", dataset, "all", tmp_path / "a", progress=False)
    p = tmp_path / "a" / "plans.jsonl"
    lines = p.read_text().splitlines(keepends=True)
    p.write_text("".join(lines[:4]) + lines[4][:10])  # a kill mid-write
    again = evaluate_planner("l2", dataset, "all", tmp_path / "a", progress=False)
    strip = lambda s: {k: v for k, v in s.items() if k != "planning_time_ms_per_step"}  # noqa: E731
    full_rows = [json.loads(x) for x in lines]
    again_rows = [json.loads(x) for x in p.read_text().splitlines()]
    key = lambda r: {k: v for k, v in r.items() if k != "planning_time_ms_per_step"}  # noqa: E731
    assert [key(r) for r in again_rows] == [key(r) for r in full_rows]
    assert strip(again) == strip(full)
    evaluate_planner("l2", dataset, "all", tmp_path / "two", workers=2, progress=False)  # scene chunks
    two_rows = [json.loads(x) for x in (tmp_path / "two" / "plans.jsonl").read_text().splitlines()]
    assert [key(r) for r in two_rows] == [key(r) for r in full_rows]


class NaNPlanner(L2Planner):
    def act(self, obs):
        return np.full(7, np.nan)


class WideplannerPlanner(L2Planner):
    def act(self, obs):
        return np.zeros(9)


class OutOfLimitsPlanner(L2Planner):
    def act(self, obs):
        q = obs["q"].copy()
        q[3] = 0.5  # joint 4 range is [-3.07, -0.4]
        return q


@pytest.mark.parametrize("planner,words", [
    ("test_arm:NaNPlanner", "non-finite"),
    ("test_arm:WideplannerPlanner", "shape (9,)"),
    ("test_arm:OutOfLimitsPlanner", "joint 4"),
])
def test_bad_planner_output_is_invalid_and_the_run_goes_on(dataset, tmp_path, planner, words):
    s = evaluate_planner(planner, dataset, "test", tmp_path / "bad", progress=False)
    rows = [json.loads(x) for x in (tmp_path / "bad" / "plans.jsonl").read_text().splitlines()]
    assert s["n_problems"] == 3 and s["n_invalid"] == 3 and s["success_rate"] == 0.0
    assert all(r["status"] == "invalid" and words in r["error"] for r in rows)


class RaisingPlanner(L2Planner):
    def act(self, obs):
        if obs["step"] == 2:
            raise RuntimeError("my network fell over")
        return super().act(obs)


def test_a_planner_that_raises_gets_an_invalid_row_with_its_metrics(dataset, tmp_path):
    s = evaluate_planner("test_arm:RaisingPlanner", dataset, "test", tmp_path / "raise", progress=False)
    rows = [json.loads(x) for x in (tmp_path / "raise" / "plans.jsonl").read_text().splitlines()]
    assert s["n_invalid"] == 3
    for r in rows:
        assert r["status"] == "invalid" and "planner.act raised RuntimeError: my network fell over" in r["error"]
        assert r["steps_run"] == 2 and r["path_length_rad"] > 0 and r["collision"] is False


def _rows_without_timing(path):
    rows = [json.loads(x) for x in path.read_text().splitlines()]
    return [{k: v for k, v in r.items() if k != "planning_time_ms_per_step"} for r in rows]


def test_ompl_planner_rows_repeat_with_any_worker_count_and_after_a_resume(dataset, tmp_path):
    import subprocess
    import sys

    cmd = [sys.executable, "-m", "harness.cli", "plan-eval", "--planner", "ompl", "--scenes", str(dataset),
           "--split", "all", "--quiet"]
    one = subprocess.run(cmd + ["--out", str(tmp_path / "one"), "--workers", "1"], capture_output=True, text=True)
    assert one.returncode == 0, one.stderr
    assert "nanobind" not in one.stderr and "leak" not in one.stderr  # OMPL objects are freed before exit
    evaluate_planner("ompl", dataset, "all", tmp_path / "two", workers=2, progress=False)
    assert _rows_without_timing(tmp_path / "two" / "plans.jsonl") == _rows_without_timing(tmp_path / "one" / "plans.jsonl")
    p = tmp_path / "two" / "plans.jsonl"
    lines = p.read_text().splitlines(keepends=True)
    p.write_text("".join(lines[:4]))  # killed after 4 rows: scene 1 is half done
    evaluate_planner("ompl", dataset, "all", tmp_path / "two", workers=2, progress=False)
    assert _rows_without_timing(p) == _rows_without_timing(tmp_path / "one" / "plans.jsonl")


def test_one_process_scoring_two_datasets_keeps_them_apart(dataset, tmp_path):
    from harness.arm import evaluate
    from harness.arm.execute import ExecConfig

    other = tmp_path / "other"
    make_dataset(other, n_scenes=2, n_test=1, seed=5, trajectories_per_scene=2, workers=1, progress=False)
    cfg = ExecConfig().to_dict()
    strip = lambda r: {k: v for k, v in r.items() if k != "planning_time_ms_per_step"}  # noqa: E731
    evaluate._WORKER.clear()
    l2 = ("l2", "{}")  # the planner's name and options, as plan-eval hands them to workers
    alone = strip(evaluate._episode_task((str(other), 0, 1, l2, cfg)))
    evaluate._episode_task((str(dataset), 0, 1, l2, cfg))  # same scene id, another dataset
    assert strip(evaluate._episode_task((str(other), 0, 1, l2, cfg))) == alone
    short = ExecConfig(max_steps=3).to_dict()
    assert evaluate._episode_task((str(other), 0, 1, l2, short))["steps_run"] <= 3


def test_missing_or_corrupt_scene_directory_exits_2(dataset, tmp_path, capsys):
    assert main(["plan-eval", "--planner", "l2", "--scenes", str(tmp_path / "nope"), "--out", str(tmp_path / "o"),
                 "--quiet"]) == 2
    assert "does not exist" in capsys.readouterr().err
    broken = tmp_path / "broken"
    shutil.copytree(dataset, broken)
    test_id = json.loads((broken / "split.json").read_text())["test"][0]
    (scene_dir(broken, test_id) / "scene.json").write_text("{not json")
    assert main(["plan-eval", "--planner", "l2", "--scenes", str(broken), "--out", str(tmp_path / "o2"),
                 "--quiet"]) == 2
    assert "missing or corrupt" in capsys.readouterr().err

    def corrupt(name, edit, words):
        d = tmp_path / name
        shutil.copytree(dataset, d)
        edit(d)
        assert main(["plan-eval", "--planner", "l2", "--scenes", str(d), "--split", "all",
                     "--out", str(tmp_path / f"out_{name}"), "--quiet"]) == 2
        assert words in capsys.readouterr().err

    def edit_json(path, change):
        d = json.loads(path.read_text())
        change(d)
        path.write_text(json.dumps(d))

    corrupt("cone", lambda d: edit_json(scene_dir(d, 0) / "scene.json",
                                        lambda j: j["obstacles"][0].update(kind="cone")), "obstacle kind 'cone'")
    corrupt("size", lambda d: edit_json(scene_dir(d, 0) / "scene.json",
                                        lambda j: j["obstacles"][0].update(size=["a"])), "must be numbers")
    corrupt("meta", lambda d: edit_json(d / "dataset.json", lambda j: j.pop("n_scenes")), "'n_scenes'")
    corrupt("old", lambda d: edit_json(d / "dataset.json", lambda j: j.update(version=1)), "make it again")
    corrupt("q", lambda d: edit_json(scene_dir(d, 1) / "problems.json",
                                     lambda j: j["problems"][0].update(q_start=[0.0] * 6)), "q_start must be 7")


def test_clutter_make_takes_a_fifth_of_the_scenes_for_test_by_default(tmp_path, capsys):
    out = tmp_path / "small"
    assert main(["clutter-make", "--n-scenes", "3", "--trajectories-per-scene", "1", "--out", str(out), "--quiet"]) == 0
    split = json.loads((out / "split.json").read_text())
    assert len(split["test"]) == 1 and len(split["train"]) == 2  # round(3 / 5) = 1
    capsys.readouterr()
    assert main(["clutter-make", "--n-scenes", "3", "--n-test", "3", "--out", str(tmp_path / "bad"), "--quiet"]) == 2
    assert "--n-test 3 must be in [0, n_scenes=3)" in capsys.readouterr().err
