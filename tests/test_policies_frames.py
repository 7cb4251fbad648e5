"""The principal frame, a model that works in it, and the generator's rank and refine steps."""

import numpy as np
import pytest
import torch

from harness.api import resolve_object
from policies.common import checkpoint
from policies.grasp.data import asset_cloud
from policies.grasp.frames import Frame
from policies.grasp.grasp_diffusion import DiffusionConfig
from policies.grasp.models import build
from policies.grasp.train import train

TINY_PRINCIPAL = DiffusionConfig(width=32, tokens=8, layers=1, heads=2, T=20, n_points=256, frame="principal")


def _turn(q: np.ndarray):
    """A rotation Q (from a quaternion) and a shift s; maps clouds and grasps by hand."""
    q = q / np.linalg.norm(q)
    w, x, y, z = q
    Q = torch.tensor([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                      [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                      [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]], dtype=torch.float64)
    s = torch.tensor([0.02, -0.01, 0.03], dtype=torch.float64)
    cloud = lambda c: torch.cat([c[:, :3] @ Q.T + s, c[:, 3:6] @ Q.T], 1)  # noqa: E731
    grasp = lambda g: torch.cat([g[:, :3] @ Q.T + s, g[:, 3:6] @ Q.T, g[:, 6:9] @ Q.T, g[:, 9:]], 1)  # noqa: E731
    return cloud, grasp


def test_the_principal_frame_of_a_turned_and_moved_object_sees_the_same_cloud_and_grasps():
    cloud = asset_cloud(resolve_object("union_03"), 1024).double()
    turn_cloud, turn_grasp = _turn(np.array([0.3, -0.5, 0.8, 0.1]))
    f, f_turned = Frame.of(cloud), Frame.of(turn_cloud(cloud))
    assert torch.allclose(f.R.T @ f.R, torch.eye(3, dtype=torch.float64)) and torch.det(f.R) > 0.999
    assert torch.allclose(f_turned.cloud_in(turn_cloud(cloud)), f.cloud_in(cloud), atol=1e-9)
    g = torch.randn(5, 33, dtype=torch.float64)
    assert torch.allclose(f_turned.grasp_in(turn_grasp(g)), f.grasp_in(g), atol=1e-9)
    assert torch.allclose(f.grasp_out(f.grasp_in(g)), g, atol=1e-12)


def test_grasps_and_clouds_map_into_the_frame_alike():
    """The hand's surface (forward kinematics) of a grasp mapped into the frame is the hand's
    surface mapped into it as points; and an augmented batch keeps every hand point's depth."""
    from harness.api import hand_description
    from policies.common.kinematics import HandKinematics
    from policies.grasp.frames import ambiguities, apply
    from policies.grasp.guidance import CloudDepth

    fk = HandKinematics(hand_description("shadow", 256))
    cloud = asset_cloud(resolve_object("union_03"), 1024).double()
    f = Frame.of(cloud)
    g = torch.as_tensor(np.random.default_rng(0).normal(size=(3, 33)))
    g[:, :3] *= 0.05
    pts, _ = fk.surface(g)
    mapped, _ = fk.surface(f.grasp_in(g))
    assert torch.allclose(mapped, torch.stack([f.cloud_in(p) for p in pts]), atol=1e-9)
    local, local_g = f.cloud_in(cloud), f.grasp_in(g)
    depth = CloudDepth(local)(fk.surface(local_g)[0])
    for M in ambiguities(local):
        assert abs(torch.det(M) - 1) < 1e-12
        turned = CloudDepth(apply(M, cloud=local))(fk.surface(apply(M, grasps=local_g))[0])
        assert torch.allclose(turned, depth, atol=1e-9)


def test_the_training_data_in_principal_frames_is_each_objects_frame(known_good):
    from policies.grasp.data import GraspData

    data = GraspData.load(known_good, 256)
    local = data.in_principal_frames()
    for k in range(len(data.objects)):
        f, rows = Frame.of(data.clouds[k]), data.object_index == k
        assert torch.allclose(f.grasp_out(local.grasps[rows].double()), data.grasps[rows].double(), atol=1e-5)
        assert torch.allclose(local.clouds[k], f.cloud_in(data.clouds[k].double()).float(), atol=1e-6)
        assert torch.equal(local.ambiguities[k][0], torch.eye(3, dtype=torch.float64))
    stats = local.augmented_grasps()
    assert len(stats) == sum(int((data.object_index == k).sum()) * len(a) for k, a in enumerate(local.ambiguities))
    assert stats[:, :3].mean(0).abs().max() < 1e-6  # sign flips centre the translations


def test_a_principal_frame_model_samples_turned_grasps_for_a_turned_object(known_good, tmp_path):
    path = tmp_path / "p.pt"
    train(known_good, path, TINY_PRINCIPAL, steps=3, batch=8, progress=False)
    model = build(checkpoint.load(path, "grasp-diffusion"))
    assert model.config.frame == "principal"
    cloud = asset_cloud(resolve_object("union_03"), 256).double()
    turn_cloud, turn_grasp = _turn(np.array([0.9, 0.2, -0.3, 0.4]))
    a = model.sample(cloud.float(), 6, torch.Generator().manual_seed(1)).double()
    b = model.sample(turn_cloud(cloud).float(), 6, torch.Generator().manual_seed(1)).double()
    assert torch.allclose(b, turn_grasp(a), atol=2e-4), (b - turn_grasp(a)).abs().max()
    assert Frame.of(cloud).grasp_in(a)[:, :3].abs().max() <= 0.5 + 1e-5  # the clip box holds in the frame


@pytest.fixture(scope="module")
def tiny_generator_ckpt(known_good, tmp_path_factory):
    path = tmp_path_factory.mktemp("rank") / "m.pt"
    train(known_good, path, DiffusionConfig(width=32, tokens=8, layers=1, heads=2, T=20, n_points=256),
          steps=60, batch=16, lr=3e-3, progress=False)
    return path


def test_ranking_and_refinement_lower_the_cloud_cost(tiny_generator_ckpt):
    from policies.grasp.generate import DiffusionGenerator

    kw = dict(penetration="cloud", attraction=1.0, guide_points=256)
    plain = DiffusionGenerator(str(tiny_generator_ckpt), **kw)
    cost = DiffusionGenerator(str(tiny_generator_ckpt), rank=2, **kw)._cost(resolve_object("box_00"),
                                                                          asset_cloud(resolve_object("box_00"), 256))
    mean_cost = lambda gen: float(cost(torch.as_tensor(gen.generate("box_00", 8, seed=3))).mean())  # noqa: E731
    base = mean_cost(plain)
    ranked = mean_cost(DiffusionGenerator(str(tiny_generator_ckpt), rank=4, **kw))
    refined = mean_cost(DiffusionGenerator(str(tiny_generator_ckpt), refine_steps=30, refine_lr=2e-3, **kw))
    assert ranked < 0.9 * base and refined < 0.9 * base, (base, ranked, refined)
    again = DiffusionGenerator(str(tiny_generator_ckpt), rank=4, refine_steps=5, **kw)
    assert np.array_equal(again.generate("box_00", 4, seed=2), again.generate("box_00", 4, seed=2))
    with pytest.raises(ValueError, match="rank 0 must be at least 1"):
        DiffusionGenerator(str(tiny_generator_ckpt), rank=0)
