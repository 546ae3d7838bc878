"""Franka Panda arm kinematics of one row (Warp ``@wp.func``), mirrors of ``dsr.torch_kernels.arm`` /
``cpp/src/arm_kinematics.cpp``: forward kinematics of the modified-DH chain, the geometric Jacobian and the
damped-least-squares IK with its adaptive damping, step cap, joint-limit clamping and locking, convergence test
and iteration count.

Chain: T_tool_to_world = T_base_to_world * prod_i [RotX(alpha_i) TransX(a_i) RotZ(q_i) TransZ(d_i)]
* (flange step, q = 0) * T_tool_to_flange. Every output is in the world frame. In the environment the tool frame
is the hand's wrist (root) frame (``ArmKinematics.wrist``) and the base sits at the scene's arm base pose.

``ArmConstants`` (a ``wp.struct`` per precision) holds the geometry (from a ``dsr.kernels.arm.ArmGeometry``) and
the IK settings (a ``dsr.kernels.arm.ArmIkSettings``); ``arm_constants(real, geometry, settings)`` fills
one. One IK solve is a loop of at most ``max_iterations`` updates in the thread: a row stops at its own
convergence (the torch kernel's early exit, sync-free here).
"""

import functools
import math
from types import SimpleNamespace

import numpy as np

from dsr.warp_kernels._common import reals, require_warp
from dsr.warp_kernels.rotation import funcs as rotation_funcs

__all__ = ["funcs", "arm_constants", "fk_kernel", "ik_kernel"]


@functools.cache
def funcs(real) -> SimpleNamespace:
    """``ArmConstants`` and the ``wp.func``s fk_tool, frames, jacobian, damped_step, ik in precision ``real``."""
    wp = require_warp()
    T = reals(real)
    vec3, vec4, vec6, vec7, mat33, mat66, mat67, mat73 = (T.vec3, T.vec4, T.vec6, T.vec7, T.mat33, T.mat66, T.mat67,
                                                          T.mat73)
    rot = rotation_funcs(real)

    @wp.struct
    class ArmConstants:
        """Modified-DH table a, d [m], cos / sin alpha (7,); flange step (a, d, cos alpha, sin alpha); joint limits
        q_min, q_max (7,) [rad]; base in the world (R_base, t_base [m]); tool in the flange (R_tool, t_tool [m]);
        IK settings: damping, error_damping, tol_position [m], tol_rotation [rad], max_step [rad],
        max_iterations."""

        a: vec7
        d: vec7
        ca: vec7
        sa: vec7
        flange: vec4
        q_min: vec7
        q_max: vec7
        R_base: mat33
        t_base: vec3
        R_tool: mat33
        t_tool: vec3
        damping: real
        error_damping: real
        tol_position: real
        tol_rotation: real
        max_step: real
        max_iterations: int

    @wp.func
    def frames(c: ArmConstants, q: vec7):
        """q (7,) [rad] -> (R_tool, p_tool [m], axes (7 rows: the joint z axes), origins (7 rows: the joint frame
        origins [m])), all in the world."""
        axes = mat73()
        origins = mat73()
        R = c.R_base
        p = c.t_base
        c0 = rot.column(R, 0)
        c1 = rot.column(R, 1)
        c2 = rot.column(R, 2)
        for i in range(7):
            cq = wp.cos(q[i])
            sq = wp.sin(q[i])
            # right-multiply by RotX(alpha) TransX(a) RotZ(q) TransZ(d), column by column (the C++ order)
            p = p + c.a[i] * c0
            y = c.ca[i] * c1 + c.sa[i] * c2
            z = c.ca[i] * c2 - c.sa[i] * c1
            x_new = cq * c0 + sq * y
            y_new = cq * y - sq * c0
            c0 = x_new
            c1 = y_new
            c2 = z
            p = p + c.d[i] * z
            axes[i] = c2
            origins[i] = p
        # the flange step at q = 0
        fa, fd, fca, fsa = c.flange[0], c.flange[1], c.flange[2], c.flange[3]
        p = p + fa * c0
        y = fca * c1 + fsa * c2
        z = fca * c2 - fsa * c1
        x_new = real(1.0) * c0 + real(0.0) * y
        y_new = real(1.0) * y - real(0.0) * c0
        p = p + fd * z
        R_f = wp.matrix_from_cols(x_new, y_new, z)
        return R_f * c.R_tool, p + R_f * c.t_tool, axes, origins

    @wp.func
    def fk_tool(c: ArmConstants, q: vec7):
        """q (7,) -> (R_tool, p_tool [m]) in the world."""
        R_tool, p_tool, axes, origins = frames(c, q)
        return R_tool, p_tool

    @wp.func
    def jacobian(axes: mat73, origins: mat73, p_tool: vec3):
        """Geometric Jacobian (6, 7) of the tool point in the world, rows [linear; angular]."""
        J = mat67()
        for i in range(7):
            a = axes[i]
            lever = p_tool - origins[i]
            J[0, i] = a[1] * lever[2] - a[2] * lever[1]
            J[1, i] = a[2] * lever[0] - a[0] * lever[2]
            J[2, i] = a[0] * lever[1] - a[1] * lever[0]
            J[3, i] = a[0]
            J[4, i] = a[1]
            J[5, i] = a[2]
        return J

    @wp.func
    def damped_step(J: mat67, e: vec6, lambda2: real):
        """dq = J^T (J J^T + lambda2 I)^{-1} e, by a Cholesky factorization (as torch's cholesky_ex +
        cholesky_solve)."""
        A = J * wp.transpose(J)
        for i in range(6):
            A[i, i] = A[i, i] + lambda2
        L = mat66()
        for j in range(6):
            s = A[j, j]
            for k in range(j):
                s = s - L[j, k] * L[j, k]
            L[j, j] = wp.sqrt(s)
            for i in range(j + 1, 6):
                t = A[i, j]
                for k in range(j):
                    t = t - L[i, k] * L[j, k]
                L[i, j] = t / L[j, j]
        y = vec6()
        for i in range(6):  # L y = e
            t = e[i]
            for k in range(i):
                t = t - L[i, k] * y[k]
            y[i] = t / L[i, i]
        x = vec6()
        for ii in range(6):  # L^T x = y
            i = 5 - ii
            t = y[i]
            for k in range(i + 1, 6):
                t = t - L[k, i] * x[k]
            x[i] = t / L[i, i]
        return wp.transpose(J) * x

    @wp.func
    def ik(c: ArmConstants, p_target: vec3, q_target: vec4, q_init: vec7):
        """Damped-least-squares IK of the tool frame to (p_target [m], q_target (w, x, y, z)) in the world,
        warm-started at q_init (clamped to the limits first) -> q (7,) within the limits. Per update: errors at q,
        converged when |e_pos| < tol_position and |e_rot| < tol_rotation, else the damped step (lambda^2 =
        damping^2 + error_damping |e|^2 / 2), the joints on a limit that the step pushes further out locked and
        the step re-solved without them (at most 6 passes), the step capped to max_step, q clamped."""
        R_target = rot.quat_to_matrix(q_target)
        q = wp.min(wp.max(q_init, c.q_min), c.q_max)
        for it in range(c.max_iterations + 1):
            R_tool, p_tool, axes, origins = frames(c, q)
            e_pos = p_target - p_tool
            e_rot = rot.matrix_to_axis_angle(R_target * wp.transpose(R_tool))
            pos_err2 = wp.dot(e_pos, e_pos)
            rot_err2 = wp.dot(e_rot, e_rot)
            done = wp.sqrt(pos_err2) < c.tol_position and wp.sqrt(rot_err2) < c.tol_rotation
            if done or it == c.max_iterations:
                break
            J = jacobian(axes, origins, p_tool)
            e = vec6(e_pos[0], e_pos[1], e_pos[2], e_rot[0], e_rot[1], e_rot[2])
            lambda2 = c.damping * c.damping + c.error_damping * real(0.5) * (pos_err2 + rot_err2)
            dq = damped_step(J, e, lambda2)
            locked = vec7()  # 1: locked
            for _pass in range(6):
                any_new = bool(False)
                for j in range(7):
                    at_min = q[j] <= c.q_min[j]
                    at_max = q[j] >= c.q_max[j]
                    if locked[j] == real(0.0) and ((at_min and dq[j] < real(0.0)) or (at_max and dq[j] > real(0.0))):
                        locked[j] = real(1.0)
                        any_new = True
                if not any_new:
                    break
                J_free = mat67()  # J with the locked columns zeroed
                for j in range(7):
                    if locked[j] == real(0.0):
                        for r in range(6):
                            J_free[r, j] = J[r, j]
                dq = damped_step(J_free, e, lambda2)
            largest = real(0.0)
            for j in range(7):
                largest = wp.max(largest, wp.abs(dq[j]))
            if largest > c.max_step:
                dq = dq * (c.max_step / largest)
            q = wp.min(wp.max(q + dq, c.q_min), c.q_max)
        return q

    return SimpleNamespace(ArmConstants=ArmConstants, frames=frames, fk_tool=fk_tool, jacobian=jacobian,
                           damped_step=damped_step, ik=ik)


def arm_constants(real, geometry, settings):
    """An ``ArmConstants`` of precision ``real`` from a ``dsr.kernels.arm.ArmGeometry`` and
    ``dsr.kernels.arm.ArmIkSettings``."""
    fn = funcs(real)
    T = reals(real)
    c = fn.ArmConstants()
    g = geometry
    v7 = lambda x: T.vec7(*[float(v) for v in np.asarray(x, dtype=np.float64)])  # noqa: E731
    c.a, c.d, c.ca, c.sa = v7(g.a), v7(g.d), v7(g.cos_alpha), v7(g.sin_alpha)
    fa, fd, falpha = (float(x) for x in g.flange_dh)
    c.flange = T.vec4(fa, fd, math.cos(falpha), math.sin(falpha))
    c.q_min, c.q_max = v7(g.q_min), v7(g.q_max)
    c.R_base = T.mat33(*np.asarray(g.R_base_to_world, dtype=np.float64).ravel().tolist())
    c.t_base = T.vec3(*np.asarray(g.t_base_to_world, dtype=np.float64).tolist())
    c.R_tool = T.mat33(*np.asarray(g.R_tool_to_flange, dtype=np.float64).ravel().tolist())
    c.t_tool = T.vec3(*np.asarray(g.t_tool_to_flange, dtype=np.float64).tolist())
    s = settings
    if int(s.max_iterations) < 0:
        raise ValueError(f"max_iterations: expected >= 0, got {s.max_iterations}")
    c.damping, c.error_damping = real(s.damping), real(s.error_damping)
    c.tol_position, c.tol_rotation, c.max_step = real(s.tol_position), real(s.tol_rotation), real(s.max_step)
    c.max_iterations = int(s.max_iterations)
    return c


@functools.cache
def ik_kernel(real):
    """Kernel, one thread per row: ``ik_rows(c, target_pos (N,) vec3 [m], target_quat (N,) vec4 (w, x, y, z),
    q_init (N, 7), q (N, 7) out)``, the IK of ``funcs(real).ik`` (the unit parity tests use it)."""
    wp = require_warp()
    T = reals(real)
    fn = funcs(real)

    @wp.kernel(module="unique")
    def ik_rows(c: fn.ArmConstants, target_pos: wp.array(dtype=T.vec3), target_quat: wp.array(dtype=T.vec4),
                q_init: wp.array2d(dtype=real), q: wp.array2d(dtype=real)):
        i = wp.tid()
        q0 = T.vec7()
        for j in range(7):
            q0[j] = q_init[i, j]
        out = fn.ik(c, target_pos[i], target_quat[i], q0)
        for j in range(7):
            q[i, j] = out[j]

    return ik_rows


@functools.cache
def fk_kernel(real):
    """Kernel, one thread per row: ``fk_rows(c, q (N, 7), pos (N,) vec3 out, quat (N,) vec4 out)``: the tool pose in
    the world (quaternion w, x, y, z, w >= 0)."""
    wp = require_warp()
    T = reals(real)
    fn = funcs(real)
    rot = rotation_funcs(real)

    @wp.kernel(module="unique")
    def fk_rows(c: fn.ArmConstants, q: wp.array2d(dtype=real), pos: wp.array(dtype=T.vec3),
                quat: wp.array(dtype=T.vec4)):
        i = wp.tid()
        qi = T.vec7()
        for j in range(7):
            qi[j] = q[i, j]
        R_tool, p_tool = fn.fk_tool(c, qi)
        pos[i] = p_tool
        quat[i] = rot.matrix_to_quat(R_tool)

    return fk_rows
