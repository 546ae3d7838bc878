"""NumPy reference of the residual integration kernels (``cpp/src/residual.cpp``), vectorized over N.

Residual layout (18): wrist position (3, world, m), wrist rotation vector (3, rad), fingertip positions 4 x 3
(thumb, index, middle, ring; wrist frame, m). ``params`` is any object with the attributes of
``dsr.kernels.residual.ResidualParams``: alpha, dt, scale (18), lower (18), upper (18), action_clip and
rotation_composition ("world": R = exp(dr) R_ref, or "local": R = R_ref exp(dr)).
"""
from __future__ import annotations

import numpy as np

from dsr.reference.rotation import axis_angle_to_matrix, matrix_to_quat, quat_to_matrix

__all__ = ["step", "apply", "reset"]

_MAX = np.finfo(np.float64).max


def step(u: np.ndarray, u_filtered: np.ndarray, delta: np.ndarray, params) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One policy step. u, u_filtered, delta (N, 18) -> new u_filtered (N, 18), new delta (N, 18),
    nonfinite (N,) uint8 (1 where the row of u had a NaN/inf component; such components count as 0)."""
    u = np.asarray(u, dtype=np.float64)
    finite = np.isfinite(u)
    a = np.where(finite, u, 0.0)
    if params.action_clip > 0:
        a = np.clip(a, -params.action_clip, params.action_clip)
    with np.errstate(over="ignore", invalid="ignore"):
        f = np.clip(params.alpha * a + (1.0 - params.alpha) * u_filtered, -_MAX, _MAX)
        d = np.clip(delta + np.asarray(params.scale) * f * params.dt, np.asarray(params.lower), np.asarray(params.upper))
    return f, d, (~finite.all(axis=1)).astype(np.uint8)


def apply(wrist_pos_ref, wrist_quat_ref, fingertips_ref, delta, params) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """wrist_pos_ref (N, 3) world, wrist_quat_ref (N, 4) wxyz, fingertips_ref (N, 12) wrist frame, delta (N, 18)
    -> wrist_pos (N, 3), wrist_quat (N, 4) with w >= 0, fingertips (N, 12)."""
    R_ref = quat_to_matrix(np.asarray(wrist_quat_ref, dtype=np.float64))
    dR = axis_angle_to_matrix(delta[:, 3:6])
    composition = str(params.rotation_composition).lower()
    R = dR @ R_ref if composition.endswith("world") else R_ref @ dR
    return wrist_pos_ref + delta[:, 0:3], matrix_to_quat(R), fingertips_ref + delta[:, 6:18]


def reset(u_filtered: np.ndarray, delta: np.ndarray, env_ids) -> None:
    """Zeroes the rows env_ids (indices or a boolean mask) of u_filtered and delta (N, 18), in place."""
    u_filtered[env_ids] = 0.0
    delta[env_ids] = 0.0
