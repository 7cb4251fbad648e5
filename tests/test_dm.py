"""The dm_control environments run the evaluators' code: same observations and rewards."""

import numpy as np
import torch

from harness.envs import FrankaClutterEnv, GraspEnv, dm


def _l2(obs, step=0.1):
    q, g = np.asarray(obs["q"], float), np.asarray(obs["q_goal"], float)
    d = g - q
    return q + d * min(1.0, step / max(np.linalg.norm(d), 1e-12))


def test_clutter_dm_env_gives_the_native_envs_rewards_and_final_state():
    native = FrankaClutterEnv()  # three built-in scenes; the dm env holds the first one
    td = native.reset()
    actions, rewards = [], []
    while True:
        a = _l2({"q": td["q"].numpy(), "q_goal": td["q_goal"].numpy()})
        actions.append(a)
        td = native.step(td.set("action", torch.as_tensor(a)))["next"]
        rewards.append(td["reward"].item())
        if td["done"].item():
            break
    env = dm.load("clutter")
    ts = env.reset()
    assert np.array_equal(ts.observation["cloud"], native.episodes[0].cloud)
    got = []
    for a in actions:
        ts = env.step(a)
        got.append(ts.reward)
    assert ts.last() and ts.discount == 0.0  # reached: a terminal step
    assert got == rewards
    assert np.array_equal(env.physics.data.qpos, native._execs[0].data.qpos)  # the same final state
    assert env.task.executor.result() | {"planning_time_ms_per_step": 0} == \
        native.result(0) | {"planning_time_ms_per_step": 0}


def test_clutter_dm_env_ends_an_invalid_action_and_passes_torchrl_specs():
    from torchrl.envs.libs.dm_control import DMControlWrapper
    from torchrl.envs.utils import check_env_specs

    env = dm.load("clutter")
    env.reset()
    ts = env.step(np.full(7, np.nan))
    assert ts.last() and ts.reward == 0.0 and bool(ts.observation["invalid"][0])
    check_env_specs(DMControlWrapper(dm.load("clutter")))


def test_grasp_dm_env_scores_like_the_native_env(known_good):
    from torchrl.envs.libs.dm_control import DMControlWrapper
    from torchrl.envs.utils import check_env_specs

    from harness.contract import load_grasp_file

    gf = load_grasp_file(known_good)
    obj = gf.objects[0]
    q = np.asarray(gf.qpos[0])
    native = GraspEnv(objects=[obj])
    nxt = native.step(native.reset().set("action", torch.as_tensor(q)))["next"]
    env = dm.load("grasp", obj=obj)
    first = env.reset()
    assert np.array_equal(first.observation["cloud"], nxt["cloud"].numpy())
    ts = env.step(q)
    assert ts.last() and ts.discount == 0.0 and ts.reward == nxt["reward"].item() == 1.0
    for key in ("penetration_mm", "displacement_mm", "status", "episode", "object_id"):
        assert np.array_equal(ts.observation[key], nxt[key].numpy(), equal_nan=True), key
    check_env_specs(DMControlWrapper(dm.load("grasp", obj=obj)))
