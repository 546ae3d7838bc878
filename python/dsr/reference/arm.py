"""NumPy reference of the Franka Panda arm kinematics kernels (``cpp/src/arm_kinematics.cpp``): forward
kinematics, the geometric Jacobian and damped-least-squares IK, with the same operations and branches as the
C++ code so that results agree to ~1e-12 (the tests ask for 1e-9). Batched and vectorized over N; the IK loops
over iterations only, never over rows.

Kinematics: modified (Craig) DH, T_{i-1,i} = RotX(alpha_i) TransX(a_i) RotZ(q_i) TransZ(d_i), then the fixed
flange step (q = 0), then T_tool_to_flange. The chain starts at T_base_to_world. Every output is in the world.

The data classes (``ArmGeometry``, ``ArmIkSettings``, ``ArmIkResult``) and ``as_pose`` are the C++ wrapper's
(``dsr.kernels.arm``, ``dsr.kernels.pose``), so both implementations take the same constants.
"""
from __future__ import annotations

import numpy as np

from dsr.kernels.arm import NUM_JOINTS, ArmGeometry, ArmIkResult, ArmIkSettings
from dsr.kernels.pose import as_pose  # noqa: F401
from dsr.reference.rotation import matrix_to_axis_angle, matrix_to_quat, quat_to_matrix

__all__ = ["NUM_JOINTS", "ArmIkSettings", "ArmGeometry", "ArmIkResult", "as_pose", "forward_kinematics", "fk",
           "jacobian", "ik"]


def _dh_step(R, p, a, d, ca, sa, cq, sq):
    """Right-multiplies (R, p) by RotX(alpha) TransX(a) RotZ(q) TransZ(d), column by column as the C++ code."""
    c0, c1, c2 = R[..., 0], R[..., 1], R[..., 2]
    p = p + a * c0
    y = ca * c1 + sa * c2
    z = ca * c2 - sa * c1
    x_new = cq[..., None] * c0 + sq[..., None] * y
    y_new = cq[..., None] * y - sq[..., None] * c0
    p = p + d * z
    return np.stack([x_new, y_new, z], axis=-1), p


def forward_kinematics(geom: ArmGeometry, q: np.ndarray):
    """All frames in the world for q (N, 7).

    Returns:
        axes (N, 7, 3): joint z axes; origins (N, 7, 3): joint frame origins;
        R_flange (N, 3, 3), p_flange (N, 3); R_tool (N, 3, 3), p_tool (N, 3).
    """
    q = np.asarray(q, dtype=np.float64)
    n = q.shape[0]
    R = np.broadcast_to(geom.R_base_to_world, (n, 3, 3))
    p = np.broadcast_to(geom.t_base_to_world, (n, 3))
    cq, sq = np.cos(q), np.sin(q)
    axes = np.empty((n, NUM_JOINTS, 3))
    origins = np.empty((n, NUM_JOINTS, 3))
    for i in range(NUM_JOINTS):
        R, p = _dh_step(R, p, geom.a[i], geom.d[i], geom.cos_alpha[i], geom.sin_alpha[i], cq[:, i], sq[:, i])
        axes[:, i] = R[..., 2]
        origins[:, i] = p
    fa, fd, falpha = geom.flange_dh
    R_f, p_f = _dh_step(R, p, fa, fd, np.cos(falpha), np.sin(falpha), np.ones(n), np.zeros(n))
    R_t = R_f @ geom.R_tool_to_flange
    p_t = p_f + R_f @ geom.t_tool_to_flange
    return axes, origins, R_f, p_f, R_t, p_t


def fk(geom: ArmGeometry, q: np.ndarray, frame: str = "tool") -> tuple[np.ndarray, np.ndarray]:
    """q (N, 7) -> position (N, 3) and quaternion wxyz (N, 4) of the tool (or flange) frame in the world."""
    _, _, R_f, p_f, R_t, p_t = forward_kinematics(geom, q)
    if frame == "flange":
        return p_f, matrix_to_quat(R_f)
    if frame != "tool":
        raise ValueError(f"frame: expected 'tool' or 'flange', got {frame!r}")
    return p_t, matrix_to_quat(R_t)


def _jacobian_from_frames(axes, origins, p_tool):
    J = np.empty(axes.shape[:1] + (6, NUM_JOINTS))
    J[:, 0:3, :] = np.swapaxes(np.cross(axes, p_tool[:, None, :] - origins), 1, 2)
    J[:, 3:6, :] = np.swapaxes(axes, 1, 2)
    return J


def jacobian(geom: ArmGeometry, q: np.ndarray) -> np.ndarray:
    """q (N, 7) -> geometric Jacobian (N, 6, 7) of the tool frame in the world, rows [linear; angular]."""
    axes, origins, _, _, _, p_t = forward_kinematics(geom, q)
    return _jacobian_from_frames(axes, origins, p_t)


def ik(geom: ArmGeometry, target_pos, target_quat, q_init, settings: ArmIkSettings | None = None) -> ArmIkResult:
    """Damped-least-squares IK of the tool frame to (target_pos (N, 3), target_quat wxyz (N, 4)) in the world,
    from the warm start q_init (N, 7) (clamped to the limits first). Every update is clamped to the joint limits.

    Error: e = [p_target - p_tool; log(R_target R_tool^T)] (world frame, matching the Jacobian's rows). A row
    stops once both errors are under the tolerances, or after ``max_iterations`` updates; the reported errors
    are those of the returned q.
    """
    s = settings or ArmIkSettings()
    target_pos = np.asarray(target_pos, dtype=np.float64)
    R_target = quat_to_matrix(np.asarray(target_quat, dtype=np.float64))
    q = np.clip(np.asarray(q_init, dtype=np.float64), geom.q_min, geom.q_max)
    n = q.shape[0]
    pos_err = np.zeros(n)
    rot_err = np.zeros(n)
    iterations = np.zeros(n, dtype=np.int32)
    converged = np.zeros(n, dtype=np.uint8)
    active = np.arange(n)
    for it in range(s.max_iterations + 1):
        qa = q[active]
        axes, origins, _, _, R_t, p_t = forward_kinematics(geom, qa)
        e_pos = target_pos[active] - p_t
        e_rot = matrix_to_axis_angle(R_target[active] @ np.swapaxes(R_t, 1, 2))
        pos_err[active] = np.linalg.norm(e_pos, axis=1)
        rot_err[active] = np.linalg.norm(e_rot, axis=1)
        done = (pos_err[active] < s.tol_position) & (rot_err[active] < s.tol_rotation)
        converged[active[done]] = 1
        keep = ~done
        active, qa = active[keep], qa[keep]
        if it == s.max_iterations or active.size == 0:
            break
        J = _jacobian_from_frames(axes[keep], origins[keep], p_t[keep])
        e = np.concatenate([e_pos[keep], e_rot[keep]], axis=1)
        lambda2 = s.damping**2 + s.error_damping * 0.5 * np.sum(e * e, axis=1)
        at_min, at_max = qa <= geom.q_min, qa >= geom.q_max
        locked = np.zeros(qa.shape, dtype=bool)
        for _ in range(NUM_JOINTS):
            Jf = np.where(locked[:, None, :], 0.0, J)
            A = Jf @ np.swapaxes(Jf, 1, 2) + lambda2[:, None, None] * np.eye(6)
            y = np.linalg.solve(A, e[..., None])[..., 0]
            dq = np.einsum("nji,nj->ni", Jf, y)
            pushing_out = ~locked & ((at_min & (dq < 0.0)) | (at_max & (dq > 0.0)))
            if not pushing_out.any():
                break
            locked |= pushing_out
        largest = np.abs(dq).max(axis=1)
        scale = np.where(largest > s.max_step, s.max_step / np.maximum(largest, 1e-300), 1.0)
        q[active] = np.clip(qa + scale[:, None] * dq, geom.q_min, geom.q_max)
        iterations[active] += 1
    return ArmIkResult(q=q, pos_err=pos_err, rot_err=rot_err, iterations=iterations, converged=converged)
