"""DexGraspBench's contact and force-closure metrics against independent references: closed
forms, a brute-force hull, a quadrature of TDG's expectation, and distances worked out from
the geoms' shapes."""

import itertools

import numpy as np
import trimesh
from scipy.integrate import quad

from harness.grasp import force_closure as fc
from harness.grasp.analysis import analysis_metrics
from harness.sim.hands import SHADOW
from harness.sim.scene import scene_for

MU = 0.3
R = 0.03


def brute_force_epsilon(points: np.ndarray) -> float:
    """The distance from the origin to the boundary of conv(points) in 6-D, by trying every
    hyperplane through six of the points and keeping those with all points on one side."""
    combos = np.array(list(itertools.combinations(range(len(points)), 6)))
    X = points[combos]  # (M, 6, 6)
    A = np.concatenate([X, -np.ones((len(combos), 6, 1))], axis=2)  # a.x - b = 0 for each point
    _, S, Vt = np.linalg.svd(A)
    ok = S[:, -1] > 1e-9  # six affinely independent points
    v = Vt[ok, -1]
    a, b = v[:, :6], v[:, 6]
    norm = np.linalg.norm(a, axis=1)
    side = points @ a.T - b  # (n, M)
    tol = 1e-9 * norm
    supporting = (side.max(axis=0) <= tol) | (side.min(axis=0) >= -tol)
    return float(np.min(np.abs(b[supporting]) / norm[supporting]))


def _ring(k: int):
    a = 2 * np.pi * np.arange(k) / k
    p = R * np.stack([np.cos(a), np.sin(a), np.zeros(k)], 1)
    return p, -p / R  # normals from the hand into the sphere


def test_q1_equals_a_brute_force_hull_and_vanishes_without_force_closure():
    p, n = _ring(3)  # three contacts at 120 degrees on a sphere's equator
    pt = (p - p.mean(0)) / (np.linalg.norm(p - p.mean(0), axis=1).mean() + 1e-6)
    w = []
    for pi, ni in zip(pt, n):  # the 8 cone edges n + mu (sin a t1 + cos a t2), t1 from e_y
        t1 = np.array([0.0, 1, 0]) - ni[1] * ni
        t1 /= np.linalg.norm(t1)
        for a in 2 * np.pi * np.arange(8) / 8:
            f = ni + MU * (np.sin(a) * t1 + np.cos(a) * np.cross(ni, t1))
            w.append(np.concatenate([f, np.cross(pi, f)]))
    ref = brute_force_epsilon(np.vstack([w, np.zeros(6)]))
    assert ref > 0.05 and abs(fc.q1(p, n, MU) - ref) < 1e-9
    assert fc.q1(p, n, 0.6) > fc.q1(p, n, MU)  # more friction, a larger ball of wrenches
    anti = np.array([[-R, 0, 0], [R, 0, 0]]), np.array([[1.0, 0, 0], [-1.0, 0, 0]])
    assert fc.q1(*anti, MU) == 0.0  # no torque about the contact axis without torsional friction
    assert fc.q1(anti[0][:1], anti[1][:1], MU) == 0.0  # one contact pushes one way only
    assert fc.q1(np.zeros((0, 3)), np.zeros((0, 3)), MU) == 0.0


def test_dfc_closed_forms():
    assert fc.dfc(*_ring(3)) < 1e-12  # balanced
    assert fc.dfc(np.array([[-R, 0, 0], [R, 0, 0]]), np.array([[1.0, 0, 0], [-1.0, 0, 0]])) < 1e-12
    assert abs(fc.dfc(np.array([[R, 0, 0.0]]), np.array([[-1.0, 0, 0]])) - 1.0) < 1e-12  # one unit push
    # contacts at 90 degrees: the forces add to -(e_x + e_y), the torques about the centroid cancel
    p = np.array([[R, 0, 0], [0, R, 0.0]])
    assert abs(fc.dfc(p, -p / R) - np.sqrt(2)) < 1e-9
    assert fc.dfc(np.zeros((0, 3)), np.zeros((0, 3))) == fc.NO_CONTACT


def test_qp_closed_forms():
    """One contact pushes with unit normal force (its weights sum to 1, and must sum to >= 1)
    and cannot pull: balancing leaves 1; against pushes of 0.5 it leaves 1.5 along its normal,
    0.5 against it, and sqrt(1 + 0.2^2) across it, where friction takes mu = 0.3 of the 0.5.
    Two opposed contacts balance, and resist every push of 0.1, exactly."""
    one = np.array([[R, 0, 0.0]]), np.array([[-1.0, 0, 0]])
    assert abs(fc.qp_dfc(*one, MU, 0.01) - 1.0) < 1e-6
    assert abs(fc.qp(*one, MU, 0.01, push=0.5) - (1.5 + 0.5 + 4 * np.hypot(1.0, 0.2)) / 6) < 1e-6
    anti = np.array([[-R, 0, 0], [R, 0, 0]]), np.array([[1.0, 0, 0], [-1.0, 0, 0]])
    assert fc.qp_dfc(*anti, MU, 0.01) < 1e-6 and fc.qp(*anti, MU, 0.01) < 1e-5
    assert fc.qp(np.zeros((0, 3)), np.zeros((0, 3)), MU, 0.01) == fc.NO_CONTACT


def _antipodal_tdg() -> float:
    """E over uniform unit d of 1 - cos(W, [d; 0]) for contacts at -/+ R e_x pushing inward,
    with DexGraspBench's cone rule written out in the world frame; by symmetry about x it is
    half the integral over c = d_x in [-1, 1]."""
    k = R / (R + 1e-6)
    beta = np.arctan(MU)
    ex = np.array([1.0, 0, 0])

    def force(n, c, s, perp):
        proj = c if n[0] > 0 else -c  # v . n
        if proj >= np.cos(beta):
            return n * 1.0 + perp / proj
        rim = n + MU * perp / s
        return rim if proj >= 0 else s / (s + 2 * MU * abs(proj)) * rim

    def one_minus_cos(c):
        s = np.sqrt(max(1 - c * c, 1e-15))
        d, perp = np.array([c, s, 0.0]), np.array([0.0, s, 0.0])
        f1, f2 = force(ex, c, s, perp), force(-ex, c, s, perp)
        W = np.concatenate([f1 + f2, k * np.cross(ex, f2 - f1)])
        return 1 - (f1 + f2) @ d / np.linalg.norm(W)

    cb = np.cos(beta)
    return 0.5 * quad(one_minus_cos, -1, 1, points=[-cb, 0.0, cb], limit=200)[0]


def test_tdg_matches_its_expectation_for_an_antipodal_pair():
    p, n = np.array([[-R, 0, 0], [R, 0, 0]]), np.array([[1.0, 0, 0], [-1.0, 0, 0]])
    expected = _antipodal_tdg()
    assert 0.01 < expected < 1.0
    assert abs(fc.tdg(p, n, MU) - expected) < 0.03  # 1,000 seeded directions
    assert abs(fc.tdg(p, n, MU, fc.tdg_directions(40000, seed=3)) - expected) < 0.005
    assert fc.tdg(p, n, MU) == fc.tdg(p, n, MU)  # seeded: the same row twice
    assert fc.tdg(*_ring(3), MU) < fc.tdg(p[:1], n[:1], MU)  # a single contact resists far less


def _plane_distances(scene, d, face_y):
    """Each hand geom's distance to the half-space y <= face_y, from its shape: a capsule's
    lowest end minus its radius, a box's lowest corner."""
    m = scene.model
    out = {}
    for g in scene.hand_geoms:
        pos, Rm, size = d.geom_xpos[g], d.geom_xmat[g].reshape(3, 3), m.geom_size[g]
        if int(m.geom_type[g]) == 3:  # capsule
            ends = pos + np.array([-1, 1])[:, None] * (Rm[:, 2] * size[1])
            out[g] = ends[:, 1].min() - size[0] - face_y
        else:  # box
            corners = pos + (np.array(list(itertools.product([-1, 1], repeat=3))) * size[:3]) @ Rm.T
            out[g] = corners[:, 1].min() - face_y
    return out


def test_contact_metrics_equal_the_geoms_distances_to_a_plate(tmp_path):
    pieces = tmp_path / "plate" / "urdf" / "meshes"
    pieces.mkdir(parents=True)
    trimesh.creation.box(extents=[0.4, 0.02, 0.4]).export(pieces / "convex_piece_000.obj")  # face at y = 0.01
    scene, d = scene_for(SHADOW, str(pieces))
    g = np.zeros(33)
    g[3:9] = [1, 0, 0, 0, 1, 0]  # the palm's front (-y) faces the plate
    g[:3] = [0, 0.1, -0.09]
    scene.set_grasp(d, g)
    palm = scene.model.body("robot0:palm").id
    palm_geoms = [x for x in scene.hand_geoms if scene.model.geom_bodyid[x] == palm]
    g[1] -= min(_plane_distances(scene, d, 0.01)[x] for x in palm_geoms) - 0.0005  # the palm 0.5 mm away
    scene.set_grasp(d, g)
    dist = _plane_distances(scene, d, 0.01)
    m, hand = scene.model, scene.hand

    def body_dist(body):
        return min((v for x, v in dist.items() if m.geom_bodyid[x] == m.body(body).id), default=np.inf)

    d_f = np.array([min(0.01, min(body_dist(b) for b in finger)) for finger in hand.fingers])
    touching = sum(abs(body_dist(b)) < 0.002 for b in hand.contact_bodies)
    tips = sum(abs(body_dist(b)) <= 0.005 for b in hand.tip_bodies)  # the thumb, 6.6 mm inside, is not one
    got = analysis_metrics(scene, g)
    assert 4 <= touching < len(hand.contact_bodies) and tips >= 3 and d_f.min() < 0  # something to count
    assert got["contact_num"] == touching
    assert abs(got["contact_dist_mm"] - np.maximum(d_f, 0).mean() * 1000) < 1e-3
    assert abs(got["contact_consis_mm"] - (d_f.max() - d_f.min()) * 1000) < 1e-3
    assert got["fc_contacts"] == tips
    assert abs(got["dfc"] - tips) < 1e-3  # equal normals: |sum n_i| = k, the torques about the centroid cancel
    assert got["q1"] == 0.0  # every push from one side
    g[1] += 0.5  # half a metre away: nothing within the margin
    far = analysis_metrics(scene, g)
    assert far["contact_num"] == 0 and far["contact_dist_mm"] == 10.0 and far["contact_consis_mm"] == 0.0
    assert far["q1"] == 0.0 and far["fc_contacts"] == 0
    assert far["tdg"] == far["dfc"] == far["qp"] == far["qp_dfc"] == fc.NO_CONTACT
