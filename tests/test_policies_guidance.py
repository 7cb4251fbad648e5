"""The guidance cost measures the benchmark's penetration, and a guided step lowers it."""

import numpy as np
import torch

from harness.api import hand_description, load_grasp_file, resolve_object
from harness.grasp.evaluate import scene_for
from policies.guidance import ObjectDepth, PenetrationCost
from policies.kinematics import HandKinematics


def _penetrating(known_good):
    gf = load_grasp_file(known_good)
    q = np.array(gf.qpos)
    q[:, :3] *= 0.85  # every hand moved toward its object's centre
    return q, gf.objects


def test_the_cost_sees_the_benchmarks_deepest_point(known_good):
    fk = HandKinematics(hand_description("shadow"))
    q, objects = _penetrating(known_good)
    for g, obj in zip(q, objects):
        scene, data = scene_for("shadow", obj)
        scene.set_grasp(data, g)
        pts, _ = fk.surface(torch.as_tensor(g[None]))
        deepest = torch.relu(ObjectDepth(resolve_object(obj))(pts)).max().item()
        assert abs(deepest * 1000 - scene.penetration_mm(data)) < 1e-4  # mm


def test_a_guidance_step_lowers_the_penetration(known_good):
    fk = HandKinematics(hand_description("shadow"))
    q, objects = _penetrating(known_good)
    for g, obj in zip(q[:4], objects[:4]):
        cost = PenetrationCost(resolve_object(obj), fk)
        x = torch.tensor(g[None], requires_grad=True)
        phi = cost(x)
        assert phi.item() > 0
        grad, = torch.autograd.grad(phi.sum(), x)
        step = x.detach() - 1e-3 * grad / grad.norm()
        assert cost(step).item() < phi.item()
