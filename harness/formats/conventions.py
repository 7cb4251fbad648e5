"""Hand conventions of the field's Shadow Hand datasets, and the maps to this harness's.

This harness's grasp (``harness.contract``): the root is the ``robot0:wrist`` body's frame at
zero wrist angles, the joints are gymnasium-robotics' ``robot0:WRJ1 .. THJ0`` with its signs,
and rotations are rot6d (the first two columns of R). Every source shares the palm frame
(fingers along +z, the first-finger knuckle at (0.033, 0, 0.095)); they differ in the root,
the rotation encoding and the joint names and signs.

Roots, as a pose T (4 x 4) in the object frame:

    palm     (DexGraspNet, BODex)   T_root = T_palm @ inv(T_root_palm(0)),   T_root_palm(0) = Trans(0, 0, 0.034)
    wrist    (DexGraspBench)        T_root = T_wrist
    forearm  (MultiDex)             T_root = T_forearm @ Trans(0, -0.010, 0.213)   (sr_grasp_description's WRJ2 origin)

Writing to a source without wrist joints folds the wrist angles into the root: the palm keeps
its pose, T_palm = T_root @ T_root_palm(WRJ1, WRJ0), so the hand's links stay where they were.

Joint signs: ``rh_`` names (Menagerie, sr_description, BODex, DexGraspBench) number each finger
from 1 at the tip (``rh_FFJ4`` is first-finger abduction, ``robot0:FFJ3`` here) and flip four
axes: q_here = -q_rh for rh_FFJ4, rh_MFJ4, rh_THJ2 and rh_THJ1; every other joint keeps its sign.

Rotations: DexGraspNet's ``WRJRx/y/z`` are static-axes xyz Euler angles, R = Rz(rz) Ry(ry) Rx(rx);
BODex and DexGraspBench store unit quaternions w x y z; MultiDex stores a rot6d that need not be
orthonormal, which SceneDiffuser orthonormalises symmetrically (``scenediffuser_rot6d_to_matrix``).
"""

from __future__ import annotations

from functools import lru_cache

import mujoco
import numpy as np
from scipy.spatial.transform import Rotation

from harness.sim.hands import MOUNT, SHADOW
from harness.sim.transforms import inv_T, make_T, matrix_to_quat, quat_to_matrix, rot6d_to_matrix

CANONICAL_JOINTS: tuple[str, ...] = SHADOW.joint_names
FINGER_JOINTS: tuple[str, ...] = CANONICAL_JOINTS[2:]  # the 22 joints of hands without a wrist
WRIST_JOINTS: tuple[str, ...] = CANONICAL_JOINTS[:2]
FOREARM_TO_WRIST_M = (0.0, -0.010, 0.213)  # sr_grasp_description shadowhand.urdf, the WRJ2 joint origin

_RH_FLIPPED = ("rh_FFJ4", "rh_MFJ4", "rh_THJ2", "rh_THJ1")


def _rh_map() -> dict[str, tuple[str, float]]:
    """``rh_`` joint name -> (this harness's joint name, sign)."""
    out: dict[str, tuple[str, float]] = {"rh_WRJ2": ("robot0:WRJ1", 1.0), "rh_WRJ1": ("robot0:WRJ0", 1.0)}
    for finger, n in (("FF", 4), ("MF", 4), ("RF", 4), ("LF", 5), ("TH", 5)):
        for k in range(1, n + 1):
            rh = f"rh_{finger}J{k}"
            out[rh] = (f"robot0:{finger}J{k - 1}", -1.0 if rh in _RH_FLIPPED else 1.0)
    return out


RH_TO_CANONICAL: dict[str, tuple[str, float]] = _rh_map()
CANONICAL_TO_RH: dict[str, str] = {c: rh for rh, (c, _) in RH_TO_CANONICAL.items()}


def rh_names(fingers: str, wrist: bool = False) -> tuple[str, ...]:
    """``rh_`` joint names finger by finger, each from its base (highest number) to its tip:
    ``rh_names("FF MF RF LF TH")`` is DexGraspBench's order."""
    n = {"FF": 4, "MF": 4, "RF": 4, "LF": 5, "TH": 5}
    names = [f"rh_WRJ{k}" for k in (2, 1)] if wrist else []
    for f in fingers.split():
        names += [f"rh_{f}J{k}" for k in range(n[f], 0, -1)]
    return tuple(names)


def joints_from_rh(names: tuple[str, ...] | list[str], values: np.ndarray) -> np.ndarray:
    """The 24 joint angles here from ``rh_`` ``names`` and their ``values``; joints not named
    (the wrist, for hands without one) are 0."""
    q = np.zeros(len(CANONICAL_JOINTS))
    for name, v in zip(names, np.asarray(values, float)):
        if name not in RH_TO_CANONICAL:
            raise ValueError(f"unknown Shadow Hand joint {name!r} (expected rh_WRJ2 .. rh_THJ1)")
        canonical, sign = RH_TO_CANONICAL[name]
        q[CANONICAL_JOINTS.index(canonical)] = sign * v
    return q


def joints_to_rh(names: tuple[str, ...] | list[str], q: np.ndarray) -> np.ndarray:
    """The values of ``rh_`` ``names`` for the 24 joint angles ``q`` here."""
    q = np.asarray(q, float)
    out = []
    for name in names:
        canonical, sign = RH_TO_CANONICAL[name]
        out.append(sign * q[CANONICAL_JOINTS.index(canonical)])
    return np.array(out)


# ------------------------------------------------------------------ rotations

def euler_sxyz_to_matrix(rx: float, ry: float, rz: float) -> np.ndarray:
    """R = Rz(rz) Ry(ry) Rx(rx): static-axes xyz Euler angles (transforms3d's ``sxyz``)."""
    return Rotation.from_euler("xyz", [rx, ry, rz]).as_matrix()


def matrix_to_euler_sxyz(R: np.ndarray) -> np.ndarray:
    """(rx, ry, rz) with ``euler_sxyz_to_matrix(rx, ry, rz) == R``."""
    return Rotation.from_matrix(R).as_euler("xyz")


def quat_wxyz_to_matrix(q: np.ndarray) -> np.ndarray:
    """The rotation of a quaternion w x y z, normalised first (a zero quaternion is an error)."""
    q = np.asarray(q, float)
    norm = float(np.linalg.norm(q))
    if not norm > 1e-9:
        raise ValueError(f"quaternion {q.tolist()} has zero length")
    return quat_to_matrix(q / norm)


def matrix_to_quat_wxyz(R: np.ndarray) -> np.ndarray:
    """The unit quaternion w x y z of a rotation matrix (MuJoCo's order)."""
    return matrix_to_quat(R)


def _unit(v: np.ndarray) -> np.ndarray:
    n = float(np.linalg.norm(v))
    if not n > 1e-12:
        raise ValueError("rot6d has a zero-length column")
    return v / n


def scenediffuser_rot6d_to_matrix(r6: np.ndarray) -> np.ndarray:
    """SceneDiffuser's symmetric orthonormalisation of a rot6d (columns a, b of R, any length):
    x^ = n(a), y^ = n(b); m = n(x^ + y^), o = n(x^ - y^); x = n(m + o), y = n(m - o), z = x cross y;
    R = [x y z]. Unlike Gram-Schmidt it moves both columns, by half their angle error each."""
    xh, yh = _unit(np.asarray(r6[:3], float)), _unit(np.asarray(r6[3:6], float))
    if np.linalg.norm(np.cross(xh, yh)) < 1e-9:
        raise ValueError("rot6d columns are parallel")
    m, o = _unit(xh + yh), _unit(xh - yh)
    x, y = _unit(m + o), _unit(m - o)
    return np.stack([x, y, _unit(np.cross(x, y))], axis=1)


# ------------------------------------------------------------------ roots

@lru_cache(maxsize=1)
def _hand() -> tuple[mujoco.MjModel, np.ndarray, np.ndarray, int]:
    """The Shadow Hand alone, its mount at the origin: model, wrist-joint qpos addresses,
    T_world_root at zero joints, and the palm body."""
    m = SHADOW.build().compile()
    d = mujoco.MjData(m)
    mujoco.mj_kinematics(m, d)
    root = m.body(SHADOW.root_body).id
    mount = m.body(MOUNT).id
    assert np.allclose(d.xpos[mount], m.body_pos[mount])
    qadr = np.array([m.jnt_qposadr[m.joint(n).id] for n in WRIST_JOINTS])
    return m, qadr, make_T(d.xmat[root].reshape(3, 3), d.xpos[root]), m.body(SHADOW.palm_body).id


def root_to_palm(wrist_rad: np.ndarray = (0.0, 0.0)) -> np.ndarray:
    """T_root_palm at wrist angles (WRJ1, WRJ0), by MuJoCo's forward kinematics of the hand."""
    m, qadr, T_world_root, palm = _hand()
    d = mujoco.MjData(m)
    d.qpos[qadr] = np.asarray(wrist_rad, float)
    mujoco.mj_kinematics(m, d)
    return inv_T(T_world_root) @ make_T(d.xmat[palm].reshape(3, 3), d.xpos[palm])


def root_from_palm(T_palm: np.ndarray) -> np.ndarray:
    """The root pose of a palm-rooted source whose wrist angles are zero."""
    return T_palm @ inv_T(root_to_palm())


def root_from_forearm(T_forearm: np.ndarray) -> np.ndarray:
    """The root pose of a forearm-rooted source (sr_grasp_description's ``shadowhand.urdf``)."""
    return T_forearm @ make_T(np.eye(3), np.asarray(FOREARM_TO_WRIST_M))


def fold_wrist(T_root: np.ndarray, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """For a source without wrist joints: the palm pose of the grasp (T_root, q) and q with
    the wrist angles set to 0 (the palm, and so every link below it, keeps its pose)."""
    q = np.asarray(q, float).copy()
    T_palm = T_root @ root_to_palm(q[:2])
    q[:2] = 0.0
    return T_palm, q


# ------------------------------------------------------------------ grasp vectors

def grasp_vector(T_root: np.ndarray, q: np.ndarray) -> np.ndarray:
    """[t (3) | rot6d (6) | joints (24)], this harness's grasp vector."""
    return np.concatenate([T_root[:3, 3], T_root[:3, 0], T_root[:3, 1], np.asarray(q, float)])


def grasp_pose(g: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """T_root (4 x 4) and the 24 joints of a grasp vector."""
    g = np.asarray(g, float)
    return make_T(rot6d_to_matrix(g[3:9]), g[:3]), g[9:].copy()


def pose_T(position_m: np.ndarray, R: np.ndarray) -> np.ndarray:
    """The 4 x 4 transform of a position (m) and a rotation matrix."""
    return make_T(np.asarray(R, float), np.asarray(position_m, float))
