"""The learned navigation planners: maps, objectives, training, checkpoints, nav-eval."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from harness.cli import main
from harness.nav.dataset import load_episodes, make_dataset
from harness.nav.evaluate import evaluate_nav
from harness.nav.execute import NavConfig
from harness.nav.occupancy import Occupancy
from harness.nav.scene import ROBOT_RADIUS_M
from policies.common import checkpoint
from policies.nav.maps import CELL_M, MAP_CELLS, MapView, SceneRaster, crop_one
from policies.nav.models import NavBCConfig, NavDiffusionConfig
from policies.nav.plan import NavBCPlanner, NavDiffusionPlanner, clear_waypoint, collision_cost, exp_inv_l1
from policies.nav.train import train

TINY = NavDiffusionConfig(horizon=16, chunk=4, width=32, layers=1, heads=2, T=10)
TINY_BC = NavBCConfig(history=4, width=32, layers=1, heads=2)


@pytest.fixture(scope="module")
def navset(tmp_path_factory):
    root = tmp_path_factory.mktemp("navplan") / "d"
    make_dataset(root, n_scenes=3, n_test=1, trajectories_per_scene=4, progress=False)
    return root


@pytest.fixture(scope="module")
def tiny(navset, tmp_path_factory):
    d = tmp_path_factory.mktemp("tinynav")
    diff = train("nav-diffusion", navset, d / "diff.pt", TINY, steps=120, batch=32, lr=3e-3, progress=False,
                 val_scenes=1)
    bc = train("nav-bc", navset, d / "bc.pt", TINY_BC, steps=100, batch=32, lr=3e-3, progress=False, val_scenes=1)
    return {"diffusion": d / "diff.pt", "bc": d / "bc.pt", "report": diff, "bc_report": bc}


def test_the_map_from_the_cloud_agrees_with_the_occupancy_grid_from_the_geometry(navset):
    ep = load_episodes(navset, 0)[0]
    occ = Occupancy.of(ep.scene)
    raster = SceneRaster(ep.cloud)
    here = np.asarray(ep.problem.start_m)
    got = crop_one(raster, torch.as_tensor(here, dtype=torch.float32)[None])[0, 0].numpy() > 0.25  # bilinear reads
    offs = (np.arange(MAP_CELLS) + 0.5) * CELL_M - MAP_CELLS * CELL_M / 2
    gx, gy = np.meshgrid(offs + here[0], offs + here[1])
    xy = np.column_stack([gx.ravel(), gy.ravel()])
    # a map cell holds an obstacle where the exact footprints come within 3/4 of a cell of its centre
    near = np.min([p.distance_m(xy) for p in ep.scene.pieces], axis=0) < CELL_M * 0.75
    inside = (xy[:, 0] > 0) & (xy[:, 0] < ep.scene.size_m[0]) & (xy[:, 1] > 0) & (xy[:, 1] < ep.scene.size_m[1])
    agree = (got.ravel() == near)[inside]
    assert agree.mean() > 0.9, agree.mean()
    assert occ.free()[occ.cell(here[None])][0]


def test_the_coarse_map_is_the_block_mean_of_the_raster_and_the_goal_channel_peaks_at_the_goal(navset):
    ep = load_episodes(navset, 0)[0]
    raster = SceneRaster(ep.cloud)
    grid = raster.grid[0, 0].numpy()
    rows, cols = grid.shape
    f, cell = 4, 0.4
    # a centre on a block corner of the raster, mid-floor and off the diagonal: each coarse cell
    # is then the mean of 4 x 4 whole raster cells, and each local cell one raster cell
    bx, by = (cols // 2) // f, (rows // 2) // f + 1
    here = raster.lo.numpy() + np.array([bx, by]) * f * CELL_M
    goal = here + np.array([1.3, -2.1])
    maps = MapView(coarse_cell_m=cell, goal_map=True).read(
        [raster], torch.as_tensor(here, dtype=torch.float32)[None], torch.as_tensor(goal, dtype=torch.float32)[None])[0].numpy()
    assert maps.shape == (4, MAP_CELLS, MAP_CELLS)
    # reference: the raster padded with occupied cells all round, cut into 4 x 4 blocks
    pad = MAP_CELLS * f
    padded = np.pad(grid, ((pad, pad + f), (pad, pad + f)), constant_values=1.0)
    blocks = padded[:(padded.shape[0] // f) * f, :(padded.shape[1] // f) * f]
    blocks = blocks.reshape(blocks.shape[0] // f, f, blocks.shape[1] // f, f).mean((1, 3))
    half = MAP_CELLS // 2
    ref = blocks[pad // f + by - half:pad // f + by + half, pad // f + bx - half:pad // f + bx + half]
    assert 0 < ((ref > 0) & (ref < 1)).sum() and (ref == 1).any()  # partial blocks and the outside both in view
    np.testing.assert_allclose(maps[2], ref, atol=1e-5)
    r0, c0 = by * f - half, bx * f - half
    np.testing.assert_allclose(maps[0], grid[r0:r0 + MAP_CELLS, c0:c0 + MAP_CELLS], atol=1e-4)
    for channel, cell_m in ((1, CELL_M), (3, cell)):
        r, c = np.unravel_index(np.argmax(maps[channel]), maps[channel].shape)
        centre = here - MAP_CELLS * cell_m / 2 + (np.array([c, r]) + 0.5) * cell_m
        assert np.abs(centre - goal).max() <= cell_m / 2 + 1e-6
        assert 0.5 < maps[channel].max() <= 1.0 and maps[channel].min() < 1e-6
    # the default view is the local map alone, as the shipped checkpoints read it
    plain = MapView().read([raster], torch.as_tensor(here, dtype=torch.float32)[None], torch.zeros(1, 2))
    assert plain.shape == (1, 1, MAP_CELLS, MAP_CELLS) and torch.equal(plain[0, 0], torch.as_tensor(maps[0]))
    with pytest.raises(ValueError, match="whole multiple"):
        MapView(coarse_cell_m=0.25)
    with pytest.raises(ValueError, match="one per position"):
        MapView().read([raster, raster], torch.zeros(3, 2), torch.zeros(3, 2))


def test_models_with_the_coarse_view_train_and_plan_on_the_maps_they_trained_on(navset, tmp_path):
    view = dict(coarse_cell_m=0.4, goal_map=True)
    train("nav-diffusion", navset, tmp_path / "d.pt", NavDiffusionConfig(**{**TINY.to_dict(), **view}), steps=20,
          batch=16, lr=3e-3, progress=False, val_scenes=1)
    train("nav-bc", navset, tmp_path / "b.pt", NavBCConfig(**{**TINY_BC.to_dict(), **view}), steps=20, batch=16,
          lr=3e-3, progress=False, val_scenes=1)
    for planner, name in ((NavDiffusionPlanner(str(tmp_path / "d.pt"), fixed_frames=4, ddim_steps=3), "d"),
                          (NavBCPlanner(str(tmp_path / "b.pt")), "b")):
        assert planner.model.maps.coarse is not None
        ep = load_episodes(navset, 0)[0]
        planner.reset(ep)
        obs = {"cloud": ep.cloud, "position": np.asarray(ep.problem.start_m), "target": np.asarray(ep.problem.target_m),
               "step": 0}
        w = planner.act(obs)
        assert np.hypot(*(w - obs["position"])) <= 0.08 + 1e-9
        got = planner.map_here(obs["target"])
        want = planner.model.config.view.read([SceneRaster(ep.cloud)], torch.as_tensor(obs["position"], dtype=torch.float32)[None],
                                              torch.as_tensor(obs["target"], dtype=torch.float32)[None])
        assert torch.equal(got, want)
        opts = {"checkpoint": str(tmp_path / f"{name}.pt"), **({"fixed_frames": 4, "ddim_steps": 3} if name == "d" else {})}
        s = evaluate_nav("diffusion" if name == "d" else "bc", navset, "test", tmp_path / f"e{name}", problems_per_scene=1,
                         progress=False, planner_options=opts, config=NavConfig(max_steps=8))
        assert s["n_problems"] == 1 and s["n_invalid"] == 0


def test_the_collision_objective_is_zero_on_expert_paths_and_large_inside_furniture(navset):
    for ep in load_episodes(navset, 0):
        pts = SceneRaster(ep.cloud).obstacles
        tau = torch.as_tensor(ep.trajectory, dtype=torch.float32)[None]
        assert float(collision_cost(tau, pts, ROBOT_RADIUS_M)) == 0.0
    piece = ep.scene.furniture[0]
    inside = torch.as_tensor(piece.center_m, dtype=torch.float32)[None, None]
    assert float(collision_cost(inside, pts, ROBOT_RADIUS_M + piece.bound_m)) > 10


def test_the_planning_objective_rises_toward_the_goal():
    goal = torch.tensor([[2.0, 1.0]])
    tau = torch.tensor([[[0.0, 0.0], [0.5, 0.2]]], requires_grad=True)
    exp_inv_l1(tau, goal).sum().backward()
    assert (tau.grad[0] @ (goal[0] - tau[0].detach()).T).diag().gt(0).all()


def test_tiny_models_learn_and_resume_exactly(navset, tiny, tmp_path):
    for kind, path in (("nav-diffusion", tiny["diffusion"]), ("nav-bc", tiny["bc"])):
        ck = checkpoint.load(path, kind)
        assert np.mean(ck["losses"][-20:]) < 0.7 * np.mean(ck["losses"][:5]), kind
        assert ck["val_scenes"] and not set(ck["val_scenes"]) & set(ck["train_scenes"])
    full = train("nav-bc", navset, tmp_path / "a.pt", TINY_BC, steps=6, batch=8, save_every=3, progress=False,
                 val_scenes=1)
    train("nav-bc", navset, tmp_path / "b.pt", TINY_BC, steps=3, batch=8, save_every=3, progress=False, val_scenes=1)
    again = train("nav-bc", navset, tmp_path / "b.pt", TINY_BC, steps=6, batch=8, save_every=3, progress=False,
                  val_scenes=1)
    a, b = checkpoint.load(tmp_path / "a.pt", "nav-bc"), checkpoint.load(tmp_path / "b.pt", "nav-bc")
    assert full["steps"] == again["steps"] == 6 and a["losses"] == b["losses"]
    assert all(torch.equal(a["model"][k], b["model"][k]) for k in a["model"])


def test_nav_eval_scores_the_learned_planners_deterministically_within_the_step_limit(navset, tiny, tmp_path, capsys):
    opts = {"checkpoint": str(tiny["diffusion"]), "fixed_frames": 4, "ddim_steps": 3, "samples": 2,
            "collision_scale": 100.0}
    args = dict(problems_per_scene=2, progress=False, planner_options=opts, config=NavConfig(max_steps=25))
    s1 = evaluate_nav("diffusion", navset, "all", tmp_path / "a", **args)
    s2 = evaluate_nav("diffusion", navset, "all", tmp_path / "b", workers=2, **args)
    rows = [[json.loads(x) for x in (tmp_path / d / "episodes.jsonl").read_text().splitlines()] for d in "ab"]
    strip = lambda r: {k: v for k, v in r.items() if k != "planning_time_ms_per_step"}  # noqa: E731
    assert [strip(r) for r in rows[0]] == [strip(r) for r in rows[1]]
    assert s1["n_problems"] == s2["n_problems"] == 6 and s1["n_invalid"] == 0 and s1["planning_time_ms_per_step"] > 0
    assert main(["nav-eval", "--planner", "bc", "--checkpoint", str(tiny["bc"]), "--scenes", str(navset), "--split",
                 "test", "--out", str(tmp_path / "c"), "--param", "max_steps=40", "--quiet"]) == 0
    assert json.loads((tmp_path / "c" / "summary.json").read_text())["n_invalid"] == 0
    assert main(["nav-eval", "--planner", "diffusion", "--checkpoint", str(tiny["bc"]), "--scenes", str(navset),
                 "--out", str(tmp_path / "d"), "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert "nav-bc" in err and "nav-diffusion" in err


def test_planner_settings_are_checked(tiny):
    with pytest.raises(ValueError, match="fixed_frames 16"):
        NavDiffusionPlanner(str(tiny["diffusion"]), fixed_frames=16)
    with pytest.raises(ValueError, match="replan_every"):
        NavDiffusionPlanner(str(tiny["diffusion"]), replan_every=0)
    with pytest.raises(ValueError, match="samples"):
        NavDiffusionPlanner(str(tiny["diffusion"]), samples=0)


def test_of_several_plans_the_one_clear_of_the_cloud_is_kept(tiny):
    planner = NavDiffusionPlanner(str(tiny["diffusion"]), fixed_frames=4, samples=3)
    wall = np.column_stack([np.full(50, 1.0), np.linspace(-1, 1, 50), np.full(50, 1.0)])
    floor = np.column_stack([np.random.default_rng(0).uniform(-2, 2, (200, 2)), np.zeros(200)])
    planner._raster = SceneRaster(np.concatenate([wall, floor]).astype(np.float32))
    planner._p = [np.zeros(2)]
    H = planner.model.horizon
    through = torch.stack([torch.linspace(0, 2, H), torch.zeros(H)], -1)  # crosses the wall at x = 1
    beside = torch.stack([torch.linspace(0, 0.8, H), torch.zeros(H)], -1)  # stops short of it
    far = torch.stack([torch.linspace(0, -0.5, H), torch.zeros(H)], -1)
    goal = torch.tensor([2.0, 0.0])
    kept = planner._pick(torch.stack([through, far, beside]), goal)
    assert torch.equal(kept, beside)  # clear of the wall, and nearer the goal than the other clear one


def test_the_clearance_step_moves_a_waypoint_off_a_wall_within_the_step_limit():
    wall = np.column_stack([np.full(41, 0.15), np.linspace(-0.2, 0.2, 41)])  # a wall at x = 0.15 m
    here, reach = np.zeros(2), ROBOT_RADIUS_M + 0.02
    w = clear_waypoint(here, np.array([0.08, 0.0]), wall, reach, 20)
    assert np.hypot(*(w - here)) <= 0.08 + 1e-9
    assert np.hypot(*(wall - w).T).min() >= reach - 1e-9  # 0.15 - 0.10 = 0.05 m at most toward it
    assert abs(w[1]) < 1e-9 and 0.0 < w[0] <= 0.05 + 1e-9
    free = np.array([-0.05, 0.06])
    assert np.array_equal(clear_waypoint(here, free, wall, reach, 20), free)  # nothing within reach


def test_traced_sampling_is_bit_identical_to_eager(tiny, monkeypatch):
    from policies.common import traced

    planner = NavDiffusionPlanner(str(tiny["diffusion"]), fixed_frames=4, samples=2, ddim_steps=5,
                                  collision_scale=10.0)
    wall = np.column_stack([np.full(50, 0.5), np.linspace(-1, 1, 50), np.full(50, 1.0)])
    planner._raster = SceneRaster(wall.astype(np.float32))
    planner._p = [np.zeros(2)]
    goal, history = torch.tensor([2.0, 0.3]), torch.zeros(4, 2)
    maps = torch.zeros(1, 1, MAP_CELLS, MAP_CELLS)

    def sample():
        return planner.model.sample(maps, goal, history, 2, torch.Generator().manual_seed(5), 5,
                                    planner._guidance(goal))

    fast = sample()
    traces = planner.model.__dict__["_traced_eps"]._traces
    assert traces and all(isinstance(v, torch.jit.ScriptModule) for v in traces.values())
    monkeypatch.setattr(traced.Traced, "__call__", lambda self, *a: self.module(*a))
    assert torch.equal(fast, sample())


@pytest.mark.skipif(not __import__("policies.shipped", fromlist=["x"]).is_shipped("nav_diffusion"),
                    reason="no shipped navigation checkpoints in this checkout")
def test_the_shipped_models_beat_their_architectures_with_random_weights(navset):
    """On expert windows of scenes the shipped models never saw: their losses, against the same
    architectures with fresh random weights."""
    from policies.nav.data import NavPaths
    from policies.nav.models import KINDS, build
    from policies.shipped import default_checkpoint

    data = NavPaths.load(navset, "all")
    for name, kind in (("nav_diffusion", "nav-diffusion"), ("nav_bc", "nav-bc")):
        ck = checkpoint.load(default_checkpoint(name), kind)
        assert torch.load(default_checkpoint(name), weights_only=True)["command"].startswith("python -m policies.nav.train")
        shipped = build(ck)
        torch.manual_seed(0)
        config_cls, model_cls = KINDS[kind]
        random = model_cls(config_cls(**ck["config"]), ck["step_std"].numpy(), ck["first_std"].numpy()).eval()
        fixed = (1, shipped.horizon - 1) if kind == "nav-diffusion" else (shipped.config.history,) * 2
        losses = []
        for model in (shipped, random):
            g = torch.Generator().manual_seed(1)
            with torch.no_grad():
                losses.append(np.mean([float(model.loss(*data.batch(64, g, model.horizon, fixed, model.config.view), g))
                                       for _ in range(4)]))
        assert losses[0] < 0.5 * losses[1], (name, losses)
