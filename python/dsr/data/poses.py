"""Batched SE(3) helpers for trajectories: compose, invert, interpolate (lerp + slerp), resample.

A pose is a pair (p, R) with p (..., 3) and R (..., 3, 3), meaning T_a_to_b (p_b = R p_a + p).
Rotation conversions and slerp go through the C++ kernels in ``dsr.kernels``.
"""
from __future__ import annotations

import numpy as np

from dsr import kernels

__all__ = ["rot_z", "compose", "invert", "interp_poses", "frame_interp_weights", "resample_trajectory",
           "sample_track", "minimum_jerk"]


def rot_z(theta) -> np.ndarray:
    """(N,) yaw angles [rad] -> (N, 3, 3) rotations about z."""
    theta = np.atleast_1d(np.asarray(theta, dtype=np.float64))
    c, s = np.cos(theta), np.sin(theta)
    R = np.zeros(theta.shape + (3, 3))
    R[..., 0, 0], R[..., 0, 1], R[..., 1, 0], R[..., 1, 1], R[..., 2, 2] = c, -s, s, c, 1.0
    return R


def compose(p_a, R_a, p_b, R_b):
    """(T_a * T_b): p = R_a p_b + p_a, R = R_a R_b. Broadcasts over leading dims."""
    return np.einsum("...ij,...j->...i", R_a, p_b) + p_a, R_a @ R_b


def invert(p, R):
    """T^-1: (-R^T p, R^T)."""
    Rt = np.swapaxes(R, -1, -2)
    return -np.einsum("...ij,...j->...i", Rt, p), Rt


def minimum_jerk(tau: np.ndarray) -> np.ndarray:
    """Minimum-jerk time scaling s(tau) = 10 tau^3 - 15 tau^4 + 6 tau^5 on tau in [0, 1]."""
    tau = np.clip(tau, 0.0, 1.0)
    return tau**3 * (10.0 - 15.0 * tau + 6.0 * tau * tau)


def interp_poses(p0, R0, p1, R1, alpha):
    """Pose interpolation: positions lerped, rotations slerped. p (N, 3), R (N, 3, 3), alpha (N,)."""
    alpha = np.asarray(alpha, dtype=np.float64)
    p = p0 + alpha[:, None] * (p1 - p0)
    q = kernels.quat_slerp(kernels.matrix_to_quat(R0), kernels.matrix_to_quat(R1), alpha)
    R = kernels.quat_to_matrix(q)
    # slerp at alpha = 0 or 1 must give back the endpoint itself, not its quaternion round trip
    R = np.where((alpha == 0.0)[:, None, None], R0, R)
    R = np.where((alpha == 1.0)[:, None, None], R1, R)
    return p, R


def frame_interp_weights(frame_pos: np.ndarray, num_frames: int):
    """Fractional frame indices (M,) in [0, T-1] -> (i0 (M,), i1 (M,), alpha (M,)) for interpolation."""
    u = np.clip(np.asarray(frame_pos, dtype=np.float64), 0.0, num_frames - 1)
    i0 = np.minimum(np.floor(u).astype(np.int64), num_frames - 2)
    alpha = u - i0
    return i0, i0 + 1, alpha


def sample_track(pos, rot, frame_pos, extra=None):
    """Sample a pose track (T, 3), (T, 3, 3) at fractional frame indices (M,): lerp + slerp.

    ``extra`` (T, ...) arrays (keypoints) are lerped. Returns (pos (M, 3), rot (M, 3, 3), extra (M, ...) or None).
    """
    i0, i1, a = frame_interp_weights(frame_pos, pos.shape[0])
    p, R = interp_poses(pos[i0], rot[i0], pos[i1], rot[i1], a)
    if extra is None:
        return p, R, None
    aa = a.reshape((-1,) + (1,) * (extra.ndim - 1))
    return p, R, extra[i0] + aa * (extra[i1] - extra[i0])


def resample_trajectory(traj, num_frames: int | None = None, fps: float | None = None):
    """Resample a trajectory to ``num_frames`` frames over the same duration, or to a new frame rate ``fps``.

    Positions and keypoints are lerped, rotations slerped; the first and last frames are kept exactly.
    Returns a new Trajectory whose meta.fps is the new frame rate.
    """
    from dataclasses import replace

    from dsr.data.schema import Trajectory

    T = traj.num_frames
    duration = (T - 1) / traj.meta.fps
    if (num_frames is None) == (fps is None):
        raise ValueError("resample_trajectory: give exactly one of num_frames and fps")
    if num_frames is None:
        num_frames = int(np.floor(duration * fps + 1e-9)) + 1
    if num_frames < 2:
        raise ValueError(f"resample_trajectory: num_frames: expected >= 2, got {num_frames}")
    new_fps = (num_frames - 1) / duration if fps is None else float(fps)
    u = np.arange(num_frames) * (traj.meta.fps / new_fps)
    if fps is None:
        u = np.linspace(0.0, T - 1, num_frames)
    wp, wR, kp = sample_track(traj.wrist_pos, traj.wrist_rot, u, traj.keypoints)
    op, oR, _ = sample_track(traj.object_pos, traj.object_rot, u)
    return Trajectory(wp, wR, op, oR, kp, replace(traj.meta, fps=new_fps))
