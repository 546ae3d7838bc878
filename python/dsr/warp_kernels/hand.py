"""Hand kinematics of one row (Warp ``@wp.func``), mirrors of ``dsr.torch_kernels.hand`` /
``cpp/src/hand_kinematics.cpp`` (docs/hand_ik.md): fingertip FK and the closed-form IK under the same redundancy
rule, in the wrist (hand root) frame.

Layouts: q (16) thumb 0-3, index 4-7, middle 8-11, ring 12-15, base to tip [rad]; fingertips 4 x 3 (thumb,
index, middle, ring) points in the wrist frame [m]. As in the C++ kernel, each IK angle carries its cosine and
sine (from the atan2 arguments or the limit it was clamped to): an angle is a ``vec3`` (q, cos q, sin q), and
the reach error's FK uses them.

``HandConstants`` (a ``wp.struct`` per precision) holds ``dsr.kernels.hand.HandConstants``'s arrays (per finger
f: base rotation R_base[f], translation t_base[f] (the joint-0 offset folded in), joint positions pos[f, j],
unit axes axis[f, j], tip[f], limits lo[f, j], hi[f, j] with their (cos, sin), the index/middle/ring constants
d1, L1, L2, L3 and the coupled range, the thumb's o1, a, b, c, q3_lo and the polar angle psi0);
``hand_constants(real, desc, device)`` fills one.
"""
import functools
import math
from types import SimpleNamespace

import numpy as np

from dsr.warp_kernels._common import reals, require_warp

__all__ = ["funcs", "hand_constants", "ik_kernel", "fk_kernel"]

_STRAIGHT_CHAIN_U = 1e-14  # u = 1 - cos q below this is rounding noise of a straight chain: q = 0
_FOLD_U = 1e-6  # below this the radial equation is ill conditioned; see docs/hand_ik.md step 5


@functools.cache
def funcs(real) -> SimpleNamespace:
    """``HandConstants`` and the ``wp.func``s tip_in_base, fk_tip, ik (the 16 joints), in precision ``real``."""
    wp = require_warp()
    T = reals(real)
    vec2, vec3 = T.vec2, T.vec3
    pi = real(math.pi)
    two_pi = real(2.0 * math.pi)

    @wp.struct
    class HandConstants:
        """Arrays on the kernels' device: R_base (4,) mat33, t_base (4,) vec3, pos / axis (4, 4) vec3, tip (4,)
        vec3; lo, hi (4, 4) [rad] and their cs_lo, cs_hi (4, 4) vec2 (cos, sin); d1, L1, L2, L3, coupled_lo,
        coupled_hi (4,) (rows 1-3 used) with cs_coupled_lo / _hi (4,) vec2; scalars of the thumb."""

        R_base: wp.array(dtype=T.mat33)
        t_base: wp.array(dtype=vec3)
        pos: wp.array2d(dtype=vec3)
        axis: wp.array2d(dtype=vec3)
        tip: wp.array(dtype=vec3)
        lo: wp.array2d(dtype=real)
        hi: wp.array2d(dtype=real)
        cs_lo: wp.array2d(dtype=vec2)
        cs_hi: wp.array2d(dtype=vec2)
        d1: wp.array(dtype=real)
        L1: wp.array(dtype=real)
        L2: wp.array(dtype=real)
        L3: wp.array(dtype=real)
        coupled_lo: wp.array(dtype=real)
        coupled_hi: wp.array(dtype=real)
        cs_coupled_lo: wp.array(dtype=vec2)
        cs_coupled_hi: wp.array(dtype=vec2)
        o1: vec3
        a: real
        b: real
        c: real
        q3_lo: real
        cs_q3_lo: vec2
        psi0: real
        cs_psi0: vec2

    @wp.func
    def angle_of(y: real, x: real):
        q = wp.atan2(y, x)
        r = wp.sqrt(x * x + y * y)
        if r > real(0.0) and not wp.isinf(r):
            return vec3(q, x / r, y / r)
        return vec3(q, wp.cos(q), wp.sin(q))

    @wp.func
    def wrap_angle(a: real):
        return a - two_pi * wp.rint(a / two_pi)  # rint: half to even, as torch.round

    @wp.func
    def wrap_to_range(a: real, lo: real, hi: real):
        mid = real(0.5) * (lo + hi)
        return mid + wrap_angle(a - mid)

    @wp.func
    def distance_to_range(a: real, lo: real, hi: real):
        if a < lo:
            return lo - a
        if a > hi:
            return a - hi
        return real(0.0)

    @wp.func
    def clamp_angle(a: vec3, lo: real, hi: real, cs_lo: vec2, cs_hi: vec2):
        if a[0] < lo:
            return vec3(lo, cs_lo[0], cs_lo[1])
        if a[0] > hi:
            return vec3(hi, cs_hi[0], cs_hi[1])
        return a

    @wp.func
    def pick_bearing(a: vec3, lo: real, hi: real, cs_lo: vec2, cs_hi: vec2):
        """Of a and a + pi (mod 2 pi), the one nearer [lo, hi] (a on ties), clamped."""
        a0 = wrap_to_range(a[0], lo, hi)
        a1 = wrap_to_range(a[0] + pi, lo, hi)
        chosen = vec3(a0, a[1], a[2])
        if distance_to_range(a1, lo, hi) < distance_to_range(a0, lo, hi):
            chosen = vec3(a1, -a[1], -a[2])
        return clamp_angle(chosen, lo, hi, cs_lo, cs_hi)

    @wp.func
    def angle_from_one_minus_cos(u: real):
        h = wp.sqrt(wp.clamp(real(0.5) * u, real(0.0), real(1.0)))
        g = wp.sqrt(real(1.0) - h * h)
        if u < real(_STRAIGHT_CHAIN_U):
            return vec3(real(0.0), real(1.0), real(0.0))
        return vec3(real(2.0) * wp.atan2(h, g), real(1.0) - real(2.0) * h * h, real(2.0) * h * g)

    @wp.func
    def angle_from_sin(s: real, lo: real, hi: real, cs_lo: vec2, cs_hi: vec2):
        su = wp.clamp(s, real(-1.0), real(1.0))
        return clamp_angle(vec3(wp.asin(su), wp.sqrt(real(1.0) - su * su), su), lo, hi, cs_lo, cs_hi)

    @wp.func
    def squared_miss(x: real, z: real, c: real, s: real, w_x: real, w_z: real):
        dz = c * w_z - s * w_x - z
        dx = s * w_z + c * w_x - x
        return dx * dx + dz * dz

    @wp.func
    def tip_in_base(k: HandConstants, f: int, c: T.vec4, s: T.vec4):
        """Finger f's tip in its joint-0 frame at joint cosines c and sines s (4,): Rodrigues' formula from the
        tip to the base (the C++ order)."""
        v = k.tip[f]
        for jj in range(4):
            j = 3 - jj
            a = k.axis[f, j]
            kk = (real(1.0) - c[j]) * wp.dot(a, v)
            a_cross_v = vec3(a[1] * v[2] - a[2] * v[1], a[2] * v[0] - a[0] * v[2], a[0] * v[1] - a[1] * v[0])
            v = c[j] * v + s[j] * a_cross_v + kk * a + k.pos[f, j]
        return v

    @wp.func
    def fk_tip(k: HandConstants, f: int, q: T.vec4):
        """Finger f's tip in the wrist frame [m] at its joints q (4,) [rad]."""
        c = T.vec4(wp.cos(q[0]), wp.cos(q[1]), wp.cos(q[2]), wp.cos(q[3]))
        s = T.vec4(wp.sin(q[0]), wp.sin(q[1]), wp.sin(q[2]), wp.sin(q[3]))
        return k.R_base[f] * tip_in_base(k, f, c, s) + k.t_base[f]

    @wp.func
    def finger_ik(k: HandConstants, f: int, t: vec3):
        """Index / middle / ring (f = 1..3): target t in the finger's joint-0 frame -> the angles (a0, a1, a2)
        (q3 = q2)."""
        lo0, hi0, lo1, hi1 = k.lo[f, 0], k.hi[f, 0], k.lo[f, 1], k.hi[f, 1]
        a0 = pick_bearing(angle_of(t[1], t[0]), lo0, hi0, k.cs_lo[f, 0], k.cs_hi[f, 0])
        x = t[0] * a0[1] + t[1] * a0[2]
        z = t[2] - k.d1[f]
        L1, L2, L3 = k.L1[f], k.L2[f], k.L3[f]
        r = wp.sqrt(x * x + z * z)
        L_sum = L1 + L2 + L3
        A = real(4.0) * L1 * L3
        E = real(2.0) * A + real(2.0) * L2 * (L1 + L3)
        D = (L_sum - r) * (L_sum + r)
        u = real(2.0) * D / (E + wp.sqrt(wp.max(E * E - real(4.0) * A * D, real(0.0))))
        clo, chi, cs_clo, cs_chi = k.coupled_lo[f], k.coupled_hi[f], k.cs_coupled_lo[f], k.cs_coupled_hi[f]
        a2 = clamp_angle(angle_from_one_minus_cos(u), clo, chi, cs_clo, cs_chi)
        c2x = a2[1] * a2[1] - a2[2] * a2[2]
        s2x = real(2.0) * a2[2] * a2[1]
        w_z = L1 + L2 * a2[1] + L3 * c2x
        w_x = L2 * a2[2] + L3 * s2x
        a1 = angle_of(x * w_z - z * w_x, z * w_z + x * w_x)
        q1 = wrap_to_range(a1[0], lo1, hi1)
        q1_clamped = q1 < lo1 or q1 > hi1
        a1 = clamp_angle(vec3(q1, a1[1], a1[2]), lo1, hi1, k.cs_lo[f, 1], k.cs_hi[f, 1])
        # near the fold with q1 clamped: q2 from the angular equation, kept where it misses less
        x_link = a1[1] * x - a1[2] * z
        b2 = angle_from_sin(x_link / (L2 + real(2.0) * L3 * a2[1]), clo, chi, cs_clo, cs_chi)
        b2x_c = b2[1] * b2[1] - b2[2] * b2[2]
        b2x_s = real(2.0) * b2[2] * b2[1]
        v_z = L1 + L2 * b2[1] + L3 * b2x_c
        v_x = L2 * b2[2] + L3 * b2x_s
        if q1_clamped and u < real(_FOLD_U):
            if squared_miss(x, z, a1[1], a1[2], v_x, v_z) < squared_miss(x, z, a1[1], a1[2], w_x, w_z):
                a2 = b2
        return a0, a1, a2

    @wp.func
    def thumb_ik(k: HandConstants, t: vec3):
        """Thumb: target t in its joint-0 frame -> the angles (a0, a1, a2, a3) (the tip at the fixed polar angle
        psi0 about the thj0 axis)."""
        psi = angle_of(t[2], t[1])
        p0c, p0s = k.cs_psi0[0], k.cs_psi0[1]
        a0 = clamp_angle(vec3(wrap_to_range(k.psi0 - psi[0], k.lo[0, 0], k.hi[0, 0]), p0c * psi[1] + p0s * psi[2],
                              p0s * psi[1] - p0c * psi[2]), k.lo[0, 0], k.hi[0, 0], k.cs_lo[0, 0], k.cs_hi[0, 0])
        c0, s0 = a0[1], a0[2]
        o1 = k.o1
        px = t[0] - o1[0]
        py = (c0 * t[1] - s0 * t[2]) - o1[1]
        pz = (s0 * t[1] + c0 * t[2]) - o1[2]
        a1 = pick_bearing(angle_of(py, px), k.lo[0, 1], k.hi[0, 1], k.cs_lo[0, 1], k.cs_hi[0, 1])
        x = px * a1[1] + py * a1[2]
        z = pz - k.a
        b, c = k.b, k.c
        r = wp.sqrt(x * x + z * z)
        u = (b + c - r) * (b + c + r) / (real(2.0) * b * c)
        hi3, cs_hi3 = k.hi[0, 3], k.cs_hi[0, 3]
        a3 = clamp_angle(angle_from_one_minus_cos(u), k.q3_lo, hi3, k.cs_q3_lo, cs_hi3)
        w_x = c * a3[2]
        w_z = b + c * a3[1]
        a2 = angle_of(x * w_z - z * w_x, z * w_z + x * w_x)
        lo2, hi2 = k.lo[0, 2], k.hi[0, 2]
        q2 = wrap_to_range(a2[0], lo2, hi2)
        q2_clamped = q2 < lo2 or q2 > hi2
        a2 = clamp_angle(vec3(q2, a2[1], a2[2]), lo2, hi2, k.cs_lo[0, 2], k.cs_hi[0, 2])
        x_link = a2[1] * x - a2[2] * z
        b3 = angle_from_sin(x_link / c, k.q3_lo, hi3, k.cs_q3_lo, cs_hi3)
        if q2_clamped and u < real(_FOLD_U):
            if squared_miss(x, z, a2[1], a2[2], c * b3[2], b + c * b3[1]) < squared_miss(x, z, a2[1], a2[2], w_x,
                                                                                           w_z):
                a3 = b3
        return a0, a1, a2, a3

    @wp.func
    def to_base(k: HandConstants, f: int, p: vec3):
        """A wrist-frame point -> finger f's joint-0 frame: R_base[f]^T (p - t_base[f])."""
        return wp.transpose(k.R_base[f]) * (p - k.t_base[f])

    return SimpleNamespace(HandConstants=HandConstants, tip_in_base=tip_in_base, fk_tip=fk_tip, finger_ik=finger_ik,
                           thumb_ik=thumb_ik, to_base=to_base)


def hand_constants(real, desc, device):
    """A ``HandConstants`` of precision ``real`` on the Warp ``device`` from a ``HandDescription`` (or a
    RobotDescription with a hand; None: the shipped one), as ``dsr.torch_kernels.hand.TorchHandKinematics``
    builds its constants (the thumb's polar angle psi0 included)."""
    wp = require_warp()
    from dsr.torch_kernels.hand import TorchHandKinematics

    th = TorchHandKinematics(desc)
    r, psi0 = th.constants, th.thumb_polar_angle
    T = reals(real)
    fn = funcs(real)
    npr = np.float32 if real == wp.float32 else np.float64
    arr = lambda x, dtype=real: wp.array(np.asarray(x, dtype=np.float64).astype(npr), dtype=dtype,  # noqa: E731
                                         device=device)
    cs = lambda x: np.stack([np.cos(x), np.sin(x)], axis=-1)  # noqa: E731
    lo, hi = np.asarray(r.q_min, np.float64).reshape(4, 4), np.asarray(r.q_max, np.float64).reshape(4, 4)
    k = fn.HandConstants()
    k.R_base, k.t_base = arr(r.R_base, T.mat33), arr(r.t_base, T.vec3)
    k.pos, k.axis, k.tip = arr(r.pos, T.vec3), arr(r.axis, T.vec3), arr(r.tip, T.vec3)
    k.lo, k.hi, k.cs_lo, k.cs_hi = arr(lo), arr(hi), arr(cs(lo), T.vec2), arr(cs(hi), T.vec2)
    k.d1, k.L1, k.L2, k.L3 = arr(r.d1), arr(r.L1), arr(r.L2), arr(r.L3)
    k.coupled_lo, k.coupled_hi = arr(r.coupled_lo), arr(r.coupled_hi)
    k.cs_coupled_lo, k.cs_coupled_hi = arr(cs(r.coupled_lo), T.vec2), arr(cs(r.coupled_hi), T.vec2)
    k.o1 = T.vec3(*np.asarray(r.o1, np.float64).tolist())
    k.a, k.b, k.c, k.q3_lo = real(float(r.a)), real(float(r.b)), real(float(r.c)), real(float(r.q3_lo))
    k.cs_q3_lo = T.vec2(math.cos(float(r.q3_lo)), math.sin(float(r.q3_lo)))
    k.psi0, k.cs_psi0 = real(psi0), T.vec2(math.cos(psi0), math.sin(psi0))
    return k


@functools.cache
def ik_kernel(real):
    """Kernel, one thread per row: ``ik_rows(k, tips (N, 4) vec3 wrist frame [m], q (N, 16) out [rad])``."""
    wp = require_warp()
    T = reals(real)
    fn = funcs(real)

    @wp.kernel(module="unique")
    def ik_rows(k: fn.HandConstants, tips: wp.array2d(dtype=T.vec3), q: wp.array2d(dtype=real)):
        i = wp.tid()
        a0, a1, a2, a3 = fn.thumb_ik(k, fn.to_base(k, 0, tips[i, 0]))
        q[i, 0] = a0[0]
        q[i, 1] = a1[0]
        q[i, 2] = a2[0]
        q[i, 3] = a3[0]
        for f in range(1, 4):
            b0, b1, b2 = fn.finger_ik(k, f, fn.to_base(k, f, tips[i, f]))
            q[i, 4 * f + 0] = b0[0]
            q[i, 4 * f + 1] = b1[0]
            q[i, 4 * f + 2] = b2[0]
            q[i, 4 * f + 3] = b2[0]

    return ik_rows


@functools.cache
def fk_kernel(real):
    """Kernel, one thread per row: ``fk_rows(k, q (N, 16) [rad], tips (N, 4) vec3 out, wrist frame [m])``."""
    wp = require_warp()
    T = reals(real)
    fn = funcs(real)

    @wp.kernel(module="unique")
    def fk_rows(k: fn.HandConstants, q: wp.array2d(dtype=real), tips: wp.array2d(dtype=T.vec3)):
        i = wp.tid()
        for f in range(4):
            tips[i, f] = fn.fk_tip(k, f, T.vec4(q[i, 4 * f], q[i, 4 * f + 1], q[i, 4 * f + 2], q[i, 4 * f + 3]))

    return fk_rows
