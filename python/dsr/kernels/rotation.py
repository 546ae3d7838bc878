"""Batched rotation conversions (C++). Conventions in ``dsr/rotation.hpp``: rot6d = first two columns,
stored column after column; quaternions wxyz with w >= 0 on output; rotation vectors with angle in [0, pi].

Every function accepts a batch (N, ...) or a single item, and an optional preallocated ``out``.
"""
from __future__ import annotations

import numpy as np

from dsr import _core
from dsr.kernels._common import as_batch, prepare_out

__all__ = [
    "rot6d_to_matrix",
    "matrix_to_rot6d",
    "quat_to_matrix",
    "matrix_to_quat",
    "axis_angle_to_matrix",
    "matrix_to_axis_angle",
    "quat_slerp",
    "geodesic_angle",
]


def _unary(kernel, x, name, in_tail, out_tail, out):
    arr, single = as_batch(x, name, in_tail)
    res = prepare_out(None if single else out, "out", (arr.shape[0], *out_tail))
    kernel(arr, res)
    if single:
        if out is not None:
            out[...] = res[0]
            return out
        return res[0]
    return res


def rot6d_to_matrix(rot6d, out=None) -> np.ndarray:
    """rot6d (N, 6) -> R (N, 3, 3), Gram-Schmidt on the two columns."""
    return _unary(_core.rot6d_to_matrix, rot6d, "rot6d", (6,), (3, 3), out)


def matrix_to_rot6d(R, out=None) -> np.ndarray:
    """R (N, 3, 3) -> rot6d (N, 6): [R00, R10, R20, R01, R11, R21]."""
    return _unary(_core.matrix_to_rot6d, R, "R", (3, 3), (6,), out)


def quat_to_matrix(quat_wxyz, out=None) -> np.ndarray:
    """quat_wxyz (N, 4) -> R (N, 3, 3); the quaternion is normalized first."""
    return _unary(_core.quat_to_matrix, quat_wxyz, "quat_wxyz", (4,), (3, 3), out)


def matrix_to_quat(R, out=None) -> np.ndarray:
    """R (N, 3, 3) -> quat_wxyz (N, 4) with w >= 0."""
    return _unary(_core.matrix_to_quat, R, "R", (3, 3), (4,), out)


def axis_angle_to_matrix(rotvec, out=None) -> np.ndarray:
    """rotvec (N, 3) -> R (N, 3, 3), the exponential map."""
    return _unary(_core.axis_angle_to_matrix, rotvec, "rotvec", (3,), (3, 3), out)


def matrix_to_axis_angle(R, out=None) -> np.ndarray:
    """R (N, 3, 3) -> rotvec (N, 3), the logarithm map, angle in [0, pi]."""
    return _unary(_core.matrix_to_axis_angle, R, "R", (3, 3), (3,), out)


def quat_slerp(q0_wxyz, q1_wxyz, t, out=None) -> np.ndarray:
    """Shortest-arc slerp. q0_wxyz, q1_wxyz (N, 4), t (N,) or scalar -> (N, 4), w >= 0."""
    q0, single = as_batch(q0_wxyz, "q0_wxyz", (4,))
    q1, _ = as_batch(q1_wxyz, "q1_wxyz", (4,), n=q0.shape[0])
    n = q0.shape[0]
    t_arr = np.asarray(t, dtype=np.float64)
    t_arr = np.ascontiguousarray(np.broadcast_to(t_arr, (n,)) if t_arr.ndim == 0 else t_arr)
    if t_arr.shape != (n,):
        raise ValueError(f"t: expected a scalar or shape ({n},), got {t_arr.shape}")
    res = prepare_out(None if single else out, "out", (n, 4))
    _core.quat_slerp(q0, q1, t_arr, res)
    return res[0] if single else res


def geodesic_angle(R0, R1, out=None) -> np.ndarray:
    """Angle of R0^T R1 in [0, pi]. R0, R1 (N, 3, 3) -> (N,)."""
    a, single = as_batch(R0, "R0", (3, 3))
    b, _ = as_batch(R1, "R1", (3, 3), n=a.shape[0])
    res = prepare_out(None if single else out, "out", (a.shape[0],))
    _core.geodesic_angle(a, b, res)
    return res[0] if single else res
