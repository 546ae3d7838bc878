"""Rotation conversions in torch, the subset the control step needs, with the conventions and branches of
``cpp/src/rotation.cpp`` (docs/conventions.md): rot6d = the first two matrix columns stored column after column
``[R00, R10, R20, R01, R11, R21]``, decoded by Gram-Schmidt; quaternions ``[w, x, y, z]``, returned with w >= 0;
rotation vectors with angle in [0, pi]; matrices (3, 3) acting on column vectors.

Every function takes tensors of shape (..., k) (any leading dimensions, on any device, any floating dtype) and
returns tensors on the same device and dtype. Branches are selected per element with ``torch.where``: no Python
loop over rows, no host synchronization.
"""
from __future__ import annotations

import torch

from dsr.torch_kernels._common import check

__all__ = [
    "SMALL_ANGLE",
    "skew",
    "rot6d_to_matrix",
    "matrix_to_rot6d",
    "quat_to_matrix",
    "matrix_to_quat",
    "axis_angle_to_matrix",
    "matrix_to_axis_angle",
    "quat_slerp",
    "geodesic_angle",
    "quat_multiply",
]

#: Below this angle the closed forms lose precision and the Taylor series are exact (as in rotation.cpp).
SMALL_ANGLE = 1e-4


def _norm(v: torch.Tensor, keepdim: bool = False) -> torch.Tensor:
    return torch.sqrt(torch.sum(v * v, dim=-1, keepdim=keepdim))


def _cross(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    ax, ay, az = a.unbind(-1)
    bx, by, bz = b.unbind(-1)
    return torch.stack([ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx], dim=-1)


def skew(v: torch.Tensor) -> torch.Tensor:
    """v (..., 3) -> the cross-product matrices [v]x (..., 3, 3)."""
    x, y, z = v.unbind(-1)
    zero = torch.zeros_like(x)
    return torch.stack([zero, -z, y, z, zero, -x, -y, x, zero], dim=-1).reshape(v.shape[:-1] + (3, 3))


def _vee_antisymmetric(R: torch.Tensor) -> torch.Tensor:
    return torch.stack([R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0], R[..., 1, 0] - R[..., 0, 1]], -1)


def _trace(R: torch.Tensor) -> torch.Tensor:
    return R[..., 0, 0] + R[..., 1, 1] + R[..., 2, 2]


def _eye_like(R: torch.Tensor) -> torch.Tensor:
    return torch.eye(3, dtype=R.dtype, device=R.device)


def rot6d_to_matrix(rot6d: torch.Tensor) -> torch.Tensor:
    """rot6d (..., 6) -> R (..., 3, 3): Gram-Schmidt on the two stored columns."""
    rot6d = check(rot6d, "rot6d", (6,), leading=True)
    a1, a2 = rot6d[..., 0:3], rot6d[..., 3:6]
    b1 = a1 / _norm(a1, keepdim=True)
    b2 = a2 - torch.sum(b1 * a2, -1, keepdim=True) * b1
    b2 = b2 / _norm(b2, keepdim=True)
    return torch.stack([b1, b2, _cross(b1, b2)], dim=-1)


def matrix_to_rot6d(R: torch.Tensor) -> torch.Tensor:
    """R (..., 3, 3) -> rot6d (..., 6) = [R00, R10, R20, R01, R11, R21]."""
    R = check(R, "R", (3, 3), leading=True)
    return torch.cat([R[..., :, 0], R[..., :, 1]], dim=-1)


def quat_to_matrix(quat_wxyz: torch.Tensor) -> torch.Tensor:
    """quat_wxyz (..., 4) -> R (..., 3, 3); the quaternion is normalized first."""
    q = check(quat_wxyz, "quat_wxyz", (4,), leading=True)
    q = q / _norm(q, keepdim=True)
    w, x, y, z = q.unbind(-1)
    return torch.stack([
        1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
        2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
        2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y),
    ], dim=-1).reshape(q.shape[:-1] + (3, 3))


def matrix_to_quat(R: torch.Tensor) -> torch.Tensor:
    """R (..., 3, 3) -> quat_wxyz (..., 4) with w >= 0 (Shepperd's method, the C++ branch order)."""
    R = check(R, "R", (3, 3), leading=True)
    tr = _trace(R)
    d0, d1, d2 = R[..., 0, 0], R[..., 1, 1], R[..., 2, 2]
    b0 = (tr >= d0) & (tr >= d1) & (tr >= d2)
    b1 = ~b0 & (d0 >= d1) & (d0 >= d2)
    b2 = ~b0 & ~b1 & (d1 >= d2)
    r21_m, r02_m, r10_m = R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0], R[..., 1, 0] - R[..., 0, 1]
    r01_p, r02_p, r12_p = R[..., 0, 1] + R[..., 1, 0], R[..., 0, 2] + R[..., 2, 0], R[..., 1, 2] + R[..., 2, 1]
    # Untaken branches may take the root of a negative number; clamping keeps them finite (they are discarded).
    s0 = 2.0 * torch.sqrt(torch.clamp(1.0 + tr, min=0.0))
    s1 = 2.0 * torch.sqrt(torch.clamp(1.0 + d0 - d1 - d2, min=0.0))
    s2 = 2.0 * torch.sqrt(torch.clamp(1.0 + d1 - d0 - d2, min=0.0))
    s3 = 2.0 * torch.sqrt(torch.clamp(1.0 + d2 - d0 - d1, min=0.0))
    c0 = torch.stack([0.25 * s0, r21_m / s0, r02_m / s0, r10_m / s0], -1)
    c1 = torch.stack([r21_m / s1, 0.25 * s1, r01_p / s1, r02_p / s1], -1)
    c2 = torch.stack([r02_m / s2, r01_p / s2, 0.25 * s2, r12_p / s2], -1)
    c3 = torch.stack([r10_m / s3, r02_p / s3, r12_p / s3, 0.25 * s3], -1)
    q = torch.where(b0[..., None], c0, torch.where(b1[..., None], c1, torch.where(b2[..., None], c2, c3)))
    q = q / _norm(q, keepdim=True)
    return torch.where(q[..., :1] < 0.0, -q, q)


def axis_angle_to_matrix(rotvec: torch.Tensor) -> torch.Tensor:
    """rotvec (..., 3) -> R (..., 3, 3), the exponential map (Rodrigues, Taylor series near zero)."""
    rotvec = check(rotvec, "rotvec", (3,), leading=True)
    theta2 = torch.sum(rotvec * rotvec, -1)
    small = theta2 < SMALL_ANGLE * SMALL_ANGLE
    theta = torch.sqrt(torch.where(small, torch.ones_like(theta2), theta2))
    a = torch.where(small, 1.0 - theta2 / 6.0 + theta2 * theta2 / 120.0, torch.sin(theta) / theta)
    b = torch.where(small, 0.5 - theta2 / 24.0 + theta2 * theta2 / 720.0, (1.0 - torch.cos(theta)) / (theta * theta))
    K = skew(rotvec)
    return _eye_like(K) + a[..., None, None] * K + b[..., None, None] * (K @ K)


def matrix_to_axis_angle(R: torch.Tensor) -> torch.Tensor:
    """R (..., 3, 3) -> rotvec (..., 3), the logarithm map with angle in [0, pi] (axis from the symmetric part
    near pi, as the C++ kernel)."""
    R = check(R, "R", (3, 3), leading=True)
    v = _vee_antisymmetric(R)  # 2 sin(theta) axis
    s = 0.5 * _norm(v)
    c = torch.clamp(0.5 * (_trace(R) - 1.0), -1.0, 1.0)
    theta = torch.atan2(s, c)
    small = (0.5 + theta * theta / 12.0)[..., None] * v
    s_safe = torch.where(s > 0.0, s, torch.ones_like(s))
    general = (theta / (2.0 * s_safe))[..., None] * v
    B = 0.5 * (R + R.transpose(-1, -2)) - c[..., None, None] * _eye_like(R)
    k = torch.argmax(torch.diagonal(B, dim1=-2, dim2=-1), dim=-1)
    axis = torch.gather(B, -1, k[..., None, None].expand(B.shape[:-1] + (1,)))[..., 0]
    axis = axis / _norm(axis, keepdim=True)
    axis = torch.where(torch.sum(axis * v, -1, keepdim=True) < 0.0, -axis, axis)
    out = torch.where((c > -0.99)[..., None], general, theta[..., None] * axis)
    return torch.where((theta < SMALL_ANGLE)[..., None], small, out)


def quat_slerp(q0_wxyz: torch.Tensor, q1_wxyz: torch.Tensor, t) -> torch.Tensor:
    """Shortest-arc slerp. q0_wxyz, q1_wxyz (..., 4), t a scalar or a tensor of shape (...) -> (..., 4), w >= 0
    (t outside [0, 1] extrapolates)."""
    q0 = check(q0_wxyz, "q0_wxyz", (4,), leading=True)
    q1 = check(q1_wxyz, "q1_wxyz", (4,), leading=True, like=q0)
    if q1.shape != q0.shape:
        raise ValueError(f"q1_wxyz: expected shape {tuple(q0.shape)} (that of q0_wxyz), got {tuple(q1.shape)}")
    if isinstance(t, torch.Tensor):
        t = check(t, "t", (), leading=True, like=q0)
        if t.dim() != 0 and t.shape != q0.shape[:-1]:
            raise ValueError(f"t: expected a scalar or shape {tuple(q0.shape[:-1])}, got {tuple(t.shape)}")
        t = torch.broadcast_to(t, q0.shape[:-1])[..., None]
    else:
        t = float(t)  # a Python number stays on the host: nothing to upload
    q0 = q0 / _norm(q0, keepdim=True)
    q1 = q1 / _norm(q1, keepdim=True)
    dot = torch.sum(q0 * q1, -1, keepdim=True)
    q1 = torch.where(dot < 0.0, -q1, q1)
    dot = torch.abs(dot)
    close = dot > 1.0 - 1e-12
    omega = torch.acos(torch.clamp(dot, max=1.0))
    sin_omega = torch.where(close, torch.ones_like(omega), torch.sin(omega))
    q_arc = (torch.sin((1.0 - t) * omega) / sin_omega) * q0 + (torch.sin(t * omega) / sin_omega) * q1
    q = torch.where(close, (1.0 - t) * q0 + t * q1, q_arc)
    q = q / _norm(q, keepdim=True)
    return torch.where(q[..., :1] < 0.0, -q, q)


def geodesic_angle(R0: torch.Tensor, R1: torch.Tensor) -> torch.Tensor:
    """Angle of R0^T R1 in [0, pi]. R0, R1 (..., 3, 3) -> (...)."""
    R0 = check(R0, "R0", (3, 3), leading=True)
    R1 = check(R1, "R1", (3, 3), leading=True, like=R0)
    A = R0.transpose(-1, -2) @ R1
    return torch.atan2(0.5 * _norm(_vee_antisymmetric(A)), 0.5 * (_trace(A) - 1.0))


def quat_multiply(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Hamilton product a (x) b of quaternions [w, x, y, z], (..., 4) each (broadcast)."""
    aw, ax, ay, az = a.unbind(-1)
    bw, bx, by, bz = b.unbind(-1)
    return torch.stack([
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    ], dim=-1)
