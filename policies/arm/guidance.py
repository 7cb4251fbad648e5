"""The arm planner's guidance: the planning objectives phi_p and the collision cost phi_o.

Planning objectives (to be maximised) of a trajectory's free frames tau_1 .. tau_n (joints,
rad) and the goal G, with d_i = max(||G - tau_i||_1, ``D_MIN``) (the floor keeps exp(1/d)
finite at the goal; the clipped step does the rest):

    exp_inv_sum    sum_i exp(1 / d_i)      (the paper's)
    neg_l1_sum     -sum_i d_i
    neg_l1_last    -d_n
    exp_inv_last   exp(1 / d_n)
    neg_l1_min     -min_i d_i

Collision cost (to be minimised): the arm as spheres (``ArmKinematics``) at each free frame,
against the scene's point cloud and the table plane z = 0,

    phi_o = sum_frames sum_spheres relu(r_s + margin - dist(c_s, cloud))^2 + relu(r_s + margin - z_s)^2,

with dist the distance to the nearest of ``n_points`` farthest-point samples of the cloud's
points above the table (the table is the plane); its gradient in closed form
(``SphereCollision``).
"""

from __future__ import annotations

from typing import Callable

import numpy as np
import torch

from policies.common.kinematics import ArmKinematics
from policies.common.networks import farthest_points

D_MIN = 0.1  # rad, L1 over the 7 joints


def _d(tau: torch.Tensor, goal: torch.Tensor) -> torch.Tensor:
    return (goal[:, None] - tau).abs().sum(-1).clamp_min(D_MIN)  # (B, n)


OBJECTIVES: dict[str, Callable[[torch.Tensor, torch.Tensor], torch.Tensor]] = {
    "exp_inv_sum": lambda tau, g: torch.exp(1.0 / _d(tau, g)).sum(-1),
    "neg_l1_sum": lambda tau, g: -_d(tau, g).sum(-1),
    "neg_l1_last": lambda tau, g: -_d(tau, g)[:, -1],
    "exp_inv_last": lambda tau, g: torch.exp(1.0 / _d(tau, g)[:, -1]),
    "neg_l1_min": lambda tau, g: -_d(tau, g).min(-1).values,
}


def objective(name: str) -> Callable[[torch.Tensor, torch.Tensor], torch.Tensor]:
    """phi_p(tau (B, n, 7), goal (B, 7)) -> (B,), to be maximised."""
    if name not in OBJECTIVES:
        raise ValueError(f"unknown planning objective {name!r}; use {', '.join(OBJECTIVES)}")
    return OBJECTIVES[name]


class SphereCollision:
    """phi_o of trajectories against one scene's cloud, with its gradient in closed form.

    For a sphere centre c_s and a hinge j among its body's ancestors (world axis a_j through
    o_j), dc_s/dq_j = a_j x (c_s - o_j), so with g_s = dphi_o/dc_s

        dphi_o/dq_j = a_j . sum_s [(c_s - o_j) x g_s],

    g_s = -2 relu(reach - z_s) e_z - 2 relu(reach - d_s) (c_s - v_s) / d_s, v_s the nearest
    cloud point (found without a gradient, as min over the points is piecewise that one).
    One FK pass without autograd gives the value and the gradient (``value_and_grad``);
    calling the object returns the value with that gradient attached for autograd.
    """

    def __init__(self, kin: ArmKinematics, cloud: np.ndarray, n_points: int = 512, margin: float = 0.02,
                 above_table_m: float = 0.005):
        pts = torch.as_tensor(np.asarray(cloud, np.float32)[np.asarray(cloud)[:, 2] > above_table_m])
        self.kin, self.margin = kin, margin
        self.points = pts[farthest_points(pts, min(n_points, len(pts)))] if len(pts) else torch.zeros(0, 3)
        self.radius = kin.sphere_radius.to(torch.float32)
        self._joint_slot, axis, anchor, moves = kin.hinges()
        self._axis, self._anchor, self._moves = axis.float(), anchor.float(), moves.float()

    @torch.no_grad()
    def value_and_grad(self, q: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """phi_o (B,) and dphi_o/dq (B, n, 7) of trajectories q (B, n, 7)."""
        B, n, J = q.shape
        ps, Rs = self.kin.bodies_world(q.reshape(B * n, J))
        ps, Rs = ps.float(), Rs.float()
        c = self.kin.spheres_at(ps, Rs)  # (Bn, S, 3)
        reach = self.radius + self.margin
        low = torch.relu(reach - c[..., 2])
        cost = low ** 2
        g = torch.zeros_like(c)
        g[..., 2] = -2 * low
        if len(self.points):
            flat = c.reshape(-1, 3)
            v = flat - self.points[torch.cdist(flat, self.points).argmin(-1)]
            d = v.norm(dim=-1).clamp_min(1e-9)
            near = torch.relu(reach.repeat(B * n) - d)
            cost = cost + (near ** 2).reshape(c.shape[:2])
            g = g + (-2 * near / d)[:, None].mul(v).reshape(c.shape)
        j = self._joint_slot
        a = (Rs[:, j] @ self._axis[None, :, :, None])[..., 0]  # (Bn, J, 3)
        o = ps[:, j] + (Rs[:, j] @ self._anchor[None, :, :, None])[..., 0]
        moment = torch.einsum("bsk,sj->bjk", torch.cross(c, g, dim=-1), self._moves)
        force = torch.einsum("bsk,sj->bjk", g, self._moves)
        grad = (a * (moment - torch.cross(o, force, dim=-1))).sum(-1)
        return cost.reshape(B, -1).sum(-1).to(q.dtype), grad.reshape(B, n, J).to(q.dtype)

    def __call__(self, q: torch.Tensor) -> torch.Tensor:
        """phi_o (B,) of trajectories q (B, n, 7), differentiable in q."""
        return _WithGrad.apply(q, self)


class _WithGrad(torch.autograd.Function):
    @staticmethod
    def forward(ctx, q: torch.Tensor, cost: SphereCollision) -> torch.Tensor:
        value, grad = cost.value_and_grad(q.detach())
        ctx.save_for_backward(grad)
        return value

    @staticmethod
    def backward(ctx, out: torch.Tensor):
        grad, = ctx.saved_tensors
        return out[:, None, None] * grad, None
