import functools
import json

import numpy as np
import pytest
import torch
from tensordict.nn import TensorDictModuleBase
from torchrl.envs import ParallelEnv, SerialEnv
from torchrl.envs.utils import check_env_specs

from harness.arm.evaluate import evaluate_planner
from harness.contract import ARM_OBS_KEYS, GRASP_OBS_KEYS
from harness.envs import FrankaClutterEnv, GraspEnv, GraspFilePlayer, PlannerModule
from harness.grasp.evaluate import evaluate_file
from harness.grasp.protocol import DIRECTIONS, get_protocol


def grasp_env(**kw):
    return GraspEnv(objects=["box_00", "union_03"], **kw)


def clutter_env(**kw):
    return FrankaClutterEnv(**kw)


def l2_module():
    return PlannerModule("l2")


@pytest.fixture(scope="module")
def clutter(clutter_small):
    return clutter_small


@pytest.mark.parametrize("batch", [(), (2,)])
def test_specs_pass_check_env_specs(batch, clutter):
    check_env_specs(grasp_env(batch_size=batch))
    check_env_specs(FrankaClutterEnv(scenes=clutter, split="all", batch_size=batch))


def test_observation_specs_hold_the_contracts_keys():
    for env, keys in ((grasp_env(), GRASP_OBS_KEYS), (clutter_env(), ARM_OBS_KEYS)):
        missing = set(keys) - set(env.observation_spec.keys())
        assert not missing, f"{type(env).__name__} lacks {missing}"


def test_specs_pass_under_parallel_and_serial_env(clutter):
    # the grasp env in worker processes: test_collectors_run_both_envs
    check_env_specs(ParallelEnv(2, functools.partial(clutter_env, scenes=str(clutter))))
    check_env_specs(SerialEnv(2, grasp_env))


def test_grasp_env_gives_the_evaluators_numbers(known_good, tmp_path):
    s = evaluate_file(known_good, tmp_path / "direct", get_protocol(), progress=False)
    rows = [json.loads(x) for x in (tmp_path / "direct" / "grasps.jsonl").read_text().splitlines()]
    objects = GraspFilePlayer(known_good).episode_objects
    env = GraspEnv(objects=objects, batch_size=(len(rows),))
    td = env.rollout(1, GraspFilePlayer(known_good, env_objects=env.objects))
    nxt = td["next"][:, 0]
    assert nxt["reward"].squeeze(-1).tolist() == [float(r["status"] == "success") for r in rows]
    assert nxt["reward"].sum().item() == s["n_success"]
    assert np.allclose(nxt["penetration_mm"].squeeze(-1).numpy(), [r["penetration_mm"] for r in rows], atol=1e-4)
    disp = np.array([[r["displacement_mm"][d] for d in DIRECTIONS] for r in rows])
    assert np.allclose(nxt["displacement_mm"].numpy(), disp, atol=1e-3)


def test_clutter_env_gives_the_evaluators_numbers(clutter, tmp_path):
    evaluate_planner("l2", clutter, "all", tmp_path / "direct", progress=False)
    rows = [json.loads(x) for x in (tmp_path / "direct" / "plans.jsonl").read_text().splitlines()]
    env = FrankaClutterEnv(scenes=clutter, split="all")
    policy = PlannerModule("l2", scenes=clutter)
    drop = ("planning_time_ms_per_step",)
    for row in rows:
        td = env.rollout(400, policy)  # stops at the episode's end
        got = env.result(0)
        assert {k: v for k, v in got.items() if k not in drop} == \
            {k: v for k, v in row.items() if k in got and k not in drop}
        last = td["next"][-1]
        assert bool(last["terminated"]) == (row["status"] == "reached")
        assert bool(last["truncated"]) == (row["status"] == "timeout")
        assert len(td) == (row["steps"] if row["status"] == "reached" else 300)
        assert bool(td["next", "collision"].any()) == row["collision"]
        assert np.isclose(-last["reward"].item(), row["final_joint_error_rad"], atol=1e-6)


def test_an_unstable_episode_ends_and_is_not_stepped_again(clutter):
    env = FrankaClutterEnv(scenes=clutter, split="all")
    td = env.reset()
    env._execs[0].data.qvel[0] = np.nan  # MuJoCo flags the bad state and resets its data
    td["action"] = td["q"].clone()
    out = env.step(td)["next"]
    assert env.result(0)["status"] == "unstable"
    assert bool(out["terminated"]) and bool(out["done"]) and not bool(out["truncated"])
    assert torch.isfinite(out["reward"]).all()
    td = env.step(out.clone().set("action", td["action"]))["next"]
    assert env._execs[0].steps == 1 and env.result(0)["status"] == "unstable"


def test_plan_eval_scores_a_tensordict_module_like_the_builtin(clutter, tmp_path):
    a = evaluate_planner("l2", clutter, "all", tmp_path / "a", progress=False)
    b = evaluate_planner("test_envs:l2_module", clutter, "all", tmp_path / "b", progress=False)
    drop = ("planner", "planning_time_ms_per_step")
    assert {k: v for k, v in a.items() if k not in drop} == {k: v for k, v in b.items() if k not in drop}


def test_collectors_run_both_envs():
    from torchrl.collectors import Collector, MultiSyncCollector

    c = Collector(clutter_env, l2_module(), frames_per_batch=20, total_frames=40, auto_register_policy_transforms=False)
    batches = [b for b in c]
    c.shutdown()
    assert len(batches) == 2 and batches[0]["next", "reward"].numel() == 20
    # policy_factory, not a module: a module policy makes TorchRL 0.15 start a weight-sync
    # scheme whose __del__ deadlocks at interpreter exit.
    m = MultiSyncCollector([grasp_env, grasp_env], policy_factory=zero_grasp_player, frames_per_batch=4,
                           total_frames=4, auto_register_policy_transforms=False)
    got = [b for b in m]
    m.shutdown()
    assert got and got[0]["next", "status"].numel() == 4


def zero_grasp_player():
    import tempfile

    path = tempfile.mkdtemp() + "/g.npz"
    q = np.zeros((2, 33))
    q[:, 3:9] = [1, 0, 0, 0, 1, 0]
    q[:, 2] = 0.3
    np.savez(path, qpos=q, object=np.array(["box_00", "union_03"]), hand=np.asarray("shadow"))
    return GraspFilePlayer(path)


def test_pixels_have_the_size_are_not_blank_and_change():
    env = FrankaClutterEnv(from_pixels=True, pixels_shape=(120, 160))
    td = env.rollout(3, l2_module())
    px = td["pixels"]
    assert px.shape[-3:] == (120, 160, 3) and px.dtype == torch.uint8
    assert px[0].float().std() > 5
    assert (px[0].int() - td["next", "pixels"][-1].int()).abs().sum() > 0
    g_env = GraspEnv(objects=["box_00"], from_pixels=True, pixels_shape=(96, 128))
    g = g_env.reset()
    assert g["pixels"].shape == (96, 128, 3) and g["pixels"].float().std() > 5
    assert torch.equal(g_env.reset()["pixels"], g["pixels"])  # the kept renderer draws the same frame
    env.close()
    g_env.close()


class WrongKey(TensorDictModuleBase):
    """Writes ``actions``, not ``action``, for either environment."""

    in_keys, out_keys = [], ["actions"]

    def forward(self, td):
        td["actions"] = torch.zeros(*td.batch_size, 7, dtype=torch.float64)
        return td


class WrongShape(TensorDictModuleBase):
    in_keys, out_keys = ["q"], ["action"]

    def forward(self, td):
        td["action"] = torch.zeros(*td.batch_size, 9, dtype=torch.float64)
        return td


def test_a_policy_with_wrong_keys_or_shapes_gets_an_error_naming_the_key():
    env = clutter_env()
    with pytest.raises(KeyError, match="'action'"):
        env.rollout(2, WrongKey())
    with pytest.raises(ValueError, match="'action' has shape"):
        grasp_env().rollout(1, WrongShape())
    td = env.rollout(5, WrongShape())  # the clutter env ends that episode as invalid instead
    last = td["next"][-1]
    assert len(td) == 1 and bool(last["invalid"]) and bool(last["terminated"]) and last["reward"].item() == 0.0
    row = env.result(0)
    assert row["status"] == "invalid" and "'action' has shape" in row["error"]


class SpoilsOne(TensorDictModuleBase):
    """The l2 planner's targets, but NaN for sub-environment 1 and out of the limits for 2."""

    in_keys, out_keys = ["q", "q_goal"], ["action"]

    def forward(self, td):
        step = (td["q_goal"] - td["q"]).clamp(-0.05, 0.05)
        a = td["q"] + step
        a[1] = float("nan")
        a[2, 3] = 0.5  # joint 4 lies in [-3.07, -0.4]
        td["action"] = a
        return td


def test_an_invalid_action_ends_only_its_own_episode():
    env = FrankaClutterEnv(batch_size=(3,))
    td = env.reset()
    for _ in range(3):
        td = env.step(SpoilsOne()(td))["next"]
    assert td["invalid"].squeeze(-1).tolist() == [False, True, True]
    assert td["terminated"].squeeze(-1).tolist()[1:] == [True, True]
    assert td["reward"].squeeze(-1)[1:].tolist() == [0.0, 0.0]
    assert env.result(0)["steps_run"] == 3 and env.result(0)["error"] is None  # the valid one went on
    assert env.result(1)["status"] == "invalid" and "non-finite" in env.result(1)["error"]
    assert env.result(2)["status"] == "invalid" and "joint 4" in env.result(2)["error"]
    assert env.result(1)["steps_run"] == env.result(2)["steps_run"] == 0


def wrong_key_module():
    return WrongKey()


def wrong_shape_module():
    return WrongShape()


@pytest.mark.parametrize("factory,words", [("wrong_key_module", "no 'action' key"),
                                           ("wrong_shape_module", "'action' has shape (9,)")])
def test_plan_eval_names_the_key_a_bad_module_got_wrong(clutter, tmp_path, factory, words):
    s = evaluate_planner(f"test_envs:{factory}", clutter, "test", tmp_path / "bad", progress=False)
    rows = [json.loads(x) for x in (tmp_path / "bad" / "plans.jsonl").read_text().splitlines()]
    assert s["n_invalid"] == len(rows) > 0 and all(words in r["error"] for r in rows)


def test_a_grasp_file_player_refuses_the_wrong_object(known_good):
    objects = GraspFilePlayer(known_good).episode_objects
    other = [o for o in ("box_00", "union_03") if o != objects[0]][0]
    env = GraspEnv(objects=[other])
    with pytest.raises(ValueError, match=f"row 0 is a grasp of '{objects[0]}'"):
        env.rollout(1, GraspFilePlayer(known_good, env_objects=env.objects))


def test_video_recorder_writes_a_playable_mp4(tmp_path):
    import imageio.v2 as imageio
    from torchrl.envs import TransformedEnv
    from torchrl.record import VideoRecorder

    from harness.envs import MP4CSVLogger

    logger = MP4CSVLogger("demo", log_dir=str(tmp_path))
    env = TransformedEnv(FrankaClutterEnv(from_pixels=True, pixels_shape=(96, 128)),
                         VideoRecorder(logger, tag="plan", in_keys=["pixels"], skip=1))
    env.rollout(4, l2_module())
    env.transform.dump()
    logger.log_scalar("success", 1.0)
    (video,) = tmp_path.rglob("plan_*.mp4")
    frames = list(imageio.get_reader(video, format="FFMPEG").iter_data())
    assert len(frames) >= 4 and frames[0].shape == (96, 128, 3) and frames[-1].std() > 5


class FarAwayGrasps(TensorDictModuleBase):
    """A user's grasp policy: the open hand 30 cm above every object."""

    in_keys, out_keys = ["cloud"], ["action"]

    def forward(self, td):
        a = torch.zeros(*td.batch_size, 33, dtype=torch.float64)
        a[..., 2] = 0.3
        a[..., 3:9] = torch.tensor([1.0, 0, 0, 0, 1, 0], dtype=torch.float64)
        td["action"] = a
        return td


def far_away_grasps():
    return FarAwayGrasps()


def test_grasp_eval_scores_a_users_module(tmp_path, capsys):
    from harness.cli import main

    out = tmp_path / "mine"
    assert main(["grasp-eval", "--policy", "test_envs:far_away_grasps", "--objects", "box_00,union_03",
                 "--n-per-object", "2", "--out", str(out), "--quiet"]) == 0
    s = json.loads((out / "summary.json").read_text())
    assert s["n_grasps"] == 4 and s["n_invalid"] == 0 and s["success_rate"] == 0.0
    assert (out / "policy_grasps.npz").exists()
    again = ["grasp-eval", "--policy", "test_envs:far_away_grasps", "--objects", "box_00,union_03",
             "--n-per-object", "2", "--out", str(out), "--quiet"]
    assert main(again) == 0  # the same policy resumes on its stored grasps
    capsys.readouterr()
    assert main(again[:2] + ["test_envs:wrong_key_module"] + again[3:]) == 2
    assert "not by" in capsys.readouterr().err
    assert main(again[:2] + ["test_envs:wrong_key_module"] + again[3:-2] + [str(tmp_path / "new"), "--quiet"]) == 2
    assert "'action'" in capsys.readouterr().err


class EpisodeStamp(FarAwayGrasps):
    """Writes its episode and object into the grasp, to see what it was shown."""

    in_keys = ["episode", "object_id"]

    def forward(self, td):
        td = super().forward(td)
        td["action"][..., 0] = td["episode"].double()
        td["action"][..., 1] = td["object_id"].double()
        return td


def test_policy_scoring_keeps_one_episode_numbering_across_chunks(tmp_path):
    from harness.envs.score import grasps_from_policy

    f = grasps_from_policy(EpisodeStamp(), ["box_00", "union_03"], 4, tmp_path / "g.npz", chunk=3)
    with np.load(f) as z:
        assert z["qpos"][:, 0].tolist() == list(range(8))
        assert z["qpos"][:, 1].tolist() == [0.0] * 4 + [1.0] * 4
        assert z["object"].tolist() == ["box_00"] * 4 + ["union_03"] * 4


def test_missing_gl_library_is_named(monkeypatch):
    import ctypes.util

    from harness.sim import render

    monkeypatch.setenv("MUJOCO_GL", "osmesa")
    monkeypatch.setattr(ctypes.util, "find_library", lambda name: None)
    with pytest.raises(render.RenderError, match="apt-get install -y libosmesa6"):
        render.check_gl()


def test_the_collector_example_runs_without_warnings(tmp_path):
    import subprocess
    import sys
    from pathlib import Path

    script = Path(__file__).parents[1] / "scripts" / "collect_with_torchrl.py"
    r = subprocess.run([sys.executable, "-W", "error::FutureWarning", str(script), "--frames", "40",
                        "--frames-per-batch", "20", "--workers", "1", "--log-dir", str(tmp_path)],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert "batch 1:" in r.stdout and "Warning" not in r.stderr
