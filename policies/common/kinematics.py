"""Differentiable forward kinematics of a hand or of the Franka arm, in torch, from its own MJCF.

``TreeKinematics`` walks a compiled model's body tree
(``body_parentid``, ``body_pos``, ``body_quat``), its joints (``jnt_type``, ``jnt_pos``,
``jnt_axis``, ``qpos0``), following ``mj_kinematics``. ``HandKinematics`` (from
``harness.api.hand_description``) takes grasp vectors [t (3) | rot6d (6) | q (J)] and gives every
body's pose and the hand's surface points (and normals) in the object frame; ``ArmKinematics``
(from ``harness.api.arm_description``) takes the arm's 7 joints and gives its links' poses and
collision spheres in the scene frame:

    x_b = x_parent + R_parent p_b,     R_b = R_parent R(quat_b)
    hinge j:  anchor = x_b + R_b a_j;  R_b <- R_b Rot(axis_j, q_j - q0_j);  x_b = anchor - R_b a_j
    slide j:  x_b <- x_b + R_b axis_j (q_j - q0_j)

The mocap body's pose is T_obj_root @ inv(T_mount_root) (see ``harness.handmodel``).
"""

from __future__ import annotations

import numpy as np
import torch

from harness.api import ArmDescription, HandDescription, quat_to_matrix

_HINGE, _SLIDE = 3, 2  # mjtJoint values



def rot6d_to_matrix(r6: torch.Tensor) -> torch.Tensor:
    """(..., 6) -> (..., 3, 3): Gram-Schmidt on the two columns (c1, c2), c3 = c1 x c2."""
    a, b = r6[..., :3], r6[..., 3:6]
    c1 = a / a.norm(dim=-1, keepdim=True).clamp_min(1e-12)
    b = b - (c1 * b).sum(-1, keepdim=True) * c1
    c2 = b / b.norm(dim=-1, keepdim=True).clamp_min(1e-12)
    return torch.stack([c1, c2, torch.cross(c1, c2, dim=-1)], dim=-1)


def _skew(axis: np.ndarray, dtype: torch.dtype) -> tuple[torch.Tensor, torch.Tensor]:
    """K = [axis]_x and K @ K, for Rodrigues' formula about a fixed unit ``axis`` (3,)."""
    x, y, z = (float(v) for v in axis)
    K = torch.tensor([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]], dtype=dtype)
    return K, K @ K


def _axis_angle(K: torch.Tensor, KK: torch.Tensor, eye: torch.Tensor, angle: torch.Tensor) -> torch.Tensor:
    """Rotation matrices (B, 3, 3) by ``angle`` (B,) about the axis whose skew matrix is K:
    I + sin(angle) K + (1 - cos(angle)) K^2."""
    s, c = torch.sin(angle)[:, None, None], torch.cos(angle)[:, None, None]
    return eye + s * K + (1 - c) * KK


class TreeKinematics(torch.nn.Module):
    """FK of the subtree of ``model`` below (and including) ``root_body``; joints in
    ``joint_ids`` read their angle from the joint vector (in that order), joints in ``fixed``
    are held at the given value, and any other joint of the subtree is refused."""

    def __init__(self, model, root_body: int, joint_ids, fixed: dict[int, float] | None = None,
                 dtype: torch.dtype = torch.float64, what: str = "model"):
        super().__init__()
        m, fixed = model, dict(fixed or {})
        self.dtype = dtype
        self._eye = torch.eye(3, dtype=dtype)
        index = {int(j): k for k, j in enumerate(joint_ids)}
        tree = {root_body}
        for b in range(m.nbody):  # bodies come after their parents
            if int(m.body_parentid[b]) in tree and b != root_body:
                tree.add(b)
        self.bodies = sorted(tree)
        self.slot = {b: i for i, b in enumerate(self.bodies)}
        self._parent = [self.slot.get(int(m.body_parentid[b]), -1) for b in self.bodies]
        t = self._t
        self._pos = [t(m.body_pos[b]) for b in self.bodies]
        self._rot = [t(quat_to_matrix(m.body_quat[b])) for b in self.bodies]
        self._joints = []
        for b in self.bodies:
            js = []
            for j in range(int(m.body_jntadr[b]), int(m.body_jntadr[b]) + int(m.body_jntnum[b])):
                kind = int(m.jnt_type[j])
                if kind not in (_HINGE, _SLIDE):
                    raise ValueError(f"{what}: joint {m.joint(j).name} is neither a hinge nor a slide")
                if j not in index and j not in fixed:
                    raise ValueError(f"{what}: joint {m.joint(j).name} is not in the joint vector")
                k = index.get(j, None)
                anchor = t(m.jnt_pos[j]) if np.any(m.jnt_pos[j]) else None  # None: at the body origin
                js.append((kind, k, fixed.get(j, 0.0), anchor, t(m.jnt_axis[j]), float(m.qpos0[m.jnt_qposadr[j]]),
                           _skew(m.jnt_axis[j], dtype)))
            self._joints.append(js)

    def _t(self, a) -> torch.Tensor:
        return torch.as_tensor(np.asarray(a), dtype=self.dtype)

    def chain(self, q: torch.Tensor, R_root: torch.Tensor, p_root: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Body positions (B, nb, 3) and rotations (B, nb, 3, 3), in ``self.bodies`` order, for
        joints ``q`` (B, J) and the root body's parent frame at (``R_root``, ``p_root``)."""
        Rs, ps = [], []
        for i, _ in enumerate(self.bodies):
            par = self._parent[i]
            if par < 0:
                R = (R_root @ self._rot[i]).expand(q.shape[0], 3, 3)
                p = (p_root + R_root @ self._pos[i]).expand(q.shape[0], 3)
            else:
                R = Rs[par] @ self._rot[i]
                p = ps[par] + Rs[par] @ self._pos[i]
            for kind, k, held, anchor_local, axis, q0, (K, KK) in self._joints[i]:
                angle = (q[:, k] if k is not None else torch.full(q.shape[:1], held, dtype=q.dtype)) - q0
                if kind == _HINGE:
                    anchor = None if anchor_local is None else p + R @ anchor_local
                    R = R @ _axis_angle(K, KK, self._eye, angle)
                    if anchor is not None:
                        p = anchor - R @ anchor_local
                else:
                    p = p + (R @ axis) * angle[:, None]
            Rs.append(R)
            ps.append(p)
        return torch.stack(ps, 1), torch.stack(Rs, 1)


class HandKinematics(TreeKinematics):
    def __init__(self, desc: HandDescription, dtype: torch.dtype = torch.float64):
        super().__init__(desc.model, desc.mount_body, desc.joint_ids, dtype=dtype, what=desc.name)
        m, t = desc.model, self._t
        self.desc = desc
        # The mount body's own pose is the mocap pose; the chain starts from it.
        self._pos[0], self._rot[0] = torch.zeros(3, dtype=dtype), torch.eye(3, dtype=dtype)
        T = np.linalg.inv(desc.T_mount_root)
        self._R_root_mount, self._p_root_mount = t(T[:3, :3]), t(T[:3, 3])
        self._geom_slot = [self.slot[g.body_id] for g in desc.geoms]
        self._geom_pos = [t(m.geom_pos[g.geom_id]) for g in desc.geoms]
        self._geom_rot = [t(quat_to_matrix(m.geom_quat[g.geom_id])) for g in desc.geoms]
        self._pts = [t(g.points) for g in desc.geoms]
        self._nrm = [t(g.normals) for g in desc.geoms]

    def bodies_world(self, grasp: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Body positions (B, nb, 3) and rotations (B, nb, 3, 3), in ``self.bodies`` order."""
        g = grasp.to(self.dtype)
        R_root, t_root = rot6d_to_matrix(g[:, 3:9]), g[:, :3]
        R_mount = R_root @ self._R_root_mount
        p_mount = t_root + (R_root @ self._p_root_mount)
        return self.chain(g[:, 9:], R_mount, p_mount)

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


def fit_spheres(points: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """``n`` spheres (centres (n, 3), radii (n,)) covering ``points`` (P, 3) of one body: the
    points split into ``n`` slices of equal count along their principal axis; each sphere is
    centred on its slice's bounding-box centre with the radius that reaches its farthest
    point, so every point lies in some sphere (a conservative model of the body)."""
    c = points.mean(0)
    axis = np.linalg.svd(points - c, full_matrices=False)[2][0]
    order = np.argsort((points - c) @ axis, kind="stable")
    centres, radii = [], []
    for part in np.array_split(order, n):
        p = points[part]
        centre = (p.min(0) + p.max(0)) / 2
        centres.append(centre)
        radii.append(np.sqrt(((p - centre) ** 2).sum(1)).max())
    return np.asarray(centres), np.asarray(radii)


class ArmKinematics(TreeKinematics):
    """FK of the Franka arm from ``harness.api.arm_description``: joints (B, 7) -> every
    link's pose in the scene (base) frame, and the arm's collision spheres, ``spheres_per_body``
    fitted to each moving link's collision-geom samples (``fit_spheres``)."""

    def __init__(self, desc: ArmDescription, spheres_per_body: int = 4, dtype: torch.dtype = torch.float64):
        m = desc.model
        super().__init__(m, desc.base_body, desc.joint_ids, desc.fixed_qpos, dtype=dtype, what="franka")
        t = self._t
        self.desc = desc
        self._R0, self._p0 = torch.eye(3, dtype=dtype), torch.zeros(3, dtype=dtype)
        per_body: dict[int, list[np.ndarray]] = {}
        for g in desc.geoms:
            R = quat_to_matrix(m.geom_quat[g.geom_id])
            per_body.setdefault(g.body_id, []).append(g.points @ R.T + m.geom_pos[g.geom_id])
        slots, centres, radii = [], [], []
        for b in sorted(per_body):
            c, r = fit_spheres(np.concatenate(per_body[b]), spheres_per_body)
            slots += [self.slot[b]] * len(r)
            centres.append(c)
            radii.append(r)
        self.sphere_slot = torch.as_tensor(slots, dtype=torch.long)
        self.sphere_local = t(np.concatenate(centres))  # (S, 3) in the body frames
        self.sphere_radius = t(np.concatenate(radii))  # (S,)

    def bodies_world(self, q: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Body positions (B, nb, 3) and rotations (B, nb, 3, 3), in ``self.bodies`` order."""
        return self.chain(q.to(self.dtype), self._R0, self._p0)

    def spheres(self, q: torch.Tensor) -> torch.Tensor:
        """Collision-sphere centres (B, S, 3) in the scene frame; radii in ``sphere_radius``."""
        return self.spheres_at(*self.bodies_world(q))

    def spheres_at(self, ps: torch.Tensor, Rs: torch.Tensor) -> torch.Tensor:
        """Sphere centres (B, S, 3) from body poses ``bodies_world`` gave."""
        s = self.sphere_slot
        return ps[:, s] + (Rs[:, s] @ self.sphere_local.to(Rs.dtype)[None, :, :, None])[..., 0]

    def hinges(self) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        """For the joint vector's hinges: each one's body slot (J,), axis and anchor in that
        body's frame (J, 3) (the world axis of hinge j is R_b axis_j, through p_b + R_b anchor_j),
        and which hinges move which sphere (S, J) (the hinge's body is the sphere's or an
        ancestor of it)."""
        n = len(self.desc.joint_ids)
        slot, axis, anchor = [0] * n, [None] * n, [None] * n
        for i, joints in enumerate(self._joints):
            for kind, k, _, anchor_local, axis_local, _, _ in joints:
                if k is not None:
                    if kind != _HINGE:
                        raise ValueError("the arm's joints must be hinges")
                    slot[k], axis[k] = i, axis_local
                    anchor[k] = anchor_local if anchor_local is not None else torch.zeros(3, dtype=self.dtype)

        def chain(i: int) -> set[int]:
            out = set()
            while i >= 0:
                out.add(i)
                i = self._parent[i]
            return out

        moves = torch.tensor([[slot[j] in chain(int(s)) for j in range(n)] for s in self.sphere_slot],
                             dtype=self.dtype)
        return torch.as_tensor(slot), torch.stack(axis), torch.stack(anchor), moves
