"""Differentiable forward kinematics of a hand, in torch, from the hand's own MJCF.

Built from ``harness.handmodel.hand_description``: the compiled model's body tree
(``body_parentid``, ``body_pos``, ``body_quat``), its joints (``jnt_type``, ``jnt_pos``,
``jnt_axis``, ``qpos0``) and its collision geoms with their surface samples. For a batch of
grasp vectors [t (3) | rot6d (6) | q (J)] it gives every body's pose and the hand's surface
points (and normals) in the object frame, following ``mj_kinematics``:

    x_b = x_parent + R_parent p_b,     R_b = R_parent R(quat_b)
    hinge j:  anchor = x_b + R_b a_j;  R_b <- R_b Rot(axis_j, q_j - q0_j);  x_b = anchor - R_b a_j
    slide j:  x_b <- x_b + R_b axis_j (q_j - q0_j)

The mocap body's pose is T_obj_root @ inv(T_mount_root) (see ``harness.handmodel``).
"""

from __future__ import annotations

import numpy as np
import torch

from harness.api import HandDescription, quat_to_matrix

_HINGE, _SLIDE = 3, 2  # mjtJoint values



def rot6d_to_matrix(r6: torch.Tensor) -> torch.Tensor:
    """(..., 6) -> (..., 3, 3): Gram-Schmidt on the two columns (c1, c2), c3 = c1 x c2."""
    a, b = r6[..., :3], r6[..., 3:6]
    c1 = a / a.norm(dim=-1, keepdim=True).clamp_min(1e-12)
    b = b - (c1 * b).sum(-1, keepdim=True) * c1
    c2 = b / b.norm(dim=-1, keepdim=True).clamp_min(1e-12)
    return torch.stack([c1, c2, torch.cross(c1, c2, dim=-1)], dim=-1)


def _axis_angle(axis: torch.Tensor, angle: torch.Tensor) -> torch.Tensor:
    """Rotation matrices (B, 3, 3) about a fixed unit ``axis`` (3,) by ``angle`` (B,)."""
    x, y, z = axis
    K = torch.tensor([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]], dtype=angle.dtype)
    s, c = torch.sin(angle)[:, None, None], torch.cos(angle)[:, None, None]
    eye = torch.eye(3, dtype=angle.dtype)
    return eye + s * K + (1 - c) * (K @ K)


class HandKinematics(torch.nn.Module):
    def __init__(self, desc: HandDescription, dtype: torch.dtype = torch.float64):
        super().__init__()
        m = desc.model
        self.desc, self.dtype = desc, dtype
        grasp_index = {int(j): k for k, j in enumerate(desc.joint_ids)}
        hand = {desc.mount_body}
        for b in range(m.nbody):  # bodies come after their parents
            if int(m.body_parentid[b]) in hand and b != desc.mount_body:
                hand.add(b)
        self.bodies = sorted(hand)
        slot = {b: i for i, b in enumerate(self.bodies)}
        self._parent = [slot.get(int(m.body_parentid[b]), -1) for b in self.bodies]
        t = lambda a: torch.as_tensor(np.asarray(a), dtype=dtype)  # noqa: E731
        self._pos = [t(m.body_pos[b]) for b in self.bodies]
        self._rot = [t(quat_to_matrix(m.body_quat[b])) for b in self.bodies]
        self._joints = []
        for b in self.bodies:
            js = []
            for j in range(int(m.body_jntadr[b]), int(m.body_jntadr[b]) + int(m.body_jntnum[b])):
                kind = int(m.jnt_type[j])
                if kind not in (_HINGE, _SLIDE):
                    raise ValueError(f"{desc.name}: joint {m.joint(j).name} is neither a hinge nor a slide")
                if j not in grasp_index:
                    raise ValueError(f"{desc.name}: joint {m.joint(j).name} is not in the grasp vector")
                js.append((kind, grasp_index[j], t(m.jnt_pos[j]), t(m.jnt_axis[j]), float(m.qpos0[m.jnt_qposadr[j]])))
            self._joints.append(js)
        T = np.linalg.inv(desc.T_mount_root)
        self._R_root_mount, self._p_root_mount = t(T[:3, :3]), t(T[:3, 3])
        self._geom_slot = [slot[g.body_id] for g in desc.geoms]
        self._geom_pos = [t(m.geom_pos[g.geom_id]) for g in desc.geoms]
        self._geom_rot = [t(quat_to_matrix(m.geom_quat[g.geom_id])) for g in desc.geoms]
        self._pts = [t(g.points) for g in desc.geoms]
        self._nrm = [t(g.normals) for g in desc.geoms]

    def bodies_world(self, grasp: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Body positions (B, nb, 3) and rotations (B, nb, 3, 3), in ``self.bodies`` order."""
        g = grasp.to(self.dtype)
        R_root, t_root = rot6d_to_matrix(g[:, 3:9]), g[:, :3]
        q = g[:, 9:]
        R_mount = R_root @ self._R_root_mount
        p_mount = t_root + (R_root @ self._p_root_mount)
        Rs, ps = [], []
        for i, _ in enumerate(self.bodies):
            par = self._parent[i]
            if par < 0:
                R, p = R_mount, p_mount
            else:
                R = Rs[par] @ self._rot[i]
                p = ps[par] + Rs[par] @ self._pos[i]
            for kind, k, anchor_local, axis, q0 in self._joints[i]:
                angle = q[:, k] - q0
                if kind == _HINGE:
                    anchor = p + R @ anchor_local
                    R = R @ _axis_angle(axis, angle)
                    p = anchor - R @ anchor_local
                else:
                    p = p + (R @ axis) * angle[:, None]
            Rs.append(R)
            ps.append(p)
        return torch.stack(ps, 1), torch.stack(Rs, 1)

    def geoms_world(self, grasp: torch.Tensor) -> list[tuple[torch.Tensor, torch.Tensor]]:
        """Each collision geom's position (B, 3) and rotation (B, 3, 3), in ``desc.geoms`` order."""
        ps, Rs = self.bodies_world(grasp)
        return [(ps[:, s] + Rs[:, s] @ gp, Rs[:, s] @ gR)
                for s, gp, gR in zip(self._geom_slot, self._geom_pos, self._geom_rot)]

    def surface(self, grasp: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The hand's surface points (B, P, 3) and outward normals (B, P, 3)."""
        pts, nrm = [], []
        for (p, R), lp, ln in zip(self.geoms_world(grasp), self._pts, self._nrm):
            pts.append(p[:, None, :] + lp @ R.transpose(1, 2))
            nrm.append(ln @ R.transpose(1, 2))
        return torch.cat(pts, 1), torch.cat(nrm, 1)
