"""NumPy pose conversions for building the kernels' constants (not per-call kernels: those are the C++ ones in
``dsr.kernels.rotation``): a pose given as None, a 4x4 matrix or (pos, quat) to (R, t), and quaternion <-> matrix
in float64 with the same expressions and branch order as ``cpp/src/rotation.cpp``. The arm and hand models take
their rotation constants from these, so a model's constants do not depend on the compiled core's rounding; the
NumPy reference used by the tests shares them.
"""
from __future__ import annotations

import numpy as np

__all__ = ["as_pose", "quat_to_matrix", "matrix_to_quat"]


def quat_to_matrix(q: np.ndarray) -> np.ndarray:
    """quat wxyz (..., 4) -> R (..., 3, 3); the quaternion is normalized first."""
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    w, x, y, z = np.moveaxis(q, -1, 0)
    R = np.empty(q.shape[:-1] + (3, 3))
    R[..., 0, 0] = 1 - 2 * (y * y + z * z)
    R[..., 0, 1] = 2 * (x * y - w * z)
    R[..., 0, 2] = 2 * (x * z + w * y)
    R[..., 1, 0] = 2 * (x * y + w * z)
    R[..., 1, 1] = 1 - 2 * (x * x + z * z)
    R[..., 1, 2] = 2 * (y * z - w * x)
    R[..., 2, 0] = 2 * (x * z - w * y)
    R[..., 2, 1] = 2 * (y * z + w * x)
    R[..., 2, 2] = 1 - 2 * (x * x + y * y)
    return R


def matrix_to_quat(R: np.ndarray) -> np.ndarray:
    """Shepperd's method with the same branch order as the C++ kernel."""
    R = np.asarray(R, dtype=np.float64)
    tr = np.trace(R, axis1=-2, axis2=-1)
    d0, d1, d2 = R[..., 0, 0], R[..., 1, 1], R[..., 2, 2]
    q = np.empty(R.shape[:-2] + (4,))
    b0 = (tr >= d0) & (tr >= d1) & (tr >= d2)
    b1 = ~b0 & (d0 >= d1) & (d0 >= d2)
    b2 = ~b0 & ~b1 & (d1 >= d2)
    b3 = ~b0 & ~b1 & ~b2
    with np.errstate(invalid="ignore", divide="ignore"):
        s = 2.0 * np.sqrt(np.maximum(1.0 + tr, 0.0))
        cand0 = np.stack([0.25 * s, (R[..., 2, 1] - R[..., 1, 2]) / s, (R[..., 0, 2] - R[..., 2, 0]) / s,
                          (R[..., 1, 0] - R[..., 0, 1]) / s], -1)
        s = 2.0 * np.sqrt(np.maximum(1.0 + d0 - d1 - d2, 0.0))
        cand1 = np.stack([(R[..., 2, 1] - R[..., 1, 2]) / s, 0.25 * s, (R[..., 0, 1] + R[..., 1, 0]) / s,
                          (R[..., 0, 2] + R[..., 2, 0]) / s], -1)
        s = 2.0 * np.sqrt(np.maximum(1.0 + d1 - d0 - d2, 0.0))
        cand2 = np.stack([(R[..., 0, 2] - R[..., 2, 0]) / s, (R[..., 0, 1] + R[..., 1, 0]) / s, 0.25 * s,
                          (R[..., 1, 2] + R[..., 2, 1]) / s], -1)
        s = 2.0 * np.sqrt(np.maximum(1.0 + d2 - d0 - d1, 0.0))
        cand3 = np.stack([(R[..., 1, 0] - R[..., 0, 1]) / s, (R[..., 0, 2] + R[..., 2, 0]) / s,
                          (R[..., 1, 2] + R[..., 2, 1]) / s, 0.25 * s], -1)
    q[b0], q[b1], q[b2], q[b3] = cand0[b0], cand1[b1], cand2[b2], cand3[b3]
    q /= np.linalg.norm(q, axis=-1, keepdims=True)
    return np.where(q[..., :1] < 0.0, -q, q)


def as_pose(T, name: str) -> tuple[np.ndarray, np.ndarray]:
    """A pose given as None (identity), a 4x4 homogeneous matrix, or a pair (pos (3,), quat_wxyz (4,)) ->
    (R (3, 3), t (3,)).

    Raises:
        ValueError: naming ``name``, for any other shape or a non-finite value.
    """
    if T is None:
        return np.eye(3), np.zeros(3)
    if isinstance(T, (tuple, list)) and len(T) == 2:
        pos = np.asarray(T[0], dtype=np.float64)
        quat = np.asarray(T[1], dtype=np.float64)
        if pos.shape != (3,) or quat.shape != (4,):
            raise ValueError(f"{name}: expected (pos (3,), quat_wxyz (4,)), got shapes {pos.shape} and {quat.shape}")
        if not (np.all(np.isfinite(pos)) and np.all(np.isfinite(quat))) or np.linalg.norm(quat) < 1e-9:
            raise ValueError(f"{name}: position and quaternion must be finite, the quaternion nonzero")
        return quat_to_matrix(quat), pos.copy()
    M = np.asarray(T, dtype=np.float64)
    if M.shape != (4, 4):
        raise ValueError(f"{name}: expected None, a (4, 4) matrix or (pos (3,), quat_wxyz (4,)), got shape {M.shape}")
    R = M[:3, :3]
    if not np.all(np.isfinite(M)) or np.abs(R.T @ R - np.eye(3)).max() > 1e-6 or np.linalg.det(R) < 0:
        raise ValueError(f"{name}: the upper-left 3x3 block must be a finite rotation matrix")
    return R.copy(), M[:3, 3].copy()
