"""Optimisation guidance for grasp sampling: differentiable costs of a batch of grasps.

``PenetrationCost``  the paper's phi_o: how deep the hand's surface points lie inside the
    object, sum_i max(0, depth(p_i)), with depth the largest signed depth into any of the
    object's convex parts (the geometry the benchmark's penetration metric uses): exact for
    boxes, spheres, cylinders and capsules, half-spaces for hulls.
``SurfaceAttraction`` (not in the paper; DexGrasp Anything found it helps) the distance of
    each fingertip geom's nearest surface point to the object: sum over the collision geoms
    of the fingertip bodies of min_i |p_i - nearest object sample|, pulling the tips onto
    the surface.
``SelfPenetration`` (not in the paper; DexGrasp Anything found it helps) how deep the hand's
    capsules of different fingers overlap: each capsule's axis sampled at k points,
    sum over capsule pairs on different fingers of max(0, r_a + r_b - min_ij |a_i - b_j|).
``CloudPenetrationCost`` phi_o from the observation alone: sum_i max(0, depth_i) with each
    hand point's depth under an oriented point cloud (``CloudDepth``). It reads the cloud a
    policy is given, never the object's parts.
``GraspCost`` a weighted sum of the terms, the phi that guided sampling minimises.

Each maps grasps (B, D) in the object frame to costs (B,), differentiably.
"""

from __future__ import annotations

import numpy as np
import torch

from harness.api import ObjectAsset, quat_to_matrix
from policies.common.kinematics import HandKinematics


class ObjectDepth(torch.nn.Module):
    """The signed depth (> 0 inside) of points (B, P, 3) into an object's union of convex parts."""

    def __init__(self, obj: ObjectAsset, dtype: torch.dtype = torch.float64):
        super().__init__()
        self.parts = []
        for part in obj.parts:
            R = torch.as_tensor(quat_to_matrix(part.quat), dtype=dtype)
            pos = torch.as_tensor(part.pos, dtype=dtype)
            size = torch.as_tensor(part.size, dtype=dtype) if part.size else None
            planes = None
            if part.kind == "mesh":
                n, d = part.halfspaces()
                planes = (torch.tensor(np.array(n), dtype=dtype), torch.tensor(np.array(d), dtype=dtype))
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


class CloudDepth(torch.nn.Module):
    """The signed depth (> 0 inside) of points (B, P, 3) under an oriented cloud (N, 6) of
    surface points c_j and outward normals n_j: min over the k nearest c_j of (c_j - p) . n_j,
    the depth below the nearest of their tangent planes. Inside a convex region every nearby
    plane lies above p and the smallest gap is the exact depth (up to the cloud's spacing);
    outside, some nearby plane lies below p and the value is negative, also beside edges.
    The neighbours are found on the detached points (a k-d tree); the value is differentiable
    in p."""

    def __init__(self, cloud: torch.Tensor, k: int = 8, dtype: torch.dtype = torch.float64):
        from scipy.spatial import cKDTree

        super().__init__()
        cloud = torch.as_tensor(cloud, dtype=dtype)
        self.points, self.normals, self.k = cloud[:, :3], cloud[:, 3:6], min(k, len(cloud))
        self.tree = cKDTree(self.points.numpy())

    def forward(self, p: torch.Tensor) -> torch.Tensor:
        _, idx = self.tree.query(p.detach().reshape(-1, 3).cpu().numpy(), k=self.k, workers=-1)
        idx = torch.as_tensor(idx, dtype=torch.long).reshape(*p.shape[:-1], self.k)
        gap = ((self.points[idx] - p[..., None, :]) * self.normals[idx]).sum(-1)
        return gap.min(-1).values


class CloudPenetrationCost(PenetrationCost):
    """``PenetrationCost`` with the depth under the observed cloud instead of the object's parts."""

    def __init__(self, cloud: torch.Tensor, fk: HandKinematics):
        torch.nn.Module.__init__(self)
        self.depth, self.fk = CloudDepth(cloud, dtype=fk.dtype), fk


class SurfaceAttraction(torch.nn.Module):
    """sum over fingertip geoms of the smallest distance from its points to the object's samples
    (each point's nearest sample found on a k-d tree, the distance differentiable in the point)."""

    def __init__(self, cloud: torch.Tensor, fk: HandKinematics, tip_bodies: tuple[int, ...] | None = None):
        from scipy.spatial import cKDTree

        super().__init__()
        self.cloud, self.fk = cloud[:, :3].to(fk.dtype), fk
        self.tree = cKDTree(self.cloud.numpy())
        tips = set(fk.desc.tip_bodies if tip_bodies is None else tip_bodies)
        counts = [len(g.points) for g in fk.desc.geoms]
        starts = np.cumsum([0, *counts])
        self.slices = [(int(starts[k]), int(starts[k + 1])) for k, g in enumerate(fk.desc.geoms) if g.body_id in tips]

    def forward(self, grasps: torch.Tensor) -> torch.Tensor:
        return self.of_points(self.fk.surface(grasps)[0])

    def of_points(self, pts: torch.Tensor) -> torch.Tensor:
        """The same sum from the hand's surface points (B, P, 3), already computed."""
        tip = torch.cat([pts[:, a:b] for a, b in self.slices], 1)
        _, idx = self.tree.query(tip.detach().reshape(-1, 3).cpu().numpy(), workers=-1)
        d = (tip - self.cloud[torch.as_tensor(idx, dtype=torch.long).reshape(tip.shape[:2])]).norm(dim=-1)
        return sum(x.min(dim=1).values for x in torch.split(d, [b - a for a, b in self.slices], dim=1))


_CAPSULE = 3  # mjtGeom


def _finger_of(model, body: int, palm: int) -> int:
    """The palm's child that ``body`` hangs from (its finger), or -1 for the palm and above."""
    while body > 0 and int(model.body_parentid[body]) != palm:
        body = int(model.body_parentid[body])
    return body if body > 0 else -1


class SelfPenetration(torch.nn.Module):
    """sum over capsule pairs on different fingers of max(0, r_a + r_b - axis distance)."""

    def __init__(self, fk: HandKinematics, k: int = 6):
        super().__init__()
        self.fk = fk
        m, palm = fk.desc.model, fk.desc.palm_body
        caps = [(i, g) for i, g in enumerate(fk.desc.geoms) if int(m.geom_type[g.geom_id]) == _CAPSULE]
        finger = {i: _finger_of(m, g.body_id, palm) for i, g in caps}
        self.index = [i for i, _ in caps if finger[i] >= 0]
        self.radius = torch.as_tensor([m.geom_size[fk.desc.geoms[i].geom_id][0] for i in self.index], dtype=fk.dtype)
        half = torch.as_tensor([m.geom_size[fk.desc.geoms[i].geom_id][1] for i in self.index], dtype=fk.dtype)
        u = torch.linspace(-1.0, 1.0, k, dtype=fk.dtype)
        self.axis = half[:, None] * u[None]  # (C, k) z offsets along each capsule's axis
        fid = torch.as_tensor([finger[i] for i in self.index])
        self.pairs = torch.triu(fid[:, None] != fid[None], diagonal=1).nonzero()  # (n_pairs, 2)

    def forward(self, grasps: torch.Tensor) -> torch.Tensor:
        poses = self.fk.geoms_world(grasps)
        seg = torch.stack([poses[i][0][:, None] + self.axis[c][None, :, None] * poses[i][1][:, None, :, 2]
                           for c, i in enumerate(self.index)], 1)  # (B, C, k, 3)
        a, b = self.pairs[:, 0], self.pairs[:, 1]
        d = torch.cdist(seg[:, a].flatten(0, 1), seg[:, b].flatten(0, 1)).amin((-1, -2)).view(len(grasps), -1)
        return torch.relu(self.radius[a] + self.radius[b] - d).sum(-1)


class GraspCost(torch.nn.Module):
    """phi = penetration + w_attraction SurfaceAttraction + w_self SelfPenetration."""

    def __init__(self, penetration: PenetrationCost, attraction: SurfaceAttraction | None = None,
                 w_attraction: float = 0.0, self_penetration: SelfPenetration | None = None, w_self: float = 0.0):
        super().__init__()
        self.terms = [(1.0, penetration)]
        if attraction is not None and w_attraction > 0:
            self.terms.append((w_attraction, attraction))
        if self_penetration is not None and w_self > 0:
            self.terms.append((w_self, self_penetration))

    def forward(self, grasps: torch.Tensor) -> torch.Tensor:
        return sum(w * term(grasps) for w, term in self.terms)
