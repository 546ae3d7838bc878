"""NumPy reference of the Franka Panda arm kinematics kernels (``cpp/src/arm_kinematics.cpp``): forward
kinematics, the geometric Jacobian and damped-least-squares IK, with the same operations and branches as the
C++ code so that results agree to ~1e-12 (the tests ask for 1e-9). Batched and vectorized over N; the IK loops
over iterations only, never over rows.

Kinematics: modified (Craig) DH, T_{i-1,i} = RotX(alpha_i) TransX(a_i) RotZ(q_i) TransZ(d_i), then the fixed
flange step (q = 0), then T_tool_to_flange. The chain starts at T_base_to_world. Every output is in the world.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dsr.reference.rotation import matrix_to_axis_angle, matrix_to_quat, quat_to_matrix

__all__ = ["NUM_JOINTS", "ArmIkSettings", "ArmGeometry", "ArmIkResult", "as_pose", "forward_kinematics", "fk",
           "jacobian", "ik"]

NUM_JOINTS = 7


@dataclass(frozen=True)
class ArmIkSettings:
    """Settings of the damped-least-squares IK; the defaults equal the C++ ``dsr::ArmIkSettings`` defaults.

    Each iteration solves (J J^T + lambda^2 I) y = e, dq = J^T y, with the adaptive damping
    lambda^2 = damping^2 + error_damping * 0.5 |e|^2 (Levenberg-Marquardt style, after Sugihara 2011): strong
    far from the target, vanishing near it so the last steps are Gauss-Newton.
    """

    damping: float = 1e-3  #: floor of lambda, keeps J J^T + lambda^2 I positive definite at singularities [-]
    error_damping: float = 1.0  #: weight of the squared error in lambda^2 [1/m^2 or 1/rad^2]
    max_iterations: int = 50  #: cap on the number of updates per row
    tol_position: float = 1e-5  #: converged when |p_target - p_tool| < tol_position [m] ...
    tol_rotation: float = 1e-4  #: ... and |log(R_target R_tool^T)| < tol_rotation [rad]
    max_step: float = 0.5  #: largest |dq_j| of one update; a longer step is scaled down uniformly [rad]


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


@dataclass(frozen=True)
class ArmGeometry:
    """The arm's constants as the kernels use them. Arrays (7,) unless stated."""

    a: np.ndarray
    d: np.ndarray
    alpha: np.ndarray
    cos_alpha: np.ndarray
    sin_alpha: np.ndarray
    q_min: np.ndarray
    q_max: np.ndarray
    flange_dh: np.ndarray  # (3,) [a, d, alpha]
    R_base_to_world: np.ndarray  # (3, 3)
    t_base_to_world: np.ndarray  # (3,)
    R_tool_to_flange: np.ndarray  # (3, 3)
    t_tool_to_flange: np.ndarray  # (3,)

    @classmethod
    def from_arrays(cls, a, d, alpha, q_min, q_max, flange_dh, T_base_to_world=None, T_tool_to_flange=None):
        R_b, t_b = as_pose(T_base_to_world, "T_base_to_world")
        R_t, t_t = as_pose(T_tool_to_flange, "T_tool_to_flange")
        f = lambda x: np.array(x, dtype=np.float64)  # noqa: E731
        alpha = f(alpha)
        return cls(a=f(a), d=f(d), alpha=alpha, cos_alpha=np.cos(alpha), sin_alpha=np.sin(alpha), q_min=f(q_min),
                   q_max=f(q_max), flange_dh=f(flange_dh), R_base_to_world=R_b, t_base_to_world=t_b,
                   R_tool_to_flange=R_t, t_tool_to_flange=t_t)

    @classmethod
    def from_description(cls, desc=None, T_base_to_world=None, T_tool_to_flange=None) -> "ArmGeometry":
        """From a ``RobotDescription`` or its ``.arm`` (None: the shipped default)."""
        if desc is None:
            from dsr.robot.description import load_description

            desc = load_description()
        arm = getattr(desc, "arm", desc)
        return cls.from_arrays(arm.a, arm.d, arm.alpha, arm.q_min, arm.q_max, arm.flange_dh, T_base_to_world,
                               T_tool_to_flange)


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


@dataclass(frozen=True)
class ArmIkResult:
    """q (N, 7); pos_err (N,) [m]; rot_err (N,) [rad]; iterations (N,) int32; converged (N,) uint8."""

    q: np.ndarray
    pos_err: np.ndarray
    rot_err: np.ndarray
    iterations: np.ndarray
    converged: np.ndarray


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
