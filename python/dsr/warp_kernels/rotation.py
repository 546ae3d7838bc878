"""Rotation functions of one row (Warp ``@wp.func``), the subset the device step needs, with the conventions and
branches of ``dsr.torch_kernels.rotation`` / ``cpp/src/rotation.cpp`` (docs/conventions.md): quaternions are
``vec4`` (w, x, y, z), returned with w >= 0; matrices ``mat33`` act on column vectors; rot6d
``[R00, R10, R20, R01, R11, R21]``; rotation vectors with angle in [0, pi].

``funcs(real)`` builds them once per precision; the kernel ``quat_to_matrix_kernel(real)`` maps (N, 4) -> (N, 3, 3).
"""

import functools
from types import SimpleNamespace

from dsr.warp_kernels._common import reals, require_warp

__all__ = ["SMALL_ANGLE", "funcs", "quat_to_matrix_kernel"]

#: Below this angle the closed forms lose precision and the Taylor series are exact (as in rotation.cpp).
SMALL_ANGLE = 1e-4


@functools.cache
def funcs(real) -> SimpleNamespace:
    """The rotation ``wp.func``s in precision ``real``: quat_to_matrix, matrix_to_quat, axis_angle_to_matrix
    (exp), matrix_to_axis_angle (log), geodesic_angle, quat_multiply, quat_log (of a unit quaternion),
    column (of a matrix)."""
    wp = require_warp()
    T = reals(real)
    vec3, vec4, mat33 = T.vec3, T.vec4, T.mat33
    small_angle = real(SMALL_ANGLE)

    @wp.func
    def column(R: mat33, j: int):
        return vec3(R[0, j], R[1, j], R[2, j])

    @wp.func
    def vee_antisymmetric(R: mat33):
        return vec3(R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1])

    @wp.func
    def trace(R: mat33):
        return R[0, 0] + R[1, 1] + R[2, 2]

    @wp.func
    def quat_to_matrix(q_in: vec4):
        """q (w, x, y, z), normalized first -> R."""
        q = q_in / wp.sqrt(wp.dot(q_in, q_in))
        w, x, y, z = q[0], q[1], q[2], q[3]
        one, two = real(1.0), real(2.0)
        return mat33(one - two * (y * y + z * z), two * (x * y - w * z), two * (x * z + w * y),
                     two * (x * y + w * z), one - two * (x * x + z * z), two * (y * z - w * x),
                     two * (x * z - w * y), two * (y * z + w * x), one - two * (x * x + y * y))

    @wp.func
    def matrix_to_quat(R: mat33):
        """R -> q (w, x, y, z), w >= 0 (Shepperd's method, the C++ branch order)."""
        tr = trace(R)
        d0, d1, d2 = R[0, 0], R[1, 1], R[2, 2]
        one, quarter, two = real(1.0), real(0.25), real(2.0)
        q = vec4()
        if tr >= d0 and tr >= d1 and tr >= d2:
            s = two * wp.sqrt(wp.max(one + tr, real(0.0)))
            q = vec4(quarter * s, (R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s)
        elif d0 >= d1 and d0 >= d2:
            s = two * wp.sqrt(wp.max(one + d0 - d1 - d2, real(0.0)))
            q = vec4((R[2, 1] - R[1, 2]) / s, quarter * s, (R[0, 1] + R[1, 0]) / s, (R[0, 2] + R[2, 0]) / s)
        elif d1 >= d2:
            s = two * wp.sqrt(wp.max(one + d1 - d0 - d2, real(0.0)))
            q = vec4((R[0, 2] - R[2, 0]) / s, (R[0, 1] + R[1, 0]) / s, quarter * s, (R[1, 2] + R[2, 1]) / s)
        else:
            s = two * wp.sqrt(wp.max(one + d2 - d0 - d1, real(0.0)))
            q = vec4((R[1, 0] - R[0, 1]) / s, (R[0, 2] + R[2, 0]) / s, (R[1, 2] + R[2, 1]) / s, quarter * s)
        q = q / wp.sqrt(wp.dot(q, q))
        if q[0] < real(0.0):
            q = -q
        return q

    @wp.func
    def skew(v: vec3):
        z = real(0.0)
        return mat33(z, -v[2], v[1], v[2], z, -v[0], -v[1], v[0], z)

    @wp.func
    def axis_angle_to_matrix(v: vec3):
        """Rotation vector [rad] -> R (Rodrigues; Taylor series below SMALL_ANGLE)."""
        theta2 = wp.dot(v, v)
        a = real(0.0)
        b = real(0.0)
        if theta2 < small_angle * small_angle:
            a = real(1.0) - theta2 / real(6.0) + theta2 * theta2 / real(120.0)
            b = real(0.5) - theta2 / real(24.0) + theta2 * theta2 / real(720.0)
        else:
            theta = wp.sqrt(theta2)
            a = wp.sin(theta) / theta
            b = (real(1.0) - wp.cos(theta)) / (theta * theta)
        K = skew(v)
        return wp.identity(n=3, dtype=real) + a * K + b * (K * K)

    @wp.func
    def matrix_to_axis_angle(R: mat33):
        """R -> rotation vector, angle in [0, pi] (axis from the symmetric part near pi, as the C++ kernel)."""
        v = vee_antisymmetric(R)  # 2 sin(theta) axis
        s = real(0.5) * wp.length(v)
        c = wp.clamp(real(0.5) * (trace(R) - real(1.0)), real(-1.0), real(1.0))
        theta = wp.atan2(s, c)
        if theta < small_angle:
            return (real(0.5) + theta * theta / real(12.0)) * v
        if c > real(-0.99):
            return (theta / (real(2.0) * s)) * v
        B = real(0.5) * (R + wp.transpose(R)) - c * wp.identity(n=3, dtype=real)
        k = int(0)  # the first largest diagonal entry (torch.argmax)
        if B[1, 1] > B[0, 0]:
            k = 1
        if B[2, 2] > B[k, k]:
            k = 2
        axis = vec3(B[0, k], B[1, k], B[2, k])
        axis = axis / wp.length(axis)
        if wp.dot(axis, v) < real(0.0):
            axis = -axis
        return theta * axis

    @wp.func
    def geodesic_angle(R0: mat33, R1: mat33):
        """Angle of R0^T R1 in [0, pi]."""
        A = wp.transpose(R0) * R1
        return wp.atan2(real(0.5) * wp.length(vee_antisymmetric(A)), real(0.5) * (trace(A) - real(1.0)))

    @wp.func
    def quat_multiply(a: vec4, b: vec4):
        """Hamilton product a (x) b, (w, x, y, z)."""
        return vec4(a[0] * b[0] - a[1] * b[1] - a[2] * b[2] - a[3] * b[3],
                    a[0] * b[1] + a[1] * b[0] + a[2] * b[3] - a[3] * b[2],
                    a[0] * b[2] - a[1] * b[3] + a[2] * b[0] + a[3] * b[1],
                    a[0] * b[3] + a[1] * b[2] - a[2] * b[1] + a[3] * b[0])

    @wp.func
    def quat_log(q_in: vec4):
        """Rotation vector of a unit quaternion, shortest arc (the sign with w >= 0 is used)."""
        q = q_in
        if q[0] < real(0.0):
            q = -q
        w = q[0]
        v = vec3(q[1], q[2], q[3])
        vnorm2 = wp.dot(v, v)
        scale = real(0.0)
        if vnorm2 < real(0.25) * small_angle * small_angle:
            r2 = vnorm2 / (w * w)
            scale = (real(2.0) / w) * (real(1.0) - r2 / real(3.0) + r2 * r2 / real(5.0))
        else:
            vnorm = wp.sqrt(vnorm2)
            scale = real(2.0) * wp.atan2(vnorm, w) / vnorm
        return scale * v

    return SimpleNamespace(column=column, quat_to_matrix=quat_to_matrix, matrix_to_quat=matrix_to_quat,
                           axis_angle_to_matrix=axis_angle_to_matrix, matrix_to_axis_angle=matrix_to_axis_angle,
                           geodesic_angle=geodesic_angle, quat_multiply=quat_multiply, quat_log=quat_log, skew=skew)


@functools.cache
def quat_to_matrix_kernel(real):
    """Kernel, one thread per row: ``quat`` (N,) vec4 (w, x, y, z; need not be unit) -> ``R`` (N,) mat33."""
    wp = require_warp()
    T = reals(real)
    rot = funcs(real)

    @wp.kernel(module="unique")
    def quat_to_matrix_rows(quat: wp.array(dtype=T.vec4), R: wp.array(dtype=T.mat33)):
        i = wp.tid()
        R[i] = rot.quat_to_matrix(quat[i])

    return quat_to_matrix_rows
