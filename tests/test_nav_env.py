"""NavEnv: specs, batching, collectors, pixels, and the same episodes as nav-eval."""

from __future__ import annotations

import functools

import pytest
import torch
from torchrl.envs import ParallelEnv
from torchrl.envs.utils import check_env_specs

from harness.envs import NavEnv, NavPlannerModule
from harness.nav.dataset import make_dataset
from harness.nav.evaluate import evaluate_nav


@pytest.fixture(scope="module")
def navset(tmp_path_factory):
    root = tmp_path_factory.mktemp("navenv") / "d"
    make_dataset(root, n_scenes=2, n_test=1, trajectories_per_scene=3, progress=False)
    return root


def nav_env(**kw):
    return NavEnv(**kw)


@pytest.mark.parametrize("batch", [(), (3,)])
def test_specs_pass_check_env_specs(navset, batch):
    check_env_specs(NavEnv(scenes=navset, split="all", batch_size=batch))


def test_parallel_env_specs_and_a_collector(navset):
    check_env_specs(ParallelEnv(2, functools.partial(nav_env, scenes=str(navset), split="all")))
    from torchrl.collectors import Collector

    c = Collector(functools.partial(nav_env, scenes=str(navset), split="all"),
                  NavPlannerModule("l2", scenes=str(navset)), frames_per_batch=30, total_frames=60,
                  auto_register_policy_transforms=False)
    batches = list(c)
    c.shutdown()
    assert len(batches) == 2 and batches[0]["next", "reward"].numel() == 30
    step = batches[0]["action"] - batches[0]["position"]
    assert float(step.norm(dim=-1).max()) <= 0.08 + 1e-9


def test_a_rollout_gives_nav_evals_rows(navset, tmp_path):
    import json

    evaluate_nav("astar", navset, "all", tmp_path / "e", progress=False)
    ev = {r["index"]: r for r in map(json.loads, (tmp_path / "e" / "episodes.jsonl").read_text().splitlines())}
    env = NavEnv(scenes=navset, split="all", batch_size=(2,))
    policy = NavPlannerModule("astar", scenes=navset)
    rows = {}
    for _ in range(3):  # 6 problems, 2 at a time
        td = env.rollout(150, policy, break_when_all_done=True)
        for i in range(2):
            e = env._eps[i]
            rows[f"{e.scene.scene_id:04d}/{e.problem.index:03d}"] = env.result(i)
        assert td["next", "done"][:, -1].all()
    drop = lambda r: {k: v for k, v in r.items() if k not in ("planning_time_ms_per_step", "index", "scene_id",  # noqa: E731
                                                              "problem")}
    assert sorted(rows) == sorted(ev) and all(drop(rows[k]) == drop(ev[k]) for k in ev)
    assert all(r["success"] for r in rows.values())


def test_a_waypoint_too_far_ends_only_its_own_episode():
    env = NavEnv(batch_size=(2,))
    td = env.reset()
    a = td["position"].clone()
    a[0, 0] += 0.5
    a[1, 0] += 0.01
    out = env.step(td.set("action", a))["next"]
    assert out["invalid"].reshape(-1).tolist() == [True, False]
    assert out["terminated"].reshape(-1).tolist() == [True, False] and out["reward"][0, 0] == 0
    assert "step limit" in env.result(0)["error"]


@pytest.mark.parametrize("camera", ["top", "perspective"])
def test_from_pixels_renders_each_camera(camera):
    from harness.sim.render import default_gl

    if default_gl() is None:
        pytest.skip("no GL library loads here")
    env = NavEnv(batch_size=(), from_pixels=True, pixels_shape=(48, 64), camera=camera)
    td = env.reset()
    px = td["pixels"]
    assert px.shape == (48, 64, 3) and px.dtype == torch.uint8 and float(px.float().std()) > 5
    env.close()


def test_a_bad_camera_is_refused():
    with pytest.raises(ValueError, match="camera"):
        NavEnv(camera="side")


def test_harness_render_nav_writes_a_video_and_refuses_an_arm_camera(navset, tmp_path, capsys):
    from harness.cli import main
    from harness.sim.render import default_gl

    if default_gl() is None:
        pytest.skip("no GL library loads here")
    out = tmp_path / "nav.gif"
    assert main(["render", "nav", "--scenes", str(navset), "--problems", "1/0", "--planner", "astar",
                 "--camera", "perspective", "--out", str(out)]) == 0
    assert out.stat().st_size > 10_000
    assert main(["render", "nav", "--scenes", str(navset), "--camera", "side", "--out", str(tmp_path / "x.gif")]) == 2
    assert "top or perspective" in capsys.readouterr().err
