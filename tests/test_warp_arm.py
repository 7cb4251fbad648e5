"""The arm side of the MuJoCo Warp backend on Warp's CPU device: plan-eval's rows and the
clutter env against the CPU's, contacts found on the device included (the grasp side:
test_warp_grasp.py)."""

from __future__ import annotations

import json

import numpy as np

import pytest
import torch

from harness.warp.sim import WarpConfig

pytest.importorskip("mujoco_warp")
CPU = WarpConfig(device="cpu", worlds=16)


def _plan_rows(folder) -> list[dict]:
    return sorted((json.loads(x) for x in (folder / "plans.jsonl").read_text().splitlines()), key=lambda r: r["index"])


def test_a_clutter_episode_on_warp_collides_as_on_the_cpu(clutter_small, tmp_path, monkeypatch):
    """The blind ``goal`` planner drives a finger into the table: the same contact, found on the
    device. The buffers start too small for the scene's constraints, so the batch runs again."""
    from harness.arm.evaluate import evaluate_planner

    grown, grow = [], WarpConfig.grow
    monkeypatch.setattr(WarpConfig, "grow", lambda self: grown.append(self.rows_per_world) or grow(self))
    tight = WarpConfig(device="cpu", worlds=16, contacts_per_world=2, rows_per_world=4)
    kw = dict(problems_per_scene=2, progress=False)
    cpu = evaluate_planner("goal", clutter_small, "test", tmp_path / "cpu", **kw)
    warp = evaluate_planner("goal", clutter_small, "test", tmp_path / "warp", warp=tight, **kw)
    assert grown and grown[0] == 4
    a, b = _plan_rows(tmp_path / "cpu"), _plan_rows(tmp_path / "warp")
    assert [r["status"] for r in a] == [r["status"] for r in b]
    assert [r["collision"] for r in a] == [r["collision"] for r in b] and any(r["collision"] for r in a)
    for x, y in zip(a, b):
        assert set(x) == set(y) and x["first_contact"] == y["first_contact"]
        assert x["first_contact_step"] == y["first_contact_step"] and x["steps"] == y["steps"]
        assert abs(x["contact_steps"] - y["contact_steps"]) <= 0.02 * x["contact_steps"] + 1
        assert abs(x["max_penetration_mm"] - y["max_penetration_mm"]) < 0.05
        assert abs(x["max_contact_force_n"] - y["max_contact_force_n"]) < 0.01 * x["max_contact_force_n"] + 0.1
        assert abs(x["path_length_rad"] - y["path_length_rad"]) < 1e-2
    assert cpu["collision_rate"] == warp["collision_rate"] and warp["physics"]["name"] == "warp"


def test_the_clutter_env_on_warp_steps_its_worlds_as_the_cpu_env_steps_its_executors(clutter_small):
    from torchrl.envs.utils import check_env_specs

    from harness.envs import FrankaClutterEnv, PlannerModule

    kw = dict(scenes=clutter_small, split="test", batch_size=(2,))
    check_env_specs(FrankaClutterEnv(backend="warp", **kw), seed=0)
    tds = [FrankaClutterEnv(backend=b, **kw).rollout(30, PlannerModule("goal", scenes=clutter_small),
                                                     break_when_any_done=False) for b in ("mujoco", "warp")]
    assert tds[0]["next", "q"].shape == tds[1]["next", "q"].shape == (2, 30, 7)
    assert (tds[0]["next", "q"] - tds[1]["next", "q"]).abs().max() < 1e-3
    assert torch.equal(tds[0]["next", "collision"], tds[1]["next", "collision"]) and tds[0]["next", "collision"].any()
    assert (tds[0]["next", "penetration_mm"] - tds[1]["next", "penetration_mm"]).abs().max() < 0.05
    assert torch.equal(tds[0]["next", "done"], tds[1]["next", "done"])


def test_sub_environments_that_move_between_scenes_keep_their_own_numbers():
    """Episodes of 3 planning steps through the built-in scenes: each sub-environment passes
    through several scenes (a batch each), and every step's numbers are its own."""
    from harness.arm.execute import ExecConfig
    from harness.envs import FrankaClutterEnv, PlannerModule

    kw = dict(batch_size=(2,), config=ExecConfig(max_steps=3))
    tds = [FrankaClutterEnv(backend=b, **kw).rollout(14, PlannerModule("goal"), break_when_any_done=False)
           for b in ("mujoco", "warp")]
    assert len(set(tds[1]["scene_id"].reshape(-1).tolist())) >= 2
    for key in ("scene_id", "problem_id"):
        assert torch.equal(tds[0][key], tds[1][key])
    assert (tds[0]["next", "q"] - tds[1]["next", "q"]).abs().max() < 1e-3
    assert torch.equal(tds[0]["next", "collision"], tds[1]["next", "collision"])
    assert (tds[0]["next", "penetration_mm"] - tds[1]["next", "penetration_mm"]).abs().max() < 0.05


def test_a_world_that_blew_up_starts_its_next_episode_clean(clutter_small):
    from harness.arm.dataset import load_episodes
    from harness.arm.scene import ArmModel
    from harness.warp.execute import BatchExecutor

    episodes = load_episodes(clutter_small, 0)[:2]
    ex = BatchExecutor(ArmModel.build(episodes[0].scene), 2, warp=CPU)
    ex.start(episodes)
    flags = ex.sim.wd.overflow.numpy()
    flags[0] = int(ex.sim.mjw.OverflowType.BADQACC)  # as a non-finite acceleration leaves it
    ex.sim.wd.overflow.assign(flags)
    ex.advance(np.stack([ep.problem.q_start for ep in episodes]))
    assert ex.status == ["unstable", "running"]
    ex.start_worlds(np.array([0]), episodes[:1])
    ex.advance(np.stack([ep.problem.q_start for ep in episodes]))
    assert ex.status == ["running", "running"]


def test_an_episode_that_ends_in_contact_counts_its_end_state_in_its_last_step():
    """As ``Executor.advance`` does: the last step reports its physics steps and the end state."""
    from harness.arm.execute import ExecConfig, Executor
    from harness.arm.scene import ArmModel
    from harness.envs.clutter_env import builtin_episodes
    from harness.warp.execute import BatchExecutor

    ep = next(e for e in builtin_episodes() if (e.scene.scene_id, e.problem.index) == (1, 0))
    arm, cfg = ArmModel.build(ep.scene), ExecConfig()
    ex, bx = Executor(arm, cfg), BatchExecutor(arm, 1, cfg, warp=CPU)
    ex.start(ep)
    bx.start([ep])
    while ex.status == "running" and bx.status[0] == "running":
        cpu, warp = ex.advance(ep.problem.q_goal), bx.advance(ep.problem.q_goal[None])
        assert (cpu.steps > 0) == bool(warp["collision"][0]) and abs(cpu.steps - warp["steps"][0]) <= 1
    assert ex.status == bx.status[0] == "reached"
    assert cpu.steps > cfg.physics_steps and warp["steps"][0] > cfg.physics_steps  # the end state counted too
