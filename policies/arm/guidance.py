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
points above the table (the table is the plane).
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
    def __init__(self, kin: ArmKinematics, cloud: np.ndarray, n_points: int = 512, margin: float = 0.02,
                 above_table_m: float = 0.005):
        pts = torch.as_tensor(np.asarray(cloud, np.float32)[np.asarray(cloud)[:, 2] > above_table_m])
        self.kin, self.margin = kin, margin
        self.points = pts[farthest_points(pts, min(n_points, len(pts)))] if len(pts) else torch.zeros(0, 3)
        self.radius = kin.sphere_radius.to(torch.float32)

    def __call__(self, q: torch.Tensor) -> torch.Tensor:
        """phi_o (B,) of trajectories q (B, n, 7)."""
        B, n, _ = q.shape
        c = self.kin.spheres(q.reshape(B * n, 7)).to(q.dtype)  # (Bn, S, 3)
        reach = self.radius + self.margin
        cost = torch.relu(reach - c[..., 2]) ** 2
        if len(self.points):
            d = torch.cdist(c.reshape(-1, 3), self.points).min(-1).values.reshape(c.shape[:2])
            cost = cost + torch.relu(reach - d) ** 2
        return cost.reshape(B, -1).sum(-1)
