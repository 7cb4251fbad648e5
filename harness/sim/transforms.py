"""Rigid transforms and the rot6d rotation encoding.

rot6d holds the first two columns of a rotation matrix R = [c1 c2 c3]; the third
is recovered as c3 = c1 x c2 (Zhou et al., CVPR 2019).
"""

from __future__ import annotations

import mujoco
import numpy as np


def rot6d_to_matrix(r6: np.ndarray) -> np.ndarray:
    c1, c2 = np.asarray(r6[:3], float), np.asarray(r6[3:6], float)
    return np.stack([c1, c2, np.cross(c1, c2)], axis=1)


def matrix_to_rot6d(R: np.ndarray) -> np.ndarray:
    return np.concatenate([R[:, 0], R[:, 1]])


def rot6d_error(r6: np.ndarray) -> float:
    """max(| |c1|-1 |, | |c2|-1 |, |c1.c2|): zero for an orthonormal pair."""
    c1, c2 = np.asarray(r6[:3], float), np.asarray(r6[3:6], float)
    return float(max(abs(np.linalg.norm(c1) - 1), abs(np.linalg.norm(c2) - 1), abs(c1 @ c2)))


def quat_to_matrix(q: np.ndarray) -> np.ndarray:
    R = np.empty(9)
    mujoco.mju_quat2Mat(R, np.asarray(q, float))
    return R.reshape(3, 3)


def matrix_to_quat(R: np.ndarray) -> np.ndarray:
    q = np.empty(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(R, float).reshape(9))
    return q


def make_T(R: np.ndarray, p: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, p
    return T


def inv_T(T: np.ndarray) -> np.ndarray:
    R, p = T[:3, :3], T[:3, 3]
    return make_T(R.T, -R.T @ p)


def rotation_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The smallest rotation R with R a = b (a, b unit vectors)."""
    a, b = a / np.linalg.norm(a), b / np.linalg.norm(b)
    v, c = np.cross(a, b), float(a @ b)
    if c < -1 + 1e-9:
        helper = np.array([1.0, 0, 0]) if abs(a[0]) < 0.9 else np.array([0, 1.0, 0])
        axis = np.cross(a, helper)
        axis /= np.linalg.norm(axis)
        return 2 * np.outer(axis, axis) - np.eye(3)
    K = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
    return np.eye(3) + K + K @ K / (1 + c)


def axis_angle(axis: np.ndarray, angle: float) -> np.ndarray:
    axis = axis / np.linalg.norm(axis)
    K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * K @ K
