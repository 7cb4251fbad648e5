"""The object's principal frame, read from its point cloud alone.

A cloud's frame (R, c): c is the mean of its points, the columns of R are the eigenvectors
of their covariance, largest variance first. Each of the first two axes a is signed so that
the third moment sum_i ((p_i - c) . a)^3 is not negative (the heavier tail on the positive
side), and the third is a_1 x a_2, so R is a rotation. A grasp (translation t, rot6d columns
r_1 r_2, joints q) in the object frame becomes, in the principal frame,

    t' = R^T (t - c),   r_k' = R^T r_k,   q' = q,

which is linear in the grasp vector, and points and normals map by p' = R^T (p - c) and
n' = R^T n. A model that works in this frame sees every object in one orientation, whatever
the pose the object's author gave it.

The frame is only as well defined as the cloud makes it: a third moment near zero leaves an
axis's sign to the sample, and near-equal eigenvalues leave the order of their axes to it, so
another sample of the same surface (a scan, or the environment's denser cloud) can land in a
frame turned by a half or a quarter turn. ``ambiguities`` lists the rotations M that map the
frame into the other frames a sample could give: the four sign patterns with det +1 always,
and with them the swaps of consecutive axes whose eigenvalues lie within ``EIGEN_RATIO``. A
model is trained with one of them drawn at random per object and batch (``apply``), so it
does not depend on which one a sample picks.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import torch

EIGEN_RATIO = 0.8  # consecutive axes whose variances are closer than this ratio may swap


@dataclass(frozen=True)
class Frame:
    R: torch.Tensor  # (3, 3) columns: the principal axes, in the object frame
    c: torch.Tensor  # (3,) the cloud's centroid, in the object frame

    @classmethod
    def of(cls, cloud: torch.Tensor) -> "Frame":
        """The principal frame of an (N, >=3) cloud, xyz first (computed in float64)."""
        p = cloud[:, :3].double()
        c = p.mean(0)
        x = p - c
        _, vecs = torch.linalg.eigh(x.T @ x / len(x))
        axes = vecs.flip(-1)  # largest variance first
        skew = ((x @ axes[:, :2]) ** 3).sum(0)
        a1, a2 = (axes[:, k] * (1.0 if skew[k] >= 0 else -1.0) for k in range(2))
        return cls(torch.stack([a1, a2, torch.linalg.cross(a1, a2)], 1), c)

    def cloud_in(self, cloud: torch.Tensor) -> torch.Tensor:
        """Points (and normals, if the cloud has them) in this frame."""
        return apply(self.R.T, cloud=torch.cat([cloud[:, :3] - self.c.to(cloud.dtype), cloud[:, 3:]], 1))

    def grasp_in(self, g: torch.Tensor) -> torch.Tensor:
        """Grasps (B, D) from the object frame into this frame."""
        return apply(self.R.T, grasps=torch.cat([g[:, :3] - self.c.to(g.dtype), g[:, 3:]], 1))

    def grasp_out(self, g: torch.Tensor) -> torch.Tensor:
        """Grasps (B, D) from this frame back into the object frame (differentiable)."""
        out = apply(self.R, grasps=g)
        return torch.cat([out[:, :3] + self.c.to(g.dtype), out[:, 3:]], 1)


def ambiguities(cloud: torch.Tensor) -> torch.Tensor:
    """(A, 3, 3) rotations M (in the principal frame, identity first) between the frames other
    samples of the cloud's surface may give: S P with S a sign pattern, P the identity or an
    allowed permutation of the axes, det = +1."""
    p = cloud[:, :3].double()
    x = p - p.mean(0)
    var = torch.linalg.eigvalsh(x.T @ x / len(x)).flip(0)  # largest first
    close = [bool(var[i + 1] > EIGEN_RATIO * var[i]) for i in range(2)]
    if all(close):
        perms = list(itertools.permutations(range(3)))
    else:
        perms = [(0, 1, 2)] + [(1, 0, 2)] * close[0] + [(0, 2, 1)] * close[1]
    out = []
    for P in perms:
        for signs in itertools.product((1.0, -1.0), repeat=3):
            M = torch.zeros(3, 3, dtype=torch.float64)
            for i, j in enumerate(P):
                M[i, j] = signs[i]
            if torch.det(M) > 0:
                out.append(M)
    return torch.stack(out)  # the identity first: the first permutation and sign pattern


def apply(M: torch.Tensor, cloud: torch.Tensor | None = None, grasps: torch.Tensor | None = None):
    """The rotation M (3, 3) about the frame's origin applied to a cloud (N, >=3; normals
    turned too) and to grasps (B, D): p -> M p, r_k -> M r_k, joints unchanged."""
    out = []
    if cloud is not None:
        Mc = M.to(cloud.dtype)
        parts = [cloud[:, :3] @ Mc.T] + ([cloud[:, 3:6] @ Mc.T] if cloud.shape[1] >= 6 else []) + [cloud[:, 6:]]
        out.append(torch.cat(parts, 1))
    if grasps is not None:
        Mg = M.to(grasps.dtype)
        out.append(torch.cat([grasps[:, :3] @ Mg.T, grasps[:, 3:6] @ Mg.T, grasps[:, 6:9] @ Mg.T, grasps[:, 9:]], 1))
    return out[0] if len(out) == 1 else tuple(out)
