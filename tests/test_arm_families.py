"""Problem families among the obstacles: determinism, what they ask of a planner, bad input."""

import json

import mink
import mujoco
import numpy as np
import pytest

from harness.arm.collision import CollisionChecker
from harness.arm.expert import Expert, path_is_valid, seed_process
from harness.arm.ik import GoalIK
from harness.arm.problems import FAMILIES, ProblemConfig, down_quat, make_problems, parse_mix
from harness.arm.scene import ArmModel, make_scene
from harness.cli import main

LOW = ("beside", "between", "across")


def _problems(sid: int, family: str, n: int = 3):
    arm = ArmModel.build(make_scene(sid))
    return arm, *make_problems(arm, n, np.random.default_rng([0, sid, 1]), ik=GoalIK(arm),
                               config=ProblemConfig(mix=((family, 1.0),)))


@pytest.mark.parametrize("family", [pytest.param(f, marks=pytest.mark.slow) if f == "across" else f for f in LOW])
def test_a_family_repeats_with_its_seed(family):  # across: 38 s of IK retries; its solutions are tested below
    a = _problems(2, family)[1]
    b = _problems(2, family)[1]
    assert a and [p.to_dict() for p in a] == [p.to_dict() for p in b]
    assert all(p.family == family for p in a)


def test_low_poses_sit_low_beside_the_obstacles_and_point_down():
    cfg = ProblemConfig()
    for sid, family in ((1, "beside"), (2, "between")):
        arm, problems, _ = _problems(sid, family)
        assert len(problems) == 3, family
        centres = np.array([o.pos[:2] for o in arm.scene.obstacles])
        radii = np.array([o.footprint for o in arm.scene.obstacles])
        for p in problems:
            for pose in (p.start_pose, p.goal_pose):
                assert cfg.low_z[0] <= pose[2] <= cfg.low_z[1]
                gap = np.hypot(*(centres - pose[:2]).T) - radii
                assert gap.min() > 0 and gap.min() <= max(cfg.side_gap[1], cfg.gap_width[1])
                R = np.empty(9)
                mujoco.mju_quat2Mat(R, pose[3:])
                assert -R[8] >= np.cos(np.radians(cfg.low_tilt_deg)) - 1e-9  # the site's z axis points down
            assert p.start_pose[1] * p.goal_pose[1] < 0 and min(abs(p.start_pose[1]), abs(p.goal_pose[1])) >= 0.1


def test_down_quat_points_down_and_tilts_by_its_angle():
    R = np.empty(9)
    mujoco.mju_quat2Mat(R, down_quat(0.3, 0.0, 0.0))
    np.testing.assert_allclose(R.reshape(3, 3)[:, 2], [0, 0, -1], atol=1e-12)
    np.testing.assert_allclose(R.reshape(3, 3)[:, 0], [np.cos(0.3), np.sin(0.3), 0], atol=1e-12)
    mujoco.mju_quat2Mat(R, down_quat(1.0, 0.4, 2.0))
    assert np.degrees(np.arccos(-R[8])) == pytest.approx(np.degrees(0.4), abs=1e-9)


def test_families_among_the_obstacles_block_the_straight_line_and_the_expert_solves_them():
    seed_process(11)
    blocked = total = 0
    for sid, family in ((1, "beside"), (2, "between"), (4, "across"), (5, "beside")):
        arm, problems, _ = _problems(sid, family, n=2)
        checker, expert = CollisionChecker(arm), Expert(CollisionChecker(arm))
        for p in problems:
            path, reason = expert.plan(p.q_start, p.q_goal)
            assert path is not None, reason
            total += 1
            blocked += not path_is_valid(checker, np.stack([p.q_start, p.q_goal]), 0.02)
    assert total >= 6 and blocked >= total // 2


def test_an_infeasible_ik_step_is_a_rejection_not_a_crash(monkeypatch):
    arm = ArmModel.build(make_scene(1))
    ik = GoalIK(arm)

    def infeasible(*args, **kwargs):
        raise mink.NoSolutionFound("daqp")

    monkeypatch.setattr(mink, "solve_ik", infeasible)
    r = ik.solve(np.array([0.5, 0.2, 0.3]), down_quat(0.0, 0.0, 0.0), np.random.default_rng(0))
    assert r.q is None and r.reason.startswith("infeasible IK step")


def test_family_mix_parsing_and_bad_input(tmp_path, capsys):
    assert parse_mix("beside:2,between,across:0.5") == (("beside", 2.0), ("between", 1.0), ("across", 0.5))
    assert set(FAMILIES) == {"open", *LOW}
    for text, words in (("aside", "unknown problem family 'aside'"), ("beside:x", "weight 'x' is not a number"),
                        ("beside:0", "positive sum"), ("beside:-1", "non-negative")):
        with pytest.raises(ValueError, match=words):
            parse_mix(text)
        assert main(["clutter-make", "--n-scenes", "1", "--problems", text, "--out", str(tmp_path / "x"),
                     "--quiet"]) == 2
        err = capsys.readouterr().err.strip()
        assert "bad --problems" in err and len(err.splitlines()) == 1


def test_the_goal_planner_commands_the_goal_and_a_dataset_records_families(tmp_path):
    from harness.arm.dataset import load_problems, make_dataset
    from harness.arm.evaluate import evaluate_planner

    make_dataset(tmp_path / "ds", n_scenes=2, n_test=1, trajectories_per_scene=2, progress=False,
                 problem_config=ProblemConfig(mix=(("beside", 1.0), ("open", 1.0))))
    meta = json.loads((tmp_path / "ds" / "dataset.json").read_text())
    assert meta["version"] == 3 and meta["problem_config"]["mix"] == [["beside", 1.0], ["open", 1.0]]
    fams = [p.family for s in (0, 1) for p in load_problems(tmp_path / "ds", s)]
    assert set(fams) <= {"beside", "open"} and len(fams) == 4
    s = evaluate_planner("goal", tmp_path / "ds", "all", tmp_path / "goal", progress=False)
    rows = [json.loads(x) for x in (tmp_path / "goal" / "plans.jsonl").read_text().splitlines()]
    assert s["n_problems"] == 4 and sorted(r["family"] for r in rows) == sorted(fams)
    assert set(s["per_family"]) == set(fams)
    assert sum(v["n_problems"] for v in s["per_family"].values()) == 4
