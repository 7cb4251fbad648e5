"""DexGraspBench's analytic force-closure metrics, from contact points and normals.

Input: k contacts, positions p_i (k, 3) and unit normals n_i (k, 3) pointing from the hand
into the object, and the friction coefficient mu (DexGraspBench: half the simulation's, 0.3).

    contact frame   t1 = n(e_y - (e_y . n) n), or from e_z when |n . e_y| > 0.99;  t2 = n x t1
    positions       p~_i = (p_i - p_mean) / (mean_i |p_i - p_mean| + 1e-6)
    grasp matrix    G_i (6 x 3) = [[n, t1, t2], [p~ x n, p~ x t1, p~ x t2]]: a force f given in
                    the contact frame (normal first) is the wrench G_i f

    q1    Ferrari-Canny's epsilon: the distance from the origin to the boundary of the convex
          hull of the cone-edge wrenches G_i (1, mu sin a_k, mu cos a_k), a_k = 2 pi k / 8, and
          the origin; 0 without force closure (the origin then lies on the boundary) or when
          the hull is degenerate. DexGraspBench reports 2 - q1 (``q1_metric``); here q1 itself
          is reported, larger is better.
    dfc   | sum_i [n_i; p~_i x n_i] |: the net wrench of unit normal forces (DexGraspNet's
          E_fc is its square, with raw positions); 0 is balanced, lower is better.
    tdg   for 1,000 unit force directions u = [d; 0] (seeded): each contact takes the point
          f_i of its friction cone (axis e_x, height 1, radius mu) that DexGraspBench's rule
          picks for v = n(G_i^T u) (see ``_cone_point``), and tdg = mean_u (1 - cos(W, u)) with
          W = sum_i G_i f_i: how far the best wrench the contacts offer turns from the asked
          one; in [0, 2], lower is better.

    qp_dfc, qp   the best wrench the contacts can exert, as a QP: each contact has 6 weights
          x >= 0 with sum <= 1 and all of them sum to >= 1; a contact's weights give, in its frame,
          the normal force sum(x), friction mu (x0 - x1) along t1 and mu (x2 - x3) along t2, and
          torsion mu_t (x4 - x5) about n; with raw positions r_i = p_i - p_mean, the wrench is
          A x. The error is min |A x + g|: qp_dfc with g = 0 (can the contacts balance?), qp the
          mean over the six g = 0.1 (+-e_x, +-e_y, +-e_z) (can they resist a small push?). Solved
          by DAQP (a dense active-set QP solver, mink's); an error of 1 where it finds no solution,
          as DexGraspBench does.

With no contact every metric is ``NO_CONTACT`` (2.0), DexGraspBench's value for it: for q1 that
is 2 - 0, the worst; for the others an out-of-range mark.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import ConvexHull

N_CONE_EDGES = 8
N_TDG_DIRECTIONS = 1000
NO_CONTACT = 2.0
_EPS = 1e-6


def contact_frames(normals: np.ndarray) -> np.ndarray:
    """(k, 3, 3): for each unit normal n the columns n, t1, t2 (see the module)."""
    n = np.asarray(normals, float)
    a = np.where((np.abs(n[:, 1]) > 0.99)[:, None], [0.0, 0.0, 1.0], [0.0, 1.0, 0.0])
    t1 = a - np.einsum("ij,ij->i", a, n)[:, None] * n
    t1 /= np.maximum(np.linalg.norm(t1, axis=1, keepdims=True), 1e-12)
    return np.stack([n, t1, np.cross(n, t1)], axis=2)


def normalized_positions(points: np.ndarray) -> np.ndarray:
    p = np.asarray(points, float)
    c = p - p.mean(axis=0)
    return c / (np.linalg.norm(c, axis=1).mean() + _EPS)


def grasp_matrices(points: np.ndarray, normals: np.ndarray) -> np.ndarray:
    """(k, 6, 3): G_i, whose columns are the wrenches of unit forces along n, t1, t2."""
    frames = contact_frames(normals)  # (k, 3 [xyz], 3 [n t1 t2])
    p = normalized_positions(points)
    torques = np.cross(p[:, :, None], frames, axis=1)
    return np.concatenate([frames, torques], axis=1)


def cone_edges(mu: float, n_edges: int = N_CONE_EDGES) -> np.ndarray:
    """(n_edges, 3): the cone's edges in the contact frame, (1, mu sin a_k, mu cos a_k)."""
    a = 2 * np.pi * np.arange(n_edges) / n_edges
    return np.stack([np.ones_like(a), mu * np.sin(a), mu * np.cos(a)], axis=1)


def q1(points: np.ndarray, normals: np.ndarray, mu: float, n_edges: int = N_CONE_EDGES) -> float:
    """Ferrari-Canny's epsilon of the contacts (see the module); NO_CONTACT's 0 without any."""
    if len(points) == 0:
        return 0.0
    G = grasp_matrices(points, normals)
    w = np.einsum("kij,ej->kei", G, cone_edges(mu, n_edges)).reshape(-1, 6)
    try:
        hull = ConvexHull(np.vstack([w, np.zeros(6)]))
    except Exception:  # noqa: BLE001 - qhull refuses a flat set: no force closure
        return 0.0
    a, b = hull.equations[:, :6], hull.equations[:, 6]
    return float(np.min(np.abs(b) / np.linalg.norm(a, axis=1)))


def dfc(points: np.ndarray, normals: np.ndarray) -> float:
    """| sum_i [n_i; p~_i x n_i] | (see the module); NO_CONTACT without contacts."""
    if len(points) == 0:
        return NO_CONTACT
    return float(np.linalg.norm(grasp_matrices(points, normals)[:, :, 0].sum(axis=0)))


def _cone_point(v: np.ndarray, mu: float) -> np.ndarray:
    """DexGraspBench's point of the cone (axis e_x, height 1, radius mu) for unit directions
    v (..., 3), with a = the angle of v from e_x and b = arctan(mu):
        a <= b         e_x + v_perp / max(v_x, cos(b) / 2): v itself, scaled to height 1
        b < a <= pi/2  e_x + mu n(v_perp): the rim point toward v
        a > pi/2       the rim point shrunk by |v_perp| / (|v_perp| + 2 mu |v_x|)"""
    proj = v[..., 0]
    perp = v.copy()
    perp[..., 0] = 0.0
    perp_n = np.linalg.norm(perp, axis=-1)
    alpha = np.arccos(np.clip(proj, -1.0, 1.0))
    beta = np.arctan(mu)
    ex = np.zeros_like(v)
    ex[..., 0] = 1.0
    inside = ex + perp / np.clip(proj, np.cos(beta) / 2, 100.0)[..., None]
    rim = ex + mu * perp / np.maximum(perp_n, 1e-12)[..., None]
    shrink = perp_n / np.maximum(perp_n - 2 * mu * np.clip(proj, -100.0, 0.0), 1e-12)
    return np.where((alpha <= beta)[..., None], inside,
                    np.where((alpha <= np.pi / 2)[..., None], rim, shrink[..., None] * rim))


def tdg_directions(n: int = N_TDG_DIRECTIONS, seed: int = 0) -> np.ndarray:
    d = np.random.default_rng(seed).normal(size=(n, 3))
    return d / np.linalg.norm(d, axis=1, keepdims=True)


def tdg(points: np.ndarray, normals: np.ndarray, mu: float, directions: np.ndarray | None = None) -> float:
    """mean_u (1 - cos(W(u), u)) over unit force ``directions`` (default: 1,000, seed 0)."""
    if len(points) == 0:
        return NO_CONTACT
    d = tdg_directions() if directions is None else np.asarray(directions, float)
    u = np.concatenate([d, np.zeros_like(d)], axis=1)  # (U, 6)
    G = grasp_matrices(points, normals)  # (k, 6, 3)
    v = np.einsum("kij,ui->ukj", G, u)  # G_i^T u: (U, k, 3)
    v /= np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-12)
    W = np.einsum("kij,ukj->ui", G, _cone_point(v, mu))  # (U, 6)
    cos = np.einsum("ui,ui->u", W, u) / np.maximum(np.linalg.norm(W, axis=1), 1e-12)
    return float(np.mean(1.0 - cos))


def _wrench_map(points: np.ndarray, normals: np.ndarray, mu: float, mu_t: float) -> np.ndarray:
    """(6, 6k): the wrench of the QP's weights (see the module)."""
    E = np.zeros((6, 6))
    E[0, :] = 1.0
    E[1, :2], E[2, 2:4], E[3, 4:] = [mu, -mu], [mu, -mu], [mu_t, -mu_t]
    frames = contact_frames(normals)
    r = np.asarray(points, float) - np.mean(points, axis=0)
    blocks = []
    for ri, F in zip(r, frames):
        G = np.zeros((6, 6))
        G[:3, :3] = F
        G[3:, :3] = np.cross(ri[:, None], F, axis=0)
        G[3:, 3:] = F
        blocks.append(G @ E)
    return np.hstack(blocks)


def _qp_error(A: np.ndarray, g: np.ndarray) -> float:
    import daqp

    n = A.shape[1]
    k = n // 6
    C = np.vstack([np.kron(np.eye(k), np.ones((1, 6))), np.ones((1, n))])  # per-contact sums, the total
    upper = np.concatenate([np.ones(n), np.ones(k), [1e30]])
    lower = np.concatenate([np.zeros(n), np.full(k, -1e30), [1.0]])
    x, _, flag, _ = daqp.solve(A.T @ A, A.T @ g, C, upper, lower, np.zeros(len(upper), dtype=np.int32))
    if flag < 1:
        return 1.0
    return float(np.linalg.norm(A @ np.asarray(x) + g))


def qp_dfc(points: np.ndarray, normals: np.ndarray, mu: float, mu_t: float) -> float:
    """min |A x| over the QP's weights: the wrench the contacts leave unbalanced."""
    if len(points) == 0:
        return NO_CONTACT
    return _qp_error(_wrench_map(points, normals, mu, mu_t), np.zeros(6))


def qp(points: np.ndarray, normals: np.ndarray, mu: float, mu_t: float, push: float = 0.1) -> float:
    """The mean of min |A x + g| over the six pushes g = ``push`` (+-e_x, +-e_y, +-e_z), in units
    of the unit total normal force."""
    if len(points) == 0:
        return NO_CONTACT
    A = _wrench_map(points, normals, mu, mu_t)
    return float(np.mean([_qp_error(A, np.concatenate([push * s * e, np.zeros(3)]))
                          for e in np.eye(3) for s in (1.0, -1.0)]))
