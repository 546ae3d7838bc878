"""NumPy reference of the quintic interpolation kernels (``cpp/src/quintic.cpp``), vectorized over N.

One segment of duration T sampled at t_k = k T / S, k = 1..S. Boundary rule: p(0) = p0, p'(0) = v0, p''(0) = 0,
p(T) = p1, p'(T) = (p1 - p0) / T (secant), p''(T) = 0. With s = t / T, e = p1 - p0 and the blend
b(s) = 6 s^3 - 8 s^4 + 3 s^5: p(t) = p0 + e b(s) + v0 T (s - b(s)). Rotations: R(t) = R0 exp(phi(t)) with phi the
same quintic from 0 to log(R0^T R1), phi'(0) = w0; body angular velocity w = J_r(phi) phi'.
"""
from __future__ import annotations

import numpy as np

from dsr.reference.rotation import (
    axis_angle_to_matrix,
    matrix_to_axis_angle,
    matrix_to_quat,
    quat_to_matrix,
    so3_right_jacobian,
)

__all__ = ["blend", "positions", "rotations"]


def blend(substeps: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """s_k = k / S (S,), b(s_k), b'(s_k), b''(s_k) (derivatives with respect to s)."""
    s = np.arange(1, substeps + 1, dtype=np.float64) / substeps
    b = s * s * s * (6.0 + s * (-8.0 + 3.0 * s))
    db = s * s * (18.0 + s * (-32.0 + 15.0 * s))
    ddb = s * (36.0 + s * (-96.0 + 60.0 * s))
    return s, b, db, ddb


def positions(p0, v0, p1, duration: float = 0.05, substeps: int = 6):
    """p0, v0, p1 (N, D) -> pos, vel, acc (N, S, D) and v1 (N, D)."""
    T = float(duration)
    s, b, db, ddb = (x[None, :, None] for x in blend(substeps))
    p0, v0, p1 = (np.asarray(x, dtype=np.float64)[:, None, :] for x in (p0, v0, p1))
    e = p1 - p0
    pos = p0 + e * b + v0 * T * (s - b)
    vel = (e / T) * db + v0 * (1.0 - db)
    acc = (e / T - v0) * ddb / T
    return pos, vel, acc, e[:, 0, :] / T


def rotations(q0_wxyz, w0, q1_wxyz, duration: float = 0.05, substeps: int = 6):
    """q0_wxyz (N, 4), w0 (N, 3) body frame, q1_wxyz (N, 4) -> quat_wxyz (N, S, 4), ang_vel (N, S, 3) body frame,
    w1 (N, 3)."""
    T = float(duration)
    R0, R1 = quat_to_matrix(np.asarray(q0_wxyz, dtype=np.float64)), quat_to_matrix(np.asarray(q1_wxyz, dtype=np.float64))
    phi_end = matrix_to_axis_angle(np.swapaxes(R0, -1, -2) @ R1)[:, None, :]
    w0 = np.asarray(w0, dtype=np.float64)[:, None, :]
    s, b, db, ddb = (x[None, :, None] for x in blend(substeps))
    phi = phi_end * b + w0 * (T * (s - b))
    phi_dot = (phi_end / T) * db + w0 * (1.0 - db)
    R = R0[:, None] @ axis_angle_to_matrix(phi)
    ang_vel = (so3_right_jacobian(phi) @ phi_dot[..., None])[..., 0]
    return matrix_to_quat(R), ang_vel, phi_end[:, 0, :] / T
