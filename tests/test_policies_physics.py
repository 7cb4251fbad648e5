"""The physics-aware training terms: their closed forms on a sphere, and their place in the loss."""

import numpy as np
import torch

from harness.api import hand_description, load_grasp_file, resolve_object
from policies.data import GraspData, asset_cloud
from policies.grasp_diffusion import DiffusionConfig, GraspDiffusion
from policies.kinematics import HandKinematics
from policies.physics_loss import PhysicsLoss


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
    objects = torch.arange(len(data.objects))
    args = (data.grasps[:16], data.object_index[:16], data.clouds)
    plain = model.loss(*args, torch.Generator().manual_seed(0))
    both = model.loss(*args, torch.Generator().manual_seed(0), physics=terms, objects=objects)
    assert both > plain  # same draws (t_max = T: every row counts), positive terms added
    head = model.denoiser.parameters().__next__()
    grad, = torch.autograd.grad(both - plain, head)
    assert grad.abs().sum() > 0
