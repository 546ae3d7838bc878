"""NumPy reference implementations of the rotation kernels (same conventions and branches as
``cpp/src/rotation.cpp``), used by the parity tests and the benchmarks. Batched, no per-row loops."""
from __future__ import annotations

import numpy as np

from dsr.kernels.pose import matrix_to_quat, quat_to_matrix  # noqa: F401  (shared with the models' set-up)

__all__ = [
    "skew",
    "rot6d_to_matrix",
    "matrix_to_rot6d",
    "quat_to_matrix",
    "matrix_to_quat",
    "axis_angle_to_matrix",
    "matrix_to_axis_angle",
    "quat_slerp",
    "geodesic_angle",
    "so3_right_jacobian",
    "so3_right_jacobian_inverse",
]

SMALL_ANGLE = 1e-4


def skew(v: np.ndarray) -> np.ndarray:
    """(N, 3) -> (N, 3, 3) cross-product matrices."""
    K = np.zeros(v.shape[:-1] + (3, 3))
    K[..., 0, 1], K[..., 0, 2] = -v[..., 2], v[..., 1]
    K[..., 1, 0], K[..., 1, 2] = v[..., 2], -v[..., 0]
    K[..., 2, 0], K[..., 2, 1] = -v[..., 1], v[..., 0]
    return K


def _vee_antisym(R: np.ndarray) -> np.ndarray:
    return np.stack([R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0], R[..., 1, 0] - R[..., 0, 1]], -1)


def rot6d_to_matrix(rot6d: np.ndarray) -> np.ndarray:
    a1, a2 = rot6d[..., 0:3], rot6d[..., 3:6]
    b1 = a1 / np.linalg.norm(a1, axis=-1, keepdims=True)
    b2 = a2 - np.sum(b1 * a2, -1, keepdims=True) * b1
    b2 = b2 / np.linalg.norm(b2, axis=-1, keepdims=True)
    return np.stack([b1, b2, np.cross(b1, b2)], axis=-1)


def matrix_to_rot6d(R: np.ndarray) -> np.ndarray:
    return np.concatenate([R[..., :, 0], R[..., :, 1]], axis=-1)


def axis_angle_to_matrix(rotvec: np.ndarray) -> np.ndarray:
    theta2 = np.sum(rotvec * rotvec, -1)
    small = theta2 < SMALL_ANGLE**2
    theta = np.sqrt(theta2)
    safe = np.where(small, 1.0, theta)
    a = np.where(small, 1.0 - theta2 / 6.0 + theta2**2 / 120.0, np.sin(safe) / safe)
    b = np.where(small, 0.5 - theta2 / 24.0 + theta2**2 / 720.0, (1.0 - np.cos(safe)) / safe**2)
    K = skew(rotvec)
    return np.eye(3) + a[..., None, None] * K + b[..., None, None] * (K @ K)


def matrix_to_axis_angle(R: np.ndarray) -> np.ndarray:
    v = _vee_antisym(R)
    s = 0.5 * np.linalg.norm(v, axis=-1)
    c = np.clip(0.5 * (np.trace(R, axis1=-2, axis2=-1) - 1.0), -1.0, 1.0)
    theta = np.arctan2(s, c)
    with np.errstate(invalid="ignore", divide="ignore"):
        general = (theta / (2.0 * s))[..., None] * v
    small = (0.5 + theta**2 / 12.0)[..., None] * v
    B = 0.5 * (R + np.swapaxes(R, -1, -2)) - c[..., None, None] * np.eye(3)
    k = np.argmax(np.diagonal(B, axis1=-2, axis2=-1), axis=-1)
    axis = np.take_along_axis(B, k[..., None, None], axis=-1)[..., 0]
    axis = axis / np.linalg.norm(axis, axis=-1, keepdims=True)
    axis = np.where(np.sum(axis * v, -1, keepdims=True) < 0.0, -axis, axis)
    near_pi = theta[..., None] * axis
    out = np.where((c > -0.99)[..., None], general, near_pi)
    return np.where((theta < SMALL_ANGLE)[..., None], small, out)


def quat_slerp(q0: np.ndarray, q1: np.ndarray, t) -> np.ndarray:
    q0 = q0 / np.linalg.norm(q0, axis=-1, keepdims=True)
    q1 = q1 / np.linalg.norm(q1, axis=-1, keepdims=True)
    t = np.broadcast_to(np.asarray(t, dtype=np.float64), q0.shape[:-1])[..., None]
    dot = np.sum(q0 * q1, -1, keepdims=True)
    q1 = np.where(dot < 0.0, -q1, q1)
    dot = np.abs(dot)
    close = dot > 1.0 - 1e-12
    omega = np.arccos(np.minimum(dot, 1.0))
    sin_omega = np.where(close, 1.0, np.sin(omega))
    q_s = (np.sin((1.0 - t) * omega) / sin_omega) * q0 + (np.sin(t * omega) / sin_omega) * q1
    q_l = (1.0 - t) * q0 + t * q1
    q = np.where(close, q_l, q_s)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    return np.where(q[..., :1] < 0.0, -q, q)


def geodesic_angle(R0: np.ndarray, R1: np.ndarray) -> np.ndarray:
    A = np.swapaxes(R0, -1, -2) @ R1
    s = 0.5 * np.linalg.norm(_vee_antisym(A), axis=-1)
    c = 0.5 * (np.trace(A, axis1=-2, axis2=-1) - 1.0)
    return np.arctan2(s, c)


def so3_right_jacobian(rotvec: np.ndarray) -> np.ndarray:
    theta2 = np.sum(rotvec * rotvec, -1)
    small = theta2 < SMALL_ANGLE**2
    theta = np.where(small, 1.0, np.sqrt(theta2))
    b = np.where(small, 0.5 - theta2 / 24.0, (1.0 - np.cos(theta)) / theta**2)
    c = np.where(small, 1.0 / 6.0 - theta2 / 120.0, (theta - np.sin(theta)) / theta**3)
    K = skew(rotvec)
    return np.eye(3) - b[..., None, None] * K + c[..., None, None] * (K @ K)


def so3_right_jacobian_inverse(rotvec: np.ndarray) -> np.ndarray:
    theta2 = np.sum(rotvec * rotvec, -1)
    small = theta2 < SMALL_ANGLE**2
    theta = np.where(small, 1.0, np.sqrt(theta2))
    e = np.where(small, 1.0 / 12.0 + theta2 / 720.0, 1.0 / theta**2 - (1.0 + np.cos(theta)) / (2.0 * theta * np.sin(theta)))
    K = skew(rotvec)
    return np.eye(3) + 0.5 * K + e[..., None, None] * (K @ K)
