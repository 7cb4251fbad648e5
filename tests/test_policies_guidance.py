"""The guidance cost measures the benchmark's penetration, and a guided step lowers it."""

import numpy as np
import torch

from harness.api import hand_description, load_grasp_file, resolve_object
from harness.sim.hands import SHADOW
from harness.sim.scene import scene_for
from policies.common.kinematics import HandKinematics
from policies.grasp.guidance import ObjectDepth, PenetrationCost


def _penetrating(known_good):
    gf = load_grasp_file(known_good)
    q = np.array(gf.qpos)
    q[:, :3] *= 0.85  # every hand moved toward its object's centre
    return q, gf.objects


def test_the_cost_sees_the_benchmarks_deepest_point(known_good):
    fk = HandKinematics(hand_description("shadow"))
    q, objects = _penetrating(known_good)
    for g, obj in zip(q, objects):
        scene, data = scene_for(SHADOW, obj)
        scene.set_grasp(data, g)
        pts, _ = fk.surface(torch.as_tensor(g[None]))
        deepest = torch.relu(ObjectDepth(resolve_object(obj))(pts)).max().item()
        assert abs(deepest * 1000 - scene.penetration_mm(data)) < 1e-4  # mm


def _descend(cost, g):
    """One normalised gradient step of 1e-3 on ``cost`` from grasp ``g``: (start, step, cost)."""
    x = torch.tensor(g[None], requires_grad=True)
    phi = cost(x)
    grad, = torch.autograd.grad(phi.sum(), x)
    return x.detach(), x.detach() - 1e-3 * grad / grad.norm(), phi.item()


def test_a_guidance_step_lowers_the_penetration(known_good):
    fk = HandKinematics(hand_description("shadow"))
    q, objects = _penetrating(known_good)
    for g, obj in zip(q[:4], objects[:4]):
        cost = PenetrationCost(resolve_object(obj), fk)
        _, step, phi = _descend(cost, g)
        assert phi > 0
        assert cost(step).item() < phi


def test_self_penetration_matches_mujocos_capsule_distances_and_a_step_lowers_it():
    import mujoco

    from policies.grasp.guidance import SelfPenetration

    desc = hand_description("shadow")
    fk = HandKinematics(desc)
    cost = SelfPenetration(fk, k=21)
    m, d = desc.model, mujoco.MjData(desc.model)
    rng = np.random.default_rng(0)
    lo, hi = desc.joint_limits.T
    seen = 0
    for _ in range(30):
        q = rng.uniform(lo, hi)
        d.qpos[m.jnt_qposadr[desc.joint_ids]] = q
        mujoco.mj_kinematics(m, d)
        ids = [desc.geoms[i].geom_id for i in cost.index]
        per_pair = np.array([max(0.0, -mujoco.mj_geomDistance(m, d, ids[a], ids[b], 0.05, None))
                             for a, b in cost.pairs.tolist()])
        ref = per_pair.sum()
        g = torch.as_tensor(np.concatenate([[0, 0, 0, 1, 0, 0, 0, 1, 0], q])[None])
        ours = cost(g).item()
        # the axis sampling's error only: at most 0.3 mm per overlapping pair (21 samples a capsule)
        assert abs(ours - ref) <= 3e-4 * max(1, (per_pair > 0).sum()) + 1e-9
        seen += ref > 0
        if ref > 1e-3:
            x = g.clone().requires_grad_(True)
            grad, = torch.autograd.grad(cost(x).sum(), x)
            assert cost(x.detach() - 1e-3 * grad / grad.norm()).item() < ours
    assert seen >= 5  # random configurations do overlap fingers


def test_surface_attraction_is_the_fingertips_distance_to_the_object():
    from policies.grasp.data import object_cloud
    from policies.grasp.guidance import SurfaceAttraction

    fk = HandKinematics(hand_description("shadow"))
    cloud = object_cloud("box_00", 2048)
    g = torch.as_tensor(np.concatenate([[0.3, 0, 0, 1, 0, 0, 0, 1, 0], hand_description("shadow").flat_pose])[None])
    far, near = SurfaceAttraction(cloud, fk)(g).item(), SurfaceAttraction(cloud, fk)(g * torch.tensor(
        [0.5] * 3 + [1] * 30, dtype=g.dtype)).item()
    assert far > 5 * 0.1 and near < far  # five tips, each at least 10 cm away when the hand is 30 cm off


def test_the_cloud_depth_of_a_sphere_is_its_closed_form():
    from policies.grasp.data import asset_cloud
    from policies.grasp.guidance import CloudDepth

    r = resolve_object("sphere_05").parts[0].size[0]
    depth = CloudDepth(asset_cloud(resolve_object("sphere_05"), 2048))
    rng = np.random.default_rng(0)
    u = rng.normal(size=(200, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    want = rng.uniform(-0.2 * r, 0.5 * r, 200)  # outside to halfway in
    p = torch.as_tensor(u * (r - want)[:, None])
    got = depth(p[None])[0].numpy()
    spacing = np.sqrt(4 * np.pi * r * r / 2048)  # mean distance between samples
    assert np.abs(got - want).max() < spacing * spacing / r + 1e-4  # a tangent plane's sag over a spacing
    assert np.array_equal(got > 0, want > 0)


def test_the_cloud_penetration_is_the_metrics_up_to_the_cloud(known_good):
    """On hands pushed into their objects: the deepest point the cloud sees against the
    benchmark's exact metric, and every hand point's depth against the exact depth."""
    from policies.grasp.data import asset_cloud
    from policies.grasp.guidance import CloudDepth

    fk = HandKinematics(hand_description("shadow"))
    q, objects = _penetrating(known_good)
    deepest_gap, point_gap = [], []
    for g, obj in zip(q, objects):
        scene, data = scene_for(SHADOW, obj)
        scene.set_grasp(data, g)
        pts, _ = fk.surface(torch.as_tensor(g[None]))
        cloud = CloudDepth(asset_cloud(resolve_object(obj), 2048))(pts)
        exact = ObjectDepth(resolve_object(obj))(pts)
        deepest_gap.append(abs(torch.relu(cloud).max().item() * 1000 - scene.penetration_mm(data)))
        inside = (exact > 0) | (cloud > 0)
        point_gap.append(((cloud - exact)[inside].abs() * 1000).numpy())
    gaps = np.concatenate(point_gap)
    assert np.mean(deepest_gap) < 0.5 and max(deepest_gap) < 2.0, deepest_gap  # mm
    assert np.percentile(gaps, 90) < 0.5, np.percentile(gaps, 90)


def test_a_cloud_guided_step_lowers_cloud_and_exact_penetration(known_good):
    from policies.grasp.data import asset_cloud
    from policies.grasp.guidance import CloudPenetrationCost

    fk = HandKinematics(hand_description("shadow"))
    q, objects = _penetrating(known_good)
    for g, obj in zip(q[:4], objects[:4]):
        cost = CloudPenetrationCost(asset_cloud(resolve_object(obj), 2048), fk)
        exact = PenetrationCost(resolve_object(obj), fk)
        x, step, phi = _descend(cost, g)
        assert phi > 0
        assert cost(step).item() < phi and exact(step).item() < exact(x).item()
