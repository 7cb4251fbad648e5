"""A tiny grasp diffusion model trains, overfits one object, saves, resumes and reloads."""

import numpy as np
import pytest
import torch
from conftest import write_grasps

from harness.api import load_grasp_file
from policies.common import checkpoint
from policies.grasp.data import object_cloud
from policies.grasp.grasp_diffusion import DiffusionConfig
from policies.grasp.models import KIND, build
from policies.grasp.train import train

TINY = DiffusionConfig(width=32, tokens=8, layers=1, heads=2, T=20, n_points=256)


@pytest.fixture(scope="module")
def one_object(known_good, tmp_path_factory):
    gf = load_grasp_file(known_good)
    rows = [q for q, o in zip(gf.qpos, gf.objects) if o == "box_00"]
    return write_grasps(tmp_path_factory.mktemp("one") / "box.npz", rows, ["box_00"] * len(rows), "shadow")


def _nearest(samples, train, std):
    d = ((samples[:, None, :] - train[None]) / std).norm(dim=-1)
    return d.min(1).values


def test_a_tiny_model_overfits_one_objects_grasps(one_object, tmp_path):
    rep = train(one_object, tmp_path / "m.pt", TINY, steps=400, minutes=2, batch=32, lr=3e-3, progress=False)
    assert rep["steps"] == 400
    ck = checkpoint.load(tmp_path / "m.pt", KIND, "shadow")
    model = build(ck)
    losses = ck["losses"]
    assert np.mean(losses[-50:]) < 0.5 * np.mean(losses[:50])
    train_g = torch.as_tensor(np.asarray(load_grasp_file(one_object).qpos), dtype=torch.float32)
    cloud = object_cloud("box_00", TINY.n_points)
    samples = model.sample(cloud, 16, torch.Generator().manual_seed(0))
    assert samples.shape == (16, 33)
    near = _nearest(samples, train_g, model.std)
    untrained = build(ck | {"model": type(model)(TINY, "shadow", model.mean.numpy(), model.std.numpy(),
                                                  model.limits.numpy()).state_dict()})
    far = _nearest(untrained.sample(cloud, 16, torch.Generator().manual_seed(0)), train_g, model.std)
    assert near.median() < 0.5 * far.median()  # samples land near the grasps it was trained on
    again = build(checkpoint.load(tmp_path / "m.pt", KIND)).sample(cloud, 16, torch.Generator().manual_seed(0))
    assert torch.equal(samples, again)  # the same seed gives the same samples after a reload
    R = torch.stack([samples[:, 3:6], samples[:, 6:9]], -1)
    assert torch.allclose(R.transpose(1, 2) @ R, torch.eye(2).expand(16, 2, 2), atol=1e-5)  # rot6d orthonormal
    lim = model.limits
    assert ((samples[:, 9:] >= lim[:, 0] - 1e-6) & (samples[:, 9:] <= lim[:, 1] + 1e-6)).all()


def test_a_killed_run_resumes_to_the_same_weights(one_object, tmp_path):
    train(one_object, tmp_path / "full.pt", TINY, steps=60, batch=8, progress=False)
    train(one_object, tmp_path / "cut.pt", TINY, steps=25, batch=8, save_every=10, progress=False)
    train(one_object, tmp_path / "cut.pt", TINY, steps=60, batch=8, progress=False)  # resumes at 25
    a, b = checkpoint.load(tmp_path / "full.pt", KIND), checkpoint.load(tmp_path / "cut.pt", KIND)
    assert b["step"] == 60 and a["losses"] == b["losses"]
    assert all(torch.equal(a["model"][k], b["model"][k]) for k in a["model"])
    assert len((tmp_path / "cut.log.csv").read_text().splitlines()) == 61


def test_weight_averaging_and_rate_decay_resume_and_ship_the_average(one_object, tmp_path, monkeypatch):
    opts = dict(steps=30, batch=8, progress=False, lr=1e-2, lr_decay="cosine", ema=0.9)
    train(one_object, tmp_path / "full.pt", TINY, **opts)
    with pytest.raises(checkpoint.CheckpointError, match="other options"):
        train(one_object, tmp_path / "full.pt", TINY, **opts | {"ema": 0.5})
    real_save = checkpoint.save

    def killed_after_first_save(path, payload):
        real_save(path, payload)
        raise KeyboardInterrupt  # the run dies right after its step-12 checkpoint

    monkeypatch.setattr(checkpoint, "save", killed_after_first_save)
    with pytest.raises(KeyboardInterrupt):
        train(one_object, tmp_path / "cut.pt", TINY, save_every=12, **opts)
    monkeypatch.setattr(checkpoint, "save", real_save)
    assert checkpoint.load(tmp_path / "cut.pt", KIND)["step"] == 12
    train(one_object, tmp_path / "cut.pt", TINY, **opts)
    a, b = checkpoint.load(tmp_path / "full.pt", KIND), checkpoint.load(tmp_path / "cut.pt", KIND)
    assert a["losses"] == b["losses"] and a["ema_n"] == b["ema_n"] == 30
    for k in a["model"]:
        assert torch.equal(a["model"][k], b["model"][k]) and torch.equal(a["raw_model"][k], b["raw_model"][k])
    # the average is not the last weights, and ship keeps the average as the sampled model
    name = next(k for k in a["model"] if k.endswith(".weight"))
    assert not torch.equal(a["model"][name], a["raw_model"][name])
    kept = checkpoint.ship(tmp_path / "full.pt", tmp_path / "s.pt", KIND)
    assert "raw_model" not in kept and torch.equal(kept["model"][name], a["model"][name])


def test_the_average_and_the_rate_follow_their_closed_forms(one_object, tmp_path):
    # d = 0.9 over 2 steps: w_ema = 0.9 w_1 + 0.1 w_2 (the first update copies w_1)
    train(one_object, tmp_path / "one.pt", TINY, steps=1, batch=8, progress=False, lr=1e-2, ema=0.9)
    train(one_object, tmp_path / "two.pt", TINY, steps=2, batch=8, progress=False, lr=1e-2, ema=0.9)
    one, two = checkpoint.load(tmp_path / "one.pt", KIND), checkpoint.load(tmp_path / "two.pt", KIND)
    for k, v in two["model"].items():
        if v.dtype.is_floating_point:
            want = 0.9 * one["raw_model"][k] + 0.1 * two["raw_model"][k]
            assert torch.allclose(v, want, atol=1e-6), k
    # the cosine rate at the last of 4 steps (k = 3): lr (1 + cos(3 pi / 4)) / 2
    train(one_object, tmp_path / "lr.pt", TINY, steps=4, batch=8, progress=False, lr=1e-2, lr_decay="cosine")
    rate = checkpoint.load(tmp_path / "lr.pt", KIND)["optimizer"]["param_groups"][0]["lr"]
    assert rate == pytest.approx(1e-2 * (1 + np.cos(3 * np.pi / 4)) / 2, rel=1e-12)


def test_bad_checkpoints_fail_in_one_line(one_object, tmp_path):
    train(one_object, tmp_path / "m.pt", TINY, steps=2, batch=4, progress=False)
    with pytest.raises(checkpoint.CheckpointError, match="for hand 'shadow', not 'panda-gripper'"):
        checkpoint.load(tmp_path / "m.pt", KIND, "panda-gripper")
    with pytest.raises(checkpoint.CheckpointError, match="holds a 'grasp-diffusion' model, not 'grasp-cvae'"):
        checkpoint.load(tmp_path / "m.pt", "grasp-cvae")
    raw = (tmp_path / "m.pt").read_bytes()
    (tmp_path / "bad.pt").write_bytes(raw[: len(raw) // 2])
    with pytest.raises(checkpoint.CheckpointError, match="cannot be read") as e:
        checkpoint.load(tmp_path / "bad.pt", KIND)
    assert "\n" not in str(e.value)
    old = checkpoint.load(tmp_path / "m.pt", KIND)
    old.pop("options"), old.pop("version")
    checkpoint.save(tmp_path / "old.pt", old)  # a checkpoint from before the options were recorded
    with pytest.raises(checkpoint.CheckpointError, match="other options"):
        train(one_object, tmp_path / "old.pt", TINY, steps=4, batch=4, progress=False, ema=0.9)
    with pytest.raises(checkpoint.CheckpointError, match="other data or another configuration"):
        train(one_object, tmp_path / "m.pt", DiffusionConfig(width=16, tokens=8, layers=1, heads=2, T=20,
                                                              n_points=256), steps=4, progress=False)


def test_a_shipped_checkpoint_samples_like_the_trained_one_and_is_smaller(one_object, tmp_path):
    from policies.grasp.generate import DiffusionGenerator

    train(one_object, tmp_path / "m.pt", TINY, steps=20, batch=8, progress=False)
    kept = checkpoint.ship(tmp_path / "m.pt", tmp_path / "s.pt", KIND)
    assert "optimizer" not in kept and kept["command"] == checkpoint.load(tmp_path / "m.pt", KIND)["command"]
    assert (tmp_path / "s.pt").stat().st_size < (tmp_path / "m.pt").stat().st_size
    a = DiffusionGenerator(str(tmp_path / "m.pt")).generate("box_00", 4, seed=3)
    b = DiffusionGenerator(str(tmp_path / "s.pt")).generate("box_00", 4, seed=3)
    assert np.array_equal(a, b)


def test_the_cvae_trains_and_samples_valid_grasps_with_and_without_adaptation(one_object, tmp_path):
    from harness.api import hand_description, resolve_object
    from policies.common.kinematics import HandKinematics
    from policies.grasp.cvae import CVAEConfig
    from policies.grasp.guidance import PenetrationCost

    cfg = CVAEConfig(width=32, tokens=8, latent=8, hidden=64, n_points=256)
    train(one_object, tmp_path / "c.pt", cfg, steps=300, batch=32, lr=3e-3, progress=False)
    ck = checkpoint.load(tmp_path / "c.pt", "grasp-cvae", "shadow")
    model = build(ck)
    assert np.mean(ck["losses"][-50:]) < 0.5 * np.mean(ck["losses"][:50])
    cloud = object_cloud("box_00", cfg.n_points)
    plain = model.sample(cloud, 8, torch.Generator().manual_seed(0))
    cost = PenetrationCost(resolve_object("box_00"), HandKinematics(hand_description("shadow")))
    adapted = model.sample(cloud, 8, torch.Generator().manual_seed(0), cost=cost, tta_steps=30, tta_lr=2e-3)
    assert cost(adapted.double()).mean() <= cost(plain.double()).mean()
    lim = model.limits
    assert ((adapted[:, 9:] >= lim[:, 0] - 1e-6) & (adapted[:, 9:] <= lim[:, 1] + 1e-6)).all()


@pytest.fixture(scope="module")
def tiny_ckpt(one_object, tmp_path_factory):
    path = tmp_path_factory.mktemp("ck") / "tiny.pt"
    train(one_object, path, TINY, steps=150, batch=16, lr=3e-3, progress=False)
    return path


def test_grasp_gen_writes_files_grasp_eval_scores_and_repeats_with_a_seed(tiny_ckpt, one_object, tmp_path, capsys):
    import json

    from harness.api import evaluate_file, get_protocol
    from harness.cli import main

    base = ["grasp-gen", "--checkpoint", str(tiny_ckpt), "--objects", "box_00,union_03", "--n-per-object", "3",
            "--guidance", "0"]
    assert main(base + ["--out", str(tmp_path / "a.npz")]) == 0
    assert main(base + ["--out", str(tmp_path / "b.npz")]) == 0
    a, b = np.load(tmp_path / "a.npz"), np.load(tmp_path / "b.npz")
    assert np.array_equal(a["qpos"], b["qpos"]) and a["qpos"].shape == (6, 33)
    s = evaluate_file(tmp_path / "a.npz", tmp_path / "ev", get_protocol(), progress=False)
    assert s["n_grasps"] == 6 and s["n_invalid"] == 0  # every sample is a valid grasp vector
    assert main(base[:-1] + ["5", "--ddim", "--steps", "5", "--out", str(tmp_path / "g.npz")]) == 0  # guided, DDIM
    out = capsys.readouterr().out
    report = json.loads(out[out.rindex("{\n"):])
    assert report["n_grasps"] == 6 and report["samples_per_s"] > 0
    assert main(["grasp-gen", "--generator", "copy", "--train", str(one_object), "--objects", "box_00",
                 "--n-per-object", "2", "--out", str(tmp_path / "c.npz")]) == 0
    assert main(["grasp-gen", "--checkpoint", str(tmp_path / "nope.pt"), "--out", str(tmp_path / "x.npz")]) == 2


def test_the_generator_module_fills_a_batched_grasp_env(tiny_ckpt):
    from harness.envs import GeneratorModule, GraspEnv
    from policies.grasp.generate import DiffusionGenerator

    env = GraspEnv(objects=["box_00", "union_03"], batch_size=(4,))
    module = GeneratorModule(DiffusionGenerator(str(tiny_ckpt)))
    td = module(env.reset())
    assert td["action"].shape == (4, 33)
    nxt = env.step(td)["next"]
    assert nxt["reward"].shape == (4, 1) and nxt["status"].shape == (4,)
    assert env.action_spec.is_in(td["action"])  # the GraspEnv contract: in spec, batched
    roll = env.rollout(1, module)
    assert roll.batch_size == (4, 1) and roll["next", "reward"].shape == (4, 1, 1)
    env.set_seed(0)
    first = module(env.reset())["action"]
    env.set_seed(0)
    assert torch.equal(module(env.reset())["action"], first)  # the same episodes give the same grasps


def test_the_generator_module_reads_the_observed_cloud_and_nothing_else(tiny_ckpt):
    """The module's grasps are ``generate_from_cloud`` of the observation: a turned cloud turns
    the result, and a cloud without normals or an exact cost without the object fail in one line."""
    from harness.envs import GeneratorModule, GraspEnv
    from policies.grasp.generate import DiffusionGenerator

    gen = DiffusionGenerator(str(tiny_ckpt), ddim_steps=5)
    env = GraspEnv(objects=["box_00"], batch_size=(2,))
    td = env.reset()
    action = GeneratorModule(gen)(td.clone())["action"].numpy()
    seed = int(td["episode"].reshape(-1).min())
    cloud = td["cloud"][0]
    assert np.allclose(action, gen.generate_from_cloud(cloud, 2, seed=seed), atol=1e-6)
    turned = cloud.clone()
    turned[:, [0, 1, 3, 4]] = torch.stack([-cloud[:, 1], cloud[:, 0], -cloud[:, 4], cloud[:, 3]], -1)  # 90 deg about z
    assert not np.allclose(gen.generate_from_cloud(turned, 2, seed=seed), action, atol=1e-3)
    with pytest.raises(ValueError, match=r"\(N, 6\)"):
        gen.generate_from_cloud(cloud[:, :3], 2)
    bad = td.clone()
    bad["cloud"] = td["cloud"][..., :3]
    with pytest.raises(ValueError, match="normals"):
        GeneratorModule(gen)(bad)
    exact = DiffusionGenerator(str(tiny_ckpt), ddim_steps=5, guidance=1.0, penetration="exact")
    with pytest.raises(ValueError, match="pass the object"):
        exact.generate_from_cloud(cloud, 2)
