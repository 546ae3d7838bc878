"""Task-space residual integration of one row (Warp ``@wp.func``), the mirror of
``dsr.torch_kernels.residual`` / ``cpp/src/residual.cpp`` (paper Sec. 3.4, Table 6), with the device kernel
set's action cleaning in front (``TorchKernels.actions``: non-finite -> 0, clip to [-1, 1]).

Residual layout (18): wrist position (3, world, m), wrist rotation vector (3, rad; world or reference-wrist frame
by ``rotation_composition``), fingertips 4 x 3 (thumb, index, middle, ring; wrist frame, m). Per component j:
u_c = clamp(u_j, -action_clip, action_clip); u_f_j = alpha u_c + (1 - alpha) u_f_j; d_j = clamp(d_j + scale_j u_f_j
dt, lower_j, upper_j).
"""
import functools
from types import SimpleNamespace

import numpy as np

from dsr.warp_kernels._common import reals, require_warp
from dsr.warp_kernels.rotation import funcs as rotation_funcs

__all__ = ["funcs", "residual_constants"]


@functools.cache
def funcs(real) -> SimpleNamespace:
    """``ResidualConstants`` and the ``wp.func``s step_component, apply_rotation in precision ``real``."""
    wp = require_warp()
    T = reals(real)
    rot = rotation_funcs(real)

    @wp.struct
    class ResidualConstants:
        """scale, lower, upper (18,) on the device; alpha, one_minus_alpha (the EMA), dt [s], action_clip (<= 0:
        no clamp), big (the dtype's largest finite value); world (1: dR R_ref, 0: R_ref dR)."""

        scale: wp.array(dtype=real)
        lower: wp.array(dtype=real)
        upper: wp.array(dtype=real)
        alpha: real
        one_minus_alpha: real
        dt: real
        action_clip: real
        big: real
        world: int

    @wp.func
    def step_component(rp: ResidualConstants, j: int, u: real, u_filtered: real, delta: real):
        """Component j of one policy step: the raw action u (cleaned: non-finite -> 0, clip [-1, 1]), the state
        (u_filtered, delta) -> the new (u_filtered, delta)."""
        a = real(0.0)
        if wp.isfinite(u):
            a = wp.clamp(u, real(-1.0), real(1.0))
        if rp.action_clip > real(0.0):
            a = wp.clamp(a, -rp.action_clip, rp.action_clip)
        f = wp.clamp(rp.alpha * a + rp.one_minus_alpha * u_filtered, -rp.big, rp.big)
        d = wp.clamp(delta + rp.scale[j] * f * rp.dt, rp.lower[j], rp.upper[j])
        return f, d

    @wp.func
    def apply_rotation(rp: ResidualConstants, quat_ref: T.vec4, dr: T.vec3):
        """The refined wrist rotation exp(dr) R_ref (world) or R_ref exp(dr) (local) as (w, x, y, z), w >= 0."""
        R_ref = rot.quat_to_matrix(quat_ref)
        dR = rot.axis_angle_to_matrix(dr)
        R = R_ref * dR
        if rp.world != 0:
            R = dR * R_ref
        return rot.matrix_to_quat(R)

    return SimpleNamespace(ResidualConstants=ResidualConstants, step_component=step_component,
                           apply_rotation=apply_rotation)


def residual_constants(real, params, device):
    """A ``ResidualConstants`` of precision ``real`` on the Warp ``device`` from a
    ``dsr.kernels.residual.ResidualParams`` (validated)."""
    wp = require_warp()
    params.to_core()  # the C++ validation: ValueError naming the field
    npr = np.float32 if real == wp.float32 else np.float64
    c = funcs(real).ResidualConstants()
    arr = lambda x: wp.array(np.asarray(x, dtype=np.float64).astype(npr), dtype=real, device=device)  # noqa: E731
    c.scale, c.lower, c.upper = arr(params.scale), arr(params.lower), arr(params.upper)
    c.alpha, c.one_minus_alpha = real(params.alpha), real(1.0 - params.alpha)
    c.dt, c.action_clip = real(params.dt), real(params.action_clip)
    c.big = real(float(np.finfo(npr).max))
    c.world = 1 if params.rotation_composition == "world" else 0
    return c
