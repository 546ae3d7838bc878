"""Quintic task-space interpolation over one policy step, one row (Warp ``@wp.func``), the mirror of
``dsr.torch_kernels.quintic`` / ``cpp/src/quintic.cpp``.

Segment of duration T sampled at t_k = k T / S, k = 1..S. Positions: with s = t / T, e = p1 - p0,
b(s) = 6 s^3 - 8 s^4 + 3 s^5: p(t) = p0 + e b(s) + v0 T (s - b(s)), end velocity v1 = e / T (the next v0).
Rotations: R(t) = R0 exp(phi(t)), phi(t) = phi_end b(s) + w0 T (s - b(s)), phi_end = log(R0^T R1) (shortest arc);
the end body angular velocity phi_end / T (frame R1) is the next w0.

``QuinticConstants`` holds the blend table (b, s - b, T (s - b) per sample, computed in float64 as the C++
BlendTable, then cast), T and S.
"""
import functools
from types import SimpleNamespace

import numpy as np

from dsr.warp_kernels._common import reals, require_warp
from dsr.warp_kernels.rotation import SMALL_ANGLE
from dsr.warp_kernels.rotation import funcs as rotation_funcs

__all__ = ["funcs", "quintic_constants"]


@functools.cache
def funcs(real) -> SimpleNamespace:
    """``QuinticConstants`` and the ``wp.func``s rotation_end, rotation_sample in precision ``real``."""
    wp = require_warp()
    T = reals(real)
    vec3, vec4 = T.vec3, T.vec4
    rot = rotation_funcs(real)
    small_angle = real(SMALL_ANGLE)

    @wp.struct
    class QuinticConstants:
        """b, s_minus_b, T_s_minus_b (S,) per sample k = 1..S; duration T [s]; substeps S."""

        b: wp.array(dtype=real)
        s_minus_b: wp.array(dtype=real)
        T_s_minus_b: wp.array(dtype=real)
        duration: real
        substeps: int

    @wp.func
    def rotation_end(q0_in: vec4, q1_in: vec4):
        """Start and target (w, x, y, z) -> (q0 normalized, q1 normalized, phi_end = log(q0^* q1))."""
        q0 = q0_in / wp.sqrt(wp.dot(q0_in, q0_in))
        q1 = q1_in / wp.sqrt(wp.dot(q1_in, q1_in))
        q0_conj = vec4(q0[0], -q0[1], -q0[2], -q0[3])
        return q0, q1, rot.quat_log(rot.quat_multiply(q0_conj, q1))

    @wp.func
    def rotation_sample(qc: QuinticConstants, k: int, q0: vec4, phi_end: vec3, w0: vec3):
        """Sample k (0-based: t = (k + 1) T / S) of the rotation segment -> (w, x, y, z), w >= 0."""
        phi = phi_end * qc.b[k] + w0 * qc.T_s_minus_b[k]
        theta2 = wp.dot(phi, phi)
        cos_half = real(0.0)
        sin_half_over_theta = real(0.0)
        if theta2 < small_angle * small_angle:
            cos_half = real(1.0) - theta2 / real(8.0) + theta2 * theta2 / real(384.0)
            sin_half_over_theta = real(0.5) - theta2 / real(48.0) + theta2 * theta2 / real(3840.0)
        else:
            theta = wp.sqrt(theta2)
            cos_half = wp.cos(real(0.5) * theta)
            sin_half_over_theta = wp.sin(real(0.5) * theta) / theta
        q_exp = vec4(cos_half, sin_half_over_theta * phi[0], sin_half_over_theta * phi[1],
                     sin_half_over_theta * phi[2])
        q = rot.quat_multiply(q0, q_exp)
        if q[0] < real(0.0):
            q = -q
        return q

    return SimpleNamespace(QuinticConstants=QuinticConstants, rotation_end=rotation_end,
                           rotation_sample=rotation_sample)


def quintic_constants(real, duration: float, substeps: int, device):
    """A ``QuinticConstants`` of precision ``real`` on the Warp ``device`` for a segment of ``duration`` [s]
    sampled ``substeps`` times."""
    wp = require_warp()
    T, S = float(duration), int(substeps)
    if not (T > 0.0 and T < float("inf")) or S < 1:
        raise ValueError(f"duration, substeps: expected T > 0 finite and S >= 1, got {duration!r}, {substeps!r}")
    s = np.arange(1, S + 1) / S
    b = s * s * s * (6.0 + s * (-8.0 + 3.0 * s))
    npr = np.float32 if real == wp.float32 else np.float64
    arr = lambda x: wp.array(np.asarray(x, dtype=np.float64).astype(npr), dtype=real, device=device)  # noqa: E731
    c = funcs(real).QuinticConstants()
    c.b, c.s_minus_b, c.T_s_minus_b = arr(b), arr(s - b), arr(T * (s - b))
    c.duration, c.substeps = real(T), S
    return c
