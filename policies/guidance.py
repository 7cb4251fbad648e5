"""Optimisation guidance for grasp sampling: differentiable costs of a batch of grasps.

``PenetrationCost``  the paper's phi_o: how deep the hand's surface points lie inside the
    object, sum_i max(0, depth(p_i)), with depth the largest signed depth into any of the
    object's convex parts (the geometry the benchmark's penetration metric uses): exact for
    boxes, spheres, cylinders and capsules, half-spaces for hulls.
``SurfaceAttraction`` (not in the paper; DexGrasp Anything found it helps) the distance of
    each fingertip's nearest surface point to the object: sum over tips of
    min_i |p_i - nearest object sample|, pulling the tips onto the surface.

Each maps grasps (B, D) in the object frame to costs (B,), differentiably.
"""

from __future__ import annotations

import numpy as np
import torch

from harness.api import ObjectAsset
from policies.kinematics import HandKinematics


def _quat_to_mat(q) -> np.ndarray:
    w, x, y, z = np.asarray(q, float) / np.linalg.norm(q)
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                     [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                     [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


class ObjectDepth(torch.nn.Module):
    """The signed depth (> 0 inside) of points (B, P, 3) into an object's union of convex parts."""

    def __init__(self, obj: ObjectAsset, dtype: torch.dtype = torch.float64):
        super().__init__()
        self.parts = []
        for part in obj.parts:
            R = torch.as_tensor(_quat_to_mat(part.quat), dtype=dtype)
            pos = torch.as_tensor(part.pos, dtype=dtype)
            size = torch.as_tensor(part.size, dtype=dtype) if part.size else None
            planes = None
            if part.kind == "mesh":
                n, d = part.halfspaces()
                planes = (torch.as_tensor(n, dtype=dtype), torch.as_tensor(d, dtype=dtype))
            self.parts.append((part.kind, R, pos, size, planes))

    def forward(self, p: torch.Tensor) -> torch.Tensor:
        depths = []
        for kind, R, pos, s, planes in self.parts:
            x = (p - pos) @ R
            if kind == "sphere":
                d = s[0] - x.norm(dim=-1)
            elif kind == "box":
                d = (s[:3] - x.abs()).min(dim=-1).values
            elif kind == "cylinder":
                d = torch.minimum(s[0] - x[..., :2].norm(dim=-1), s[1] - x[..., 2].abs())
            elif kind == "capsule":
                z = x[..., 2].clamp(-s[1], s[1])
                d = s[0] - (x - torch.stack([0 * z, 0 * z, z], -1)).norm(dim=-1)
            else:
                n, off = planes
                d = -(x @ n.T - off).max(dim=-1).values
            depths.append(d)
        return torch.stack(depths, -1).max(dim=-1).values


class PenetrationCost(torch.nn.Module):
    def __init__(self, obj: ObjectAsset, fk: HandKinematics):
        super().__init__()
        self.depth, self.fk = ObjectDepth(obj, fk.dtype), fk

    def forward(self, grasps: torch.Tensor) -> torch.Tensor:
        pts, _ = self.fk.surface(grasps)
        return torch.relu(self.depth(pts)).sum(-1)


class SurfaceAttraction(torch.nn.Module):
    """sum over fingertip geoms of the smallest distance from its points to the object's samples."""

    def __init__(self, cloud: torch.Tensor, fk: HandKinematics, tip_bodies: list[str]):
        super().__init__()
        self.cloud, self.fk = cloud[:, :3].to(fk.dtype), fk
        m = fk.desc.model
        tips = {m.body(b).id for b in tip_bodies}
        counts = [len(g.points) for g in fk.desc.geoms]
        starts = np.cumsum([0, *counts])
        self.slices = [(int(starts[k]), int(starts[k + 1])) for k, g in enumerate(fk.desc.geoms) if g.body_id in tips]

    def forward(self, grasps: torch.Tensor) -> torch.Tensor:
        pts, _ = self.fk.surface(grasps)
        total = 0.0
        for a, b in self.slices:
            d = torch.cdist(pts[:, a:b], self.cloud[None].expand(pts.shape[0], -1, -1))
            total = total + d.min(dim=-1).values.min(dim=-1).values
        return total
