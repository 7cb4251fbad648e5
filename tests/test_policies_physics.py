"""The physics-aware training terms: their closed forms on a sphere, and their place in the loss."""

import numpy as np
import pytest
import torch

from harness.api import hand_description, load_grasp_file, resolve_object
from policies.common.kinematics import HandKinematics
from policies.grasp.data import GraspData, asset_cloud
from policies.grasp.grasp_diffusion import DiffusionConfig, GraspDiffusion
from policies.grasp.physics_loss import PhysicsLoss


def test_penetration_and_contact_follow_a_spheres_closed_form(known_good):
    fk = HandKinematics(hand_description("shadow", 512))
    sphere = resolve_object("sphere_05")
    r = sphere.parts[0].size[0]
    terms = PhysicsLoss(fk, asset_cloud(sphere, 2048)[None], t_max=10, w_pen=1.0, w_contact=1.0)
    q = torch.as_tensor(np.array(load_grasp_file(known_good).qpos[:4]))
    pushed = q.clone()
    pushed[:, :3] *= 0.6  # the hand moved toward the centre: into the sphere
    for g in (q, pushed):
        pen, contact = terms.terms(g, torch.zeros(len(g), dtype=torch.long))
        pts, _ = fk.surface(g)
        exact_pen = torch.relu(r - pts.norm(dim=-1)).sum(-1)
        tips = [pts[:, a:b] for a, b in terms.tip_slices]
        exact_contact = sum((p.norm(dim=-1) - r).abs().min(dim=1).values for p in tips)
        assert torch.allclose(pen, exact_pen, rtol=0.03, atol=1e-3), (pen, exact_pen)  # m, summed over points
        assert torch.allclose(contact, exact_contact, atol=1.5e-3 * len(tips)), (contact, exact_contact)  # cloud spacing
    assert (terms.terms(pushed, torch.zeros(4, dtype=torch.long))[0] > 0.01).all()


def test_the_physics_terms_add_to_the_eps_loss_and_reach_the_denoiser(known_good):
    data = GraspData.load(known_good, 256)
    cfg = DiffusionConfig(width=32, tokens=8, layers=1, heads=2, T=20, n_points=256)
    hand = hand_description("shadow", 128)
    model = GraspDiffusion(cfg, "shadow", data.grasps.mean(0).numpy(), data.grasps.std(0).numpy(), hand.joint_limits)
    terms = PhysicsLoss(HandKinematics(hand, dtype=torch.float32), data.clouds, t_max=20, w_pen=10.0, w_contact=10.0)
    chosen = torch.tensor([1])  # the batch holds the second object only: its rows index the batch's clouds
    rows = data.object_index == 1
    args = (data.grasps[rows][:16], torch.zeros(int(rows.sum()), dtype=torch.long)[:16], data.clouds[chosen])
    plain = model.loss(*args, torch.Generator().manual_seed(0))
    both = model.loss(*args, torch.Generator().manual_seed(0), physics=terms.for_batch(chosen))
    g = model.output_map(data.grasps[rows][:16])
    assert both > plain  # same draws (t_max = T: every row counts), positive terms added
    head = model.denoiser.parameters().__next__()
    grad, = torch.autograd.grad(both - plain, head)
    assert grad.abs().sum() > 0
    # the batch's object is the second cloud's, not the first's
    on_1, on_0 = terms(g, torch.ones(len(g), dtype=torch.long)), terms(g, torch.zeros(len(g), dtype=torch.long))
    assert torch.isclose(terms.for_batch(chosen)(g, torch.zeros(len(g), dtype=torch.long)), on_1) and on_0 != on_1


def test_turned_batches_are_measured_turned_back(known_good):
    from policies.grasp.frames import ambiguities, apply

    data = GraspData.load(known_good, 256).in_principal_frames()
    terms = PhysicsLoss(HandKinematics(hand_description("shadow", 128)), data.clouds, 20, 1.0, 1.0)
    g = data.grasps[data.object_index == 0][:6].double()
    M = ambiguities(data.clouds[0])[-1]
    assert not torch.allclose(M, torch.eye(3, dtype=M.dtype))
    index = torch.zeros(len(g), dtype=torch.long)
    straight = terms.for_batch(torch.tensor([0]))(g, index)
    turned = terms.for_batch(torch.tensor([0]), M[None])(apply(M, grasps=g), index)
    assert torch.allclose(straight, turned, rtol=1e-6)


def test_a_principal_frame_model_trains_with_the_physics_terms_and_resumes(known_good, tmp_path):
    from policies.common import checkpoint
    from policies.grasp.train import train

    cfg = DiffusionConfig(width=32, tokens=8, layers=1, heads=2, T=20, n_points=256, frame="principal")
    physics = {"t_max": 10, "w_pen": 1.0, "w_contact": 0.5, "points": 64}
    full = train(known_good, tmp_path / "full.pt", cfg, steps=6, batch=8, progress=False, physics=physics)
    train(known_good, tmp_path / "cut.pt", cfg, steps=3, batch=8, save_every=3, progress=False, physics=physics)
    cut = train(known_good, tmp_path / "cut.pt", cfg, steps=6, batch=8, progress=False, physics=physics)
    assert full["last_loss"] == cut["last_loss"]  # the turned batches and the terms repeat on a resume
    ck = checkpoint.load(tmp_path / "full.pt", "grasp-diffusion")
    assert ck["options"]["physics"] == physics
    with pytest.raises(checkpoint.CheckpointError, match="other options"):
        train(known_good, tmp_path / "full.pt", cfg, steps=8, batch=8, progress=False)  # without the terms
