"""The torch hand model against MuJoCo's own kinematics, for both hands."""

import mujoco
import numpy as np
import pytest
import torch

from harness.api import hand_description
from harness.sim.transforms import make_T, matrix_to_quat, rot6d_to_matrix
from policies.common.kinematics import HandKinematics


def _random_grasps(desc, n, rng):
    lim = desc.joint_limits
    out = np.zeros((n, desc.dim))
    for i in range(n):
        R, _ = np.linalg.qr(rng.normal(size=(3, 3)))
        R *= np.sign(np.linalg.det(R))
        out[i, :3] = rng.uniform(-0.2, 0.2, 3)
        out[i, 3:9] = np.concatenate([R[:, 0], R[:, 1]])
        out[i, 9:] = rng.uniform(lim[:, 0], lim[:, 1])
    return out


@pytest.mark.parametrize("hand", ["shadow", "panda-gripper"])
def test_forward_kinematics_matches_mujoco(hand):
    desc = hand_description(hand)
    fk = HandKinematics(desc)
    m, d = desc.model, mujoco.MjData(desc.model)
    grasps = _random_grasps(desc, 20, np.random.default_rng(0))
    ps, Rs = fk.bodies_world(torch.as_tensor(grasps))
    pts, _ = fk.surface(torch.as_tensor(grasps))
    mocap = int(m.body_mocapid[desc.mount_body])
    for i, g in enumerate(grasps):
        T = make_T(rot6d_to_matrix(g[3:9]), g[:3]) @ np.linalg.inv(desc.T_mount_root)
        d.mocap_pos[mocap], d.mocap_quat[mocap] = T[:3, 3], matrix_to_quat(T[:3, :3])
        d.qpos[m.jnt_qposadr[desc.joint_ids]] = g[9:]
        mujoco.mj_kinematics(m, d)
        assert np.abs(ps[i].numpy() - d.xpos[fk.bodies]).max() < 1e-5
        assert np.abs(Rs[i].numpy() - d.xmat[fk.bodies].reshape(-1, 3, 3)).max() < 1e-5
        ref = np.concatenate([cg.points @ d.geom_xmat[cg.geom_id].reshape(3, 3).T + d.geom_xpos[cg.geom_id]
                              for cg in desc.geoms])
        assert np.abs(pts[i].numpy() - ref).max() < 1e-5


def test_the_surface_is_differentiable_in_the_joints():
    desc = hand_description("shadow")
    fk = HandKinematics(desc)
    g = torch.tensor(_random_grasps(desc, 2, np.random.default_rng(1)), requires_grad=True)
    pts, _ = fk.surface(g)
    pts[..., 2].sum().backward()
    assert torch.isfinite(g.grad).all() and (g.grad[:, 9:].abs() > 0).any()
