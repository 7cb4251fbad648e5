"""The navigation benchmark: generator, expert, simulation, nav-eval."""

from __future__ import annotations

import json
import subprocess
import sys
import time

import mujoco
import numpy as np
import pytest

from harness.cli import main
from harness.nav.dataset import load_episodes, load_paths, load_problems, load_scene, make_dataset, scene_dir
from harness.nav.evaluate import evaluate_nav
from harness.nav.execute import NavConfig, NavEpisode, NavExecutor, spl
from harness.nav.expert import MAX_STEP_M, GridGraph, NavProblem, path_length_m, plan
from harness.nav.floorplan import _walls
from harness.nav.occupancy import Occupancy
from harness.nav.planners import AStarNavPlanner, L2NavPlanner, ReplayNavPlanner
from harness.nav.robot import SERVO_HZ, NavModel
from harness.nav.scene import ROBOT_RADIUS_M, NavScene, NavSceneConfig, Piece


@pytest.fixture(scope="module")
def navset(tmp_path_factory):
    root = tmp_path_factory.mktemp("nav") / "d"
    make_dataset(root, n_scenes=3, n_test=1, trajectories_per_scene=6, progress=False)
    return root


def _rows(path):
    return [json.loads(x) for x in path.read_text().splitlines()]


def room(size_m, pieces=()) -> NavScene:
    """A hand-built one-room scene: its outer walls and ``pieces``."""
    c = NavSceneConfig()
    walls = _walls(size_m, [], c.wall_thickness_m, c.wall_height_m)
    return NavScene(0, 0, size_m, ((0.0, 0.0) + tuple(size_m),), (), tuple(walls) + tuple(pieces), c)


def episode(scene: NavScene, start, target) -> NavEpisode:
    path = plan(GridGraph(Occupancy.of(scene)), start, target)
    length = path_length_m(path) if path is not None else 0.0
    p = NavProblem(0, tuple(start), tuple(target), length, len(path) - 1 if path is not None else 0)
    return NavEpisode(scene, p, scene.point_cloud(2048), path)


def run(scene, ep, planner, config=NavConfig()):
    return NavExecutor(NavModel.build(scene, config.physics_steps), config).run(ep, planner)


def test_nav_make_is_byte_deterministic_and_independent_of_workers(navset, tmp_path):
    make_dataset(tmp_path / "w2", n_scenes=3, n_test=1, trajectories_per_scene=6, progress=False, workers=2)
    files = sorted(p.relative_to(navset) for p in navset.rglob("*") if p.is_file())
    assert {f.name for f in files} >= {"dataset.json", "split.json", "scene.json", "scene.xml", "cloud.npy",
                                       "occupancy.npy", "paths.npy", "problems.json"}
    for f in files:
        assert (navset / f).read_bytes() == (tmp_path / "w2" / f).read_bytes(), f
    scene, cloud = load_scene(navset, 0)
    assert cloud.shape == (32768, 3) and cloud.dtype == np.float32
    assert json.loads((navset / "split.json").read_text()) == {"train": [0, 2], "test": [1]}
    # the MJCF on disk is the scene: it compiles to the same geoms
    m = mujoco.MjModel.from_xml_path(str(scene_dir(navset, 0) / "scene.xml"))
    assert m.ngeom == len(scene.pieces) + 1  # and the floor


def test_expert_paths_keep_clear_of_every_piece_and_the_step_limit(navset):
    for sid in range(3):
        scene, _ = load_scene(navset, sid)
        for p, path in zip(load_problems(navset, sid), load_paths(navset, sid)):
            steps = np.hypot(*np.diff(path, axis=0).T)
            assert steps.max() <= MAX_STEP_M + 1e-9 and len(path) - 1 == p.expert_steps
            assert 32 <= p.expert_steps <= 120
            assert np.allclose(path[0], p.start_m) and np.allclose(path[-1], p.target_m)
            assert abs(path_length_m(path) - p.expert_length_m) < 1e-5
            # exact footprint geometry, not the grid the expert searched: every point of every segment
            dense = np.concatenate([np.linspace(a, b, 9) for a, b in zip(path[:-1], path[1:])])
            nearest = np.min([piece.distance_m(dense) for piece in scene.pieces], axis=0)
            assert nearest.min() > ROBOT_RADIUS_M, (sid, p.index, nearest.min())


def test_every_start_and_target_is_reachable_and_the_expert_reaches_them_in_mujoco(navset):
    for sid in range(3):
        eps = load_episodes(navset, sid)
        scene = eps[0].scene
        occ = Occupancy.of(scene)
        assert occ.connected()
        g = GridGraph(occ)
        ex = NavExecutor(NavModel.build(scene))
        for ep in eps:
            assert plan(g, ep.problem.start_m, ep.problem.target_m) is not None
            for planner in (ReplayNavPlanner(), AStarNavPlanner()):
                r = ex.run(ep, planner)
                assert r["success"] and r["contact_steps"] == 0 and r["spl"] > 0.9, r


def test_a_path_through_a_wall_is_a_collision_named_after_the_wall():
    wall = Piece("wall_mid", "wall", "box", (2.0, 1.5), (0.05, 1.5), 0.0, 2.5)  # splits the room, no door
    scene = room((4.0, 3.0), [wall])
    assert not Occupancy.of(scene).connected()
    ep = episode(scene, (1.0, 1.5), (3.0, 1.5))
    assert ep.trajectory is None  # the expert finds no way
    r = run(scene, ep, L2NavPlanner())
    assert r["collision"] and not r["success"] and r["first_contact"] == "wall_mid"
    assert r["max_penetration_mm"] > 0
    # the same walk in an empty room is clean
    clear = room((4.0, 3.0))
    r = run(clear, episode(clear, (1.0, 1.5), (3.0, 1.5)), L2NavPlanner())
    assert r["success"] and r["steps"] == 24  # 2 m at 0.08 m per step: the 24th waypoint is 0.08 m short, inside 0.1 m


def test_l2_fails_a_u_shaped_dead_end_that_the_expert_solves():
    cup = [Piece("cup_back", "shelf", "box", (3.5, 2.0), (0.1, 1.0), 0.0, 1.5),
           Piece("cup_top", "shelf", "box", (2.9, 3.05), (0.7, 0.1), 0.0, 1.5),
           Piece("cup_bottom", "shelf", "box", (2.9, 0.95), (0.7, 0.1), 0.0, 1.5)]
    scene = room((6.0, 4.0), cup)
    ep = episode(scene, (1.5, 2.0), (5.0, 2.0))
    l2, expert = run(scene, ep, L2NavPlanner()), run(scene, ep, AStarNavPlanner())
    assert not l2["success"] and l2["first_contact"] == "cup_back"
    assert expert["success"] and expert["spl"] > 0.9 and expert["steps"] < 150


def test_the_servo_tracks_a_full_step_as_its_discrete_closed_form():
    scene = room((3.0, 3.0))
    ex = NavExecutor(NavModel.build(scene))
    ex.start(episode(scene, (1.0, 1.5), (2.5, 1.5)))
    ex.advance(np.array([1.08, 1.5]))
    # x'' = (kp (x* - x) - kv x') / m with implicit damping (MuJoCo's implicitfast), by hand:
    # v <- (v + h kp/m (x* - x)) / (1 + h kv/m), x <- x + h v
    w, h, x, v = 2 * np.pi * SERVO_HZ, ex.nav.model.opt.timestep, 0.0, 0.0
    for _ in range(NavConfig().physics_steps):
        v = (v + h * w * w * (MAX_STEP_M - x)) / (1 + 2 * h * w)
        x += h * v
    assert abs((ex.position()[0] - 1.0) - x) < 1e-9
    assert MAX_STEP_M - x < 0.5e-3  # the step is done within half a millimetre
    assert abs(ex.position()[1] - 1.5) < 1e-9


def test_a_waypoint_past_the_step_limit_is_an_invalid_episode():
    class Leaper:
        def reset(self, episode):
            pass

        def act(self, obs):
            return obs["position"] + np.array([0.081, 0.0])

    scene = room((3.0, 3.0))
    r = run(scene, episode(scene, (1.0, 1.5), (2.5, 1.5)), Leaper())
    assert r["status"] == "invalid" and "0.08 m step limit" in r["error"] and not r["success"]


def test_a_start_in_contact_counts_once_and_a_reach_with_a_contact_counts_as_150_steps():
    box = Piece("crate", "clutter", "box", (1.0, 1.5), (0.1, 0.1), 0.0, 0.5)
    scene = room((3.0, 3.0), [box])
    ep = episode(scene, (1.15, 1.5), (2.5, 1.5))  # the robot starts 5 cm into the crate
    ex = NavExecutor(NavModel.build(scene))
    ex.start(ep)
    assert ex.contact_steps == 0
    ex.advance(np.array([1.15, 1.5]))  # hold still: every physics step of the first planning step is in contact
    assert ex.contact_steps == NavConfig().physics_steps and ex.first_contact == "crate" and ex.first_contact_step == 0
    r = run(scene, ep, L2NavPlanner())
    assert r["status"] == "reached" and r["collision"] and not r["success"]
    assert r["steps"] == 150 and r["steps_run"] < 150 and r["spl"] == 0


def test_spl_against_hand_computed_rows():
    assert spl(True, 4.0, 5.0) == 0.8 and spl(True, 4.0, 3.9) == 1.0 and spl(False, 4.0, 4.0) == 0.0
    rows = [{"success": True, "spl": spl(True, 2.0, 2.5), "status": "reached", "collision": False, "steps": 30},
            {"success": False, "spl": 0.0, "status": "timeout", "collision": True, "steps": 150},
            {"success": False, "spl": 0.0, "status": "reached", "collision": True, "steps": 150}]
    from harness.nav.evaluate import _rates

    r = _rates(rows, NavConfig())
    assert r["spl"] == pytest.approx(0.8 / 3) and r["success_rate"] == pytest.approx(1 / 3)
    assert r["reach_rate"] == pytest.approx(2 / 3) and r["mean_steps"] == pytest.approx((30 + 150 + 150) / 3)


def test_nav_eval_separates_the_expert_from_l2_and_resumes_after_a_kill(navset, tmp_path):
    full = evaluate_nav("l2", navset, "all", tmp_path / "full", progress=False)
    expert = evaluate_nav("astar", navset, "all", tmp_path / "expert", progress=False, workers=2)
    assert expert["success_rate"] == 1.0 and full["success_rate"] < 0.5 and expert["spl"] > full["spl"] + 0.5
    out = tmp_path / "killed"
    cmd = [sys.executable, "-m", "harness.cli", "nav-eval", "--planner", "l2", "--scenes", str(navset), "--split",
           "all", "--out", str(out), "--quiet", "--param", "max_steps=150"]
    proc = subprocess.Popen(cmd, stderr=subprocess.DEVNULL)
    deadline = time.time() + 120
    p = out / "episodes.jsonl"
    while time.time() < deadline and not (p.exists() and p.read_text().count("\n") >= 6):
        time.sleep(0.01)
    proc.kill()
    proc.wait()
    partial = p.read_text().count("\n")
    assert 6 <= partial < 18, "the run was not killed mid-way"
    main(["nav-eval", "--planner", "l2", "--scenes", str(navset), "--split", "all", "--out", str(out), "--quiet"])
    drop = lambda rs: [{k: v for k, v in r.items() if k != "planning_time_ms_per_step"} for r in rs]  # noqa: E731
    assert drop(_rows(p)) == drop(_rows(tmp_path / "full" / "episodes.jsonl"))


def _edit_json(path, fn):
    doc = json.loads(path.read_text())
    fn(doc)
    path.write_text(json.dumps(doc))


@pytest.mark.parametrize("damage", ["kind", "split", "length"])
def test_scene_files_with_bad_values_exit_2_with_one_line(navset, tmp_path, damage, capsys):
    import shutil

    root = tmp_path / "d"
    shutil.copytree(navset, root)
    if damage == "kind":
        _edit_json(scene_dir(root, 1) / "scene.json", lambda d: d["pieces"][-1].update(kind="sofa2"))
    elif damage == "split":
        _edit_json(root / "split.json", lambda d: d["test"].append(d["train"][0]))  # train and test overlap
    else:
        _edit_json(scene_dir(root, 1) / "problems.json", lambda d: d["problems"][0].update(expert_length_m=-1))
    assert main(["nav-eval", "--planner", "astar", "--scenes", str(root), "--split", "all", "--out",
                 str(tmp_path / "o"), "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and ("split.json" in err if damage == "split" else "scene 1" in err), err


@pytest.mark.parametrize("damage", ["cloud.npy", "problems.json", "paths.npy", "scene.json", "dataset.json"])
def test_corrupt_scene_files_exit_2_with_one_line(navset, tmp_path, damage, capsys):
    import shutil

    root = tmp_path / "d"
    shutil.copytree(navset, root)
    target = root / damage if damage == "dataset.json" else scene_dir(root, 1) / damage
    target.write_bytes(target.read_bytes()[: len(target.read_bytes()) // 2])
    assert main(["nav-eval", "--planner", "l2", "--scenes", str(root), "--out", str(tmp_path / "o"), "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and err.startswith("harness nav-eval: error:")
    assert (damage == "dataset.json") or "scene 1" in err
    if damage != "dataset.json":  # nav-make, resuming over it, refuses it too
        assert main(["nav-make", "--n-scenes", "3", "--n-test", "1", "--trajectories-per-scene", "6", "--out",
                     str(root), "--quiet"]) == 2
        assert "scene 1" in capsys.readouterr().err


def test_nav_eval_refuses_bad_input_in_one_line(navset, tmp_path, capsys):
    cases = [["--planner", "l3"], ["--planner", "l2", "--split", "val"], ["--planner", "l2", "--param", "speed=2"],
             ["--planner", "l2", "--max-scenes", "0"]]
    for extra in cases:
        assert main(["nav-eval", "--scenes", str(navset), "--out", str(tmp_path / "o"), "--quiet", *extra]) == 2, extra
        err = capsys.readouterr().err.strip()
        assert err.count("\n") == 0, err
    assert main(["nav-eval", "--planner", "l2", "--scenes", str(tmp_path / "none"), "--out", str(tmp_path / "o")]) == 2
