"""Prior metrics (Sec. 4.1): the spatial-perturbation sweep of the initial object pose, the first-frame wrist error
against the canonical start pose, and the mean-squared jerk of the wrist.

Sweep: the task's nominal initial object pose (the synthetic demonstrator's object at yaw 0, offset 0) perturbed in
the world by dx, dy (+/-20 cm, 1 cm steps) and a yaw about the world z axis through the object's origin (+/-30 deg,
5 deg steps). ``sweep_o0(..., grid=False)`` varies one axis at a time (41 + 41 + 13 poses, the axis-aligned sweeps
of Fig. 8); ``grid=True`` takes the full product.

Jerk: translational j_t = third finite difference of the wrist position * fps^3 [m/s^3]; rotational: the body-frame
angular velocity w_t = log(R_t^T R_{t+1}) * fps, then its second finite difference * fps^2 [rad/s^3]. Reported per
trajectory as the RMS (root of the mean over frames of |j|^2, so in m/s^3 and rad/s^3) and the mean |j|.
"""
from __future__ import annotations

import numpy as np

from dsr import kernels
from dsr.data.features import FEATURE_SLICES

__all__ = ["nominal_o0", "sweep_offsets", "sweep_o0", "apply_offsets", "offsets_from_o0", "first_frame_wrist_error", "wrist_jerk",
           "jerk_summary"]


def nominal_o0(task: str) -> np.ndarray:
    """(9,) nominal initial object pose of a task [position, rot6d]."""
    from dsr.data.demos import make_demo

    tr = make_demo(task, 0.0, seed=0)
    return np.concatenate([tr.object_pos[0], kernels.matrix_to_rot6d(tr.object_rot[:1])[0]])


def sweep_offsets(xy_range_m=0.20, xy_step_m=0.01, yaw_range_deg=30.0, yaw_step_deg=5.0, grid=False):
    """(M, 3) offsets [dx m, dy m, yaw rad] and (M,) labels ('x', 'y', 'yaw' or 'grid')."""
    nxy = int(round(xy_range_m / xy_step_m))
    nyaw = int(round(yaw_range_deg / yaw_step_deg))
    xs = np.arange(-nxy, nxy + 1) * xy_step_m
    yaws = np.deg2rad(np.arange(-nyaw, nyaw + 1) * yaw_step_deg)
    if grid:
        g = np.stack(np.meshgrid(xs, xs, yaws, indexing="ij"), -1).reshape(-1, 3)
        return g, np.array(["grid"] * len(g))
    z = np.zeros_like(xs)
    off = np.concatenate([np.stack([xs, z, z], 1), np.stack([z, xs, z], 1),
                          np.stack([np.zeros_like(yaws), np.zeros_like(yaws), yaws], 1)])
    return off, np.array(["x"] * len(xs) + ["y"] * len(xs) + ["yaw"] * len(yaws))


def apply_offsets(o0: np.ndarray, offsets: np.ndarray) -> np.ndarray:
    """(9,) nominal pose and (M, 3) [dx, dy, yaw] -> (M, 9): p + (dx, dy, 0), R' = Rz(yaw) R."""
    from dsr.data.poses import rot_z

    p = o0[:3] + np.concatenate([offsets[:, :2], np.zeros((len(offsets), 1))], 1)
    R0 = kernels.rot6d_to_matrix(np.ascontiguousarray(o0[None, 3:9]))[0]
    R = rot_z(offsets[:, 2]) @ R0
    return np.concatenate([p, kernels.matrix_to_rot6d(np.ascontiguousarray(R))], 1)


def offsets_from_o0(o0_nominal: np.ndarray, o0: np.ndarray) -> np.ndarray:
    """The inverse of apply_offsets for poses turned about world z: (9,), (M, 9) -> (M, 3) [dx, dy, yaw]."""
    R0 = kernels.rot6d_to_matrix(np.ascontiguousarray(o0_nominal[None, 3:9]))[0]
    R = kernels.rot6d_to_matrix(np.ascontiguousarray(o0[:, 3:9]))
    dR = R @ R0.T
    return np.stack([o0[:, 0] - o0_nominal[0], o0[:, 1] - o0_nominal[1], np.arctan2(dR[:, 1, 0], dR[:, 0, 0])], 1)


def sweep_o0(task: str, **kw):
    off, labels = sweep_offsets(**kw)
    return apply_offsets(nominal_o0(task), off), off, labels


def first_frame_wrist_error(x: np.ndarray):
    """(N, T, 93) features -> (position error (N,) [m], rotation error (N,) [deg]) of frame 0 against
    ``dsr.data.demos.canonical_start_pose()``."""
    from dsr.data.demos import canonical_start_pose

    p_ref, R_ref = canonical_start_pose()
    p = x[:, 0, FEATURE_SLICES["wrist_pos"]]
    R = kernels.rot6d_to_matrix(np.ascontiguousarray(x[:, 0, FEATURE_SLICES["wrist_rot6d"]]))
    ang = kernels.geodesic_angle(R, np.ascontiguousarray(np.broadcast_to(R_ref, R.shape)))
    return np.linalg.norm(p - p_ref, axis=1), np.rad2deg(ang)


def wrist_jerk(x: np.ndarray, fps):
    """(N, T, 93) features, fps scalar or (N,) -> (translational |j| (N, T-3) [m/s^3], rotational (N, T-3) [rad/s^3])."""
    N, T, _ = x.shape
    fps = np.broadcast_to(np.asarray(fps, np.float64), (N,))[:, None]
    p = x[:, :, FEATURE_SLICES["wrist_pos"]]
    jt = np.linalg.norm(np.diff(p, n=3, axis=1), axis=-1) * fps ** 3
    R = kernels.rot6d_to_matrix(np.ascontiguousarray(x[:, :, FEATURE_SLICES["wrist_rot6d"]].reshape(-1, 6))).reshape(N, T, 3, 3)
    dR = np.swapaxes(R[:, :-1], -1, -2) @ R[:, 1:]
    w = kernels.matrix_to_axis_angle(np.ascontiguousarray(dR.reshape(-1, 3, 3))).reshape(N, T - 1, 3) * fps[..., None]
    jr = np.linalg.norm(np.diff(w, n=2, axis=1), axis=-1) * fps ** 2
    return jt, jr


def jerk_summary(x: np.ndarray, fps) -> dict:
    """Per-trajectory RMS and mean |jerk|, averaged over trajectories, plus their std."""
    jt, jr = wrist_jerk(x, fps)
    rms_t, rms_r = np.sqrt((jt ** 2).mean(1)), np.sqrt((jr ** 2).mean(1))
    return {"trans_rms": float(rms_t.mean()), "trans_rms_std": float(rms_t.std()),
            "rot_rms": float(rms_r.mean()), "rot_rms_std": float(rms_r.std()),
            "trans_mean": float(jt.mean()), "rot_mean": float(jr.mean()),
            "trans_ms": float((jt ** 2).mean()), "rot_ms": float((jr ** 2).mean())}
