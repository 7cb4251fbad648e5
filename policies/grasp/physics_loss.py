"""Physics-aware training terms on the denoiser's predicted x_0 (the idea of DexGrasp Anything,
CVPR 2025), read from the training objects' clouds alone.

At a step whose noise level is low (t < ``t_max``), the model's estimate of the clean grasp is

    x_0_hat = (x_t - sqrt(1 - abar_t) eps_hat) / sqrt(abar_t),   g_hat = decode(x_0_hat),

and two costs of g_hat's hand surface points p_i (``HandKinematics.surface``) join the eps loss:

    penetration  sum_i max(0, depth_cloud(p_i))                         [m]
    contact      sum over fingertip geoms of min_i |p_i - nearest cloud point|   [m] (SurfaceAttraction)

with depth_cloud the gap below the nearest of the tangent planes at the 8 nearest cloud points
(``policies.grasp.guidance.CloudDepth``). Each is averaged over the low-noise rows of the batch and
weighted: loss = eps_loss + w_pen penetration + w_contact contact. The clouds are the model
frame's (principal-frame data brings principal-frame clouds); a batch whose objects were turned
by one of their frame's ambiguities (``GraspData.augment``) passes those rotations to
``for_batch``, which turns g_hat back before measuring.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from policies.common.kinematics import HandKinematics
from policies.grasp.guidance import CloudDepth, SurfaceAttraction


class PhysicsLoss:
    def __init__(self, fk: HandKinematics, clouds: torch.Tensor, t_max: int, w_pen: float, w_contact: float):
        self.fk, self.t_max, self.w_pen, self.w_contact = fk, t_max, w_pen, w_contact
        self.depths = [CloudDepth(c, dtype=fk.dtype) for c in clouds]
        self.contacts = [SurfaceAttraction(c, fk) for c in clouds]
        self.tip_slices = self.contacts[0].slices if self.contacts else []

    def terms(self, grasps: torch.Tensor, objects: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Penetration and contact (B,) of grasps (B, D), row b on training object ``objects[b]``."""
        pts, _ = self.fk.surface(grasps)
        pen = torch.zeros(len(grasps), dtype=pts.dtype)
        contact = torch.zeros(len(grasps), dtype=pts.dtype)
        for k in objects.unique().tolist():
            rows = objects == k
            pen[rows] = torch.relu(self.depths[k](pts[rows])).sum(-1)
            contact[rows] = self.contacts[k].of_points(pts[rows])
        return pen, contact

    def __call__(self, grasps: torch.Tensor, objects: torch.Tensor) -> torch.Tensor:
        if len(grasps) == 0:
            return torch.zeros((), dtype=self.fk.dtype)
        pen, contact = self.terms(grasps, objects)
        return (self.w_pen * pen + self.w_contact * contact).mean()

    def for_batch(self, chosen: torch.Tensor, rotations: torch.Tensor | None = None) -> "BatchPhysics":
        """The terms for one batch: its objects ``chosen`` (K,) (indices into the clouds this
        was built on) and the rotations (K, 3, 3) its objects were turned by, if any."""
        return BatchPhysics(self, chosen, rotations)


@dataclass
class BatchPhysics:
    terms: PhysicsLoss
    chosen: torch.Tensor
    rotations: torch.Tensor | None = None

    @property
    def t_max(self) -> int:
        return self.terms.t_max

    def __call__(self, grasps: torch.Tensor, index: torch.Tensor) -> torch.Tensor:
        """The weighted terms of grasps (B, D), row b on the batch's object ``index[b]``."""
        if self.rotations is not None:  # p -> M^T p, row-wise: p @ M
            M = self.rotations[index].to(grasps.dtype)
            turn = lambda v: torch.einsum("bi,bij->bj", v, M)  # noqa: E731
            grasps = torch.cat([turn(grasps[:, :3]), turn(grasps[:, 3:6]), turn(grasps[:, 6:9]), grasps[:, 9:]], 1)
        return self.terms(grasps, self.chosen[index])
