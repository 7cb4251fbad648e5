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
"""

from __future__ import annotations

from dataclasses import dataclass

import torch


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
        R, c = self.R.to(cloud.dtype), self.c.to(cloud.dtype)
        out = [(cloud[:, :3] - c) @ R]
        if cloud.shape[1] >= 6:
            out.append(cloud[:, 3:6] @ R)
        return torch.cat(out + [cloud[:, 6:]], 1)

    def grasp_in(self, g: torch.Tensor) -> torch.Tensor:
        """Grasps (B, D) from the object frame into this frame."""
        R, c = self.R.to(g.dtype), self.c.to(g.dtype)
        return torch.cat([(g[:, :3] - c) @ R, g[:, 3:6] @ R, g[:, 6:9] @ R, g[:, 9:]], 1)

    def grasp_out(self, g: torch.Tensor) -> torch.Tensor:
        """Grasps (B, D) from this frame back into the object frame (differentiable)."""
        R, c = self.R.to(g.dtype), self.c.to(g.dtype)
        return torch.cat([g[:, :3] @ R.T + c, g[:, 3:6] @ R.T, g[:, 6:9] @ R.T, g[:, 9:]], 1)
