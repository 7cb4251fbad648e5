"""The checkpoints shipped in the repository: small, loadable with weights_only, documented."""

import json

import pytest
import torch

from policies.common import checkpoint
from policies.grasp.generate import DiffusionGenerator
from policies.shipped import FILES, ROOT, default_checkpoint, defaults, guidance_settings, settings

pytestmark = pytest.mark.skipif(not all((ROOT / f).exists() for f in FILES.values()),
                                reason="no shipped checkpoints in this checkout")


def test_the_shipped_checkpoints_fit_the_budget_and_load_with_weights_only():
    total = 0
    for generator, kind in (("diffusion", "grasp-diffusion"), ("cvae", "grasp-cvae")):
        path = default_checkpoint(generator)
        total += (ROOT / FILES[generator]).stat().st_size
        ck = torch.load(path, map_location="cpu", weights_only=True)
        assert ck["kind"] == kind and ck["hand"] == "shadow"
        # the command as it was run; the module is policies.grasp.train since policies/ was ordered by role
        assert ck["command"].startswith(("python -m policies.train", "python -m policies.grasp.train"))
        assert "optimizer" not in ck
        assert ck["mean"].shape == (33,) and (ck["std"] > 0).all()
        checkpoint.load(path, kind, "shadow")
    assert total <= 15e6  # the budget: 15 MB


def test_the_tuned_settings_say_how_they_were_chosen():
    d = defaults()
    assert d["diffusion"]["guidance"] > 0 and "tune_generators.py" in d["diffusion"]["tuned_by"]
    assert d["cvae"]["tta_steps"] > 0
    json.dumps(d)


def test_the_shipped_diffusion_model_samples_valid_deterministic_grasps():
    from harness.api import hand_description
    from policies.grasp.generate import DiffusionGenerator

    gen = DiffusionGenerator(default_checkpoint("diffusion"), ddim_steps=10, **settings("diffusion"))
    a, b = gen.generate("box_04", 4, seed=5), gen.generate("box_04", 4, seed=5)
    assert (a == b).all() and a.shape == (4, 33)
    lo, hi = hand_description("shadow").joint_limits.T
    assert ((a[:, 9:] >= lo - 1e-6) & (a[:, 9:] <= hi + 1e-6)).all()
    R = torch.as_tensor(a[:, 3:9]).view(4, 2, 3)
    assert torch.allclose(R @ R.transpose(1, 2), torch.eye(2, dtype=R.dtype).expand(4, 2, 2), atol=1e-5)


def test_the_shipped_factories_score_through_grasp_eval(tmp_path):
    from harness.cli import main

    out = tmp_path / "ev"
    assert main(["grasp-eval", "--policy", "cvae", "--objects", "box_04", "--n-per-object", "2",
                 "--out", str(out), "--quiet"]) == 0
    s = json.loads((out / "summary.json").read_text())
    assert s["n_grasps"] == 2 and s["n_invalid"] == 0


def test_the_shipped_guided_step_lowers_the_penetration_of_penetrating_grasps(known_good):
    import numpy as np

    from harness.api import load_grasp_file, resolve_object
    from policies.common.diffusion import _guided_shift
    from policies.grasp.data import object_cloud

    gen = DiffusionGenerator(default_checkpoint("diffusion"), **guidance_settings())
    gf = load_grasp_file(known_good)
    q = np.array(gf.qpos)
    q[:, 12:] = np.minimum(q[:, 12:] * 1.3, gen.model.limits[3:, 1].numpy())  # fingers closed into the object
    lowered = 0
    for g, obj in list(zip(q, gf.objects))[:4]:
        guide = gen._guidance(resolve_object(obj), object_cloud(obj, gen.model.config.n_points))
        x = gen.model.normalise(torch.as_tensor(g[None], dtype=torch.float32))
        t = torch.zeros(1, dtype=torch.long)
        before = guide.phi(x, t).item()
        shift = _guided_shift(guide, x, t, torch.ones(1, 1))
        assert (shift[:, :11] == 0).all()  # root pose and wrist untouched, as the shipped setting says
        if before > 0:
            assert guide.phi(x + shift, t).item() < before
            lowered += 1
    assert lowered >= 2  # the closed fingers do penetrate


def test_the_shipped_diffusion_model_beats_its_architecture_with_random_weights(tmp_path):
    """A broken or untrained checkpoint keeps shapes, limits and determinism (the output map
    guarantees them), so only scoring tells: 2 test objects x 8 grasps under strict."""
    from harness.api import write_grasps
    from harness.grasp.evaluate import evaluate_file
    from harness.grasp.protocol import get_protocol

    rates = {}
    for label in ("shipped", "random"):  # the guided sampler alone: ranking and refinement would lift random weights
        gen = DiffusionGenerator(default_checkpoint("diffusion"), **guidance_settings())
        if label == "random":
            torch.manual_seed(0)
            for m in gen.model.modules():
                if hasattr(m, "reset_parameters"):
                    m.reset_parameters()
        path = write_grasps(gen, ["box_04", "sphere_05"], 8, tmp_path / f"{label}.npz", seed=0)["out"]
        s = evaluate_file(path, tmp_path / f"ev_{label}", get_protocol("strict"), workers=1, progress=False)
        assert s["n_grasps"] == 16 and s["n_invalid"] == 0
        rates[label] = s["success_rate"]
    assert rates["shipped"] - rates["random"] >= 0.30, rates


def test_cloud_guided_sampling_lowers_penetration(tmp_path):
    """Guidance from the observed cloud alone (``penetration="cloud"``) against none, on 2
    training objects x 8, measured by the exact depth of the hand's deepest point."""
    import numpy as np

    from harness.api import hand_description, resolve_object
    from policies.common.kinematics import HandKinematics
    from policies.grasp.guidance import ObjectDepth

    fk = HandKinematics(hand_description("shadow"))
    mean_mm = {}
    for label, kw in (("unguided", {"guidance": 0.0}), ("cloud", {"penetration": "cloud"})):
        gen = DiffusionGenerator(default_checkpoint("diffusion"), **(guidance_settings() | kw))
        deepest = []
        for obj in ("box_00", "union_00"):
            pts, _ = fk.surface(torch.as_tensor(gen.generate(obj, 8, seed=1)))
            deepest.append(torch.relu(ObjectDepth(resolve_object(obj))(pts)).max(-1).values.numpy() * 1000)
        mean_mm[label] = float(np.mean(np.concatenate(deepest)))
    assert mean_mm["cloud"] < 0.7 * mean_mm["unguided"], mean_mm
