"""Hand kinematics in torch (mirror of ``cpp/src/hand_kinematics.cpp``, docs/hand_ik.md): batched fingertip FK
and the closed-form IK under the same redundancy rule, in the wrist (hand root) frame.

Layouts: q (N, 16) thumb 0-3, index 4-7, middle 8-11, ring 12-15, base to tip [rad]; fingertips (N, 4, 3)
thumb, index, middle, ring, points in the wrist frame [m]; reach error (N, 4) [m].

The four fingers are evaluated together as (N, 4, ...) tensors (FK) and index/middle/ring together as
(N, 3, ...) (IK); every branch of the C++ code is a ``torch.where``. As in the C++ kernel, each IK angle carries
its cosine and sine (from the atan2 arguments or the limit it was clamped to), and the reach error's FK uses them.
"""
from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
import torch

from dsr.kernels.hand import HandConstants
from dsr.torch_kernels._common import check

__all__ = ["TorchHandKinematics"]

NUM_FINGERS = 4
JOINTS_PER_FINGER = 4
NUM_JOINTS = 16
_PI = math.pi
_STRAIGHT_CHAIN_U = 1e-14  # u = 1 - cos q below this is rounding noise of a straight chain: q = 0
_FOLD_U = 1e-6  # below this the radial equation is ill conditioned; see docs/hand_ik.md step 5


class _Angle(NamedTuple):
    q: torch.Tensor
    c: torch.Tensor
    s: torch.Tensor


def _where(mask, a: _Angle, b: _Angle) -> _Angle:
    return _Angle(torch.where(mask, a.q, b.q), torch.where(mask, a.c, b.c), torch.where(mask, a.s, b.s))


def _angle_of(y: torch.Tensor, x: torch.Tensor) -> _Angle:
    q = torch.atan2(y, x)
    r = torch.sqrt(x * x + y * y)
    ok = (r > 0.0) & (r < math.inf)
    r_safe = torch.where(ok, r, torch.ones_like(r))
    return _Angle(q, torch.where(ok, x / r_safe, torch.cos(q)), torch.where(ok, y / r_safe, torch.sin(q)))


def _wrap_angle(a: torch.Tensor) -> torch.Tensor:
    return a - (2.0 * _PI) * torch.round(a / (2.0 * _PI))


def _wrap_to_range(a, lo, hi):
    mid = 0.5 * (lo + hi)
    return mid + _wrap_angle(a - mid)


def _distance_to_range(a, lo, hi):
    return torch.where(a < lo, lo - a, torch.where(a > hi, a - hi, torch.zeros_like(a)))


def _clamp_angle(a: _Angle, lo, hi, cs_lo, cs_hi) -> _Angle:
    """lo, hi: limits broadcastable to a.q; cs_lo, cs_hi: (cos, sin) pairs of the limits."""
    below, above = a.q < lo, a.q > hi
    q = torch.where(below, lo, torch.where(above, hi, a.q))
    c = torch.where(below, cs_lo[0], torch.where(above, cs_hi[0], a.c))
    s = torch.where(below, cs_lo[1], torch.where(above, cs_hi[1], a.s))
    return _Angle(q, c, s)


def _pick_bearing(a: _Angle, lo, hi, cs_lo, cs_hi) -> _Angle:
    """Of a and a + pi (mod 2 pi), the one nearer [lo, hi] (a on ties), clamped."""
    a0 = _wrap_to_range(a.q, lo, hi)
    a1 = _wrap_to_range(a.q + _PI, lo, hi)
    flip = _distance_to_range(a1, lo, hi) < _distance_to_range(a0, lo, hi)
    chosen = _Angle(torch.where(flip, a1, a0), torch.where(flip, -a.c, a.c), torch.where(flip, -a.s, a.s))
    return _clamp_angle(chosen, lo, hi, cs_lo, cs_hi)


def _angle_from_one_minus_cos(u: torch.Tensor) -> _Angle:
    h = torch.sqrt(torch.clamp(0.5 * u, 0.0, 1.0))
    g = torch.sqrt(1.0 - h * h)
    straight = u < _STRAIGHT_CHAIN_U
    return _Angle(torch.where(straight, torch.zeros_like(u), 2.0 * torch.atan2(h, g)),
                  torch.where(straight, torch.ones_like(u), 1.0 - 2.0 * h * h),
                  torch.where(straight, torch.zeros_like(u), 2.0 * h * g))


def _angle_from_sin(s, lo, hi, cs_lo, cs_hi) -> _Angle:
    s_unit = torch.clamp(s, -1.0, 1.0)
    return _clamp_angle(_Angle(torch.asin(s_unit), torch.sqrt(1.0 - s_unit * s_unit), s_unit), lo, hi, cs_lo, cs_hi)


def _squared_miss(x, z, c, s, w_x, w_z):
    dz = c * w_z - s * w_x - z
    dx = s * w_z + c * w_x - x
    return dx * dx + dz * dz


def _tip_in_base(tip, axis, pos, c, s):
    """Rodrigues' formula on the tip point, tip to base (the C++ order). tip (F, 3), axis, pos (F, 4, 3);
    c, s (..., F, 4) -> (..., F, 3) in the joint-0 frame."""
    v = tip.expand(c.shape[:-1] + (3,))
    for j in range(JOINTS_PER_FINGER - 1, -1, -1):
        a = axis[:, j]
        cj, sj = c[..., j:j + 1], s[..., j:j + 1]
        k = (1.0 - cj) * torch.sum(a * v, -1, keepdim=True)
        ax, ay, az = a.unbind(-1)
        vx, vy, vz = v.unbind(-1)
        a_cross_v = torch.stack([ay * vz - az * vy, az * vx - ax * vz, ax * vy - ay * vx], -1)
        v = cj * v + sj * a_cross_v + k * a + pos[:, j]
    return v


class TorchHandKinematics:
    """Hand model for torch tensors on any device; constants from a ``HandDescription`` (default: the shipped
    description's hand), as ``dsr.kernels.HandKinematics.from_description`` builds the C++ model."""

    def __init__(self, desc=None):
        if desc is not None and hasattr(desc, "hand"):
            if desc.hand is None:
                raise ValueError(f"desc: {getattr(desc, 'path', 'description')} has no 'hand' section")
            desc = desc.hand
        self.constants = HandConstants(desc)
        r = self.constants
        self.q_min = torch.as_tensor(np.asarray(r.q_min, dtype=np.float64))
        self.q_max = torch.as_tensor(np.asarray(r.q_max, dtype=np.float64))
        # psi0 as the C++ model computes it: Rodrigues tip-to-base FK at thj1..thj3 mid-range, thj0 = 0.
        lo, hi = r.q_min.reshape(4, 4), r.q_max.reshape(4, 4)
        q_mid = torch.tensor([0.0, 0.5 * (lo[0, 1] + hi[0, 1]), 0.5 * (lo[0, 2] + hi[0, 2]), 0.5 * (lo[0, 3] + hi[0, 3])],
                             dtype=torch.float64)
        p = _tip_in_base(torch.as_tensor(r.tip[:1]), torch.as_tensor(r.axis[:1]), torch.as_tensor(r.pos[:1]),
                         torch.cos(q_mid)[None], torch.sin(q_mid)[None])[0]
        self.thumb_polar_angle = math.atan2(float(p[2]), float(p[1]))
        self._cache: dict[tuple, dict] = {}

    def _constants(self, like: torch.Tensor) -> dict:
        key = (like.device, like.dtype)
        if key not in self._cache:
            r = self.constants
            t = lambda x: torch.as_tensor(np.asarray(x, dtype=np.float64), dtype=like.dtype, device=like.device)  # noqa: E731
            lo, hi = t(r.q_min).reshape(4, 4), t(r.q_max).reshape(4, 4)
            cs = lambda x: (torch.cos(x), torch.sin(x))  # noqa: E731
            f = slice(1, 4)
            coupled_lo, coupled_hi = t(r.coupled_lo)[f], t(r.coupled_hi)[f]
            q3_lo = t(r.q3_lo)
            psi0 = self.thumb_polar_angle
            self._cache[key] = dict(
                R_base=t(r.R_base), t_base=t(r.t_base), pos=t(r.pos), axis=t(r.axis), tip=t(r.tip),
                lo=lo, hi=hi, cs_lo=cs(lo), cs_hi=cs(hi),
                d1=t(r.d1)[f], L1=t(r.L1)[f], L2=t(r.L2)[f], L3=t(r.L3)[f],
                coupled_lo=coupled_lo, coupled_hi=coupled_hi, cs_coupled_lo=cs(coupled_lo), cs_coupled_hi=cs(coupled_hi),
                o1=t(r.o1), a=float(r.a), b=float(r.b), c=float(r.c), q3_lo=q3_lo, cs_q3_lo=cs(q3_lo),
                psi0=psi0, cs_psi0=(math.cos(psi0), math.sin(psi0)))
        return self._cache[key]

    # ---- forward ------------------------------------------------------------------------------------------
    def fk(self, q: torch.Tensor) -> torch.Tensor:
        """q (N, 16) [rad] -> fingertips (N, 4, 3) in the wrist frame [m]."""
        q = check(q, "q", (NUM_JOINTS,))
        k = self._constants(q)
        q4 = q.reshape(-1, NUM_FINGERS, JOINTS_PER_FINGER)
        v = _tip_in_base(k["tip"], k["axis"], k["pos"], torch.cos(q4), torch.sin(q4))
        return (k["R_base"] @ v[..., None])[..., 0] + k["t_base"]

    # ---- inverse ------------------------------------------------------------------------------------------
    def ik(self, tips_wrist: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Closed-form IK under the redundancy rule (index/middle/ring: q3 = q2 >= 0; thumb: fixed polar angle of
        the tip about the thj0 axis).

        Args:
            tips_wrist: (N, 4, 3) fingertip targets in the wrist frame [m].
        Returns:
            q (N, 16) within the joint limits [rad], and the reach error (N, 4) = |FK(q) - target| [m].
        """
        tips = check(tips_wrist, "tips_wrist", (NUM_FINGERS, 3))
        k = self._constants(tips)
        # R^T (p - t) per finger: the target in each finger's joint-0 frame.
        t_base = ((tips - k["t_base"])[..., None, :] @ k["R_base"])[..., 0, :]
        thumb = self._thumb(t_base[:, 0], k)
        fingers = self._fingers(t_base[:, 1:], k)
        q = torch.cat([torch.stack([a.q for a in thumb], -1)[:, None], torch.stack([a.q for a in fingers], -1)], 1)
        c = torch.cat([torch.stack([a.c for a in thumb], -1)[:, None], torch.stack([a.c for a in fingers], -1)], 1)
        s = torch.cat([torch.stack([a.s for a in thumb], -1)[:, None], torch.stack([a.s for a in fingers], -1)], 1)
        reach = _tip_in_base(k["tip"], k["axis"], k["pos"], c, s) - t_base
        return q.reshape(-1, NUM_JOINTS), torch.sqrt(torch.sum(reach * reach, -1))

    def _fingers(self, t: torch.Tensor, k: dict) -> tuple[_Angle, _Angle, _Angle, _Angle]:
        """t (N, 3, 3): index/middle/ring targets in their joint-0 frames -> the 4 joint angles, each (N, 3)."""
        lo, hi = k["lo"][1:], k["hi"][1:]
        cs_lo = tuple(x[1:] for x in k["cs_lo"])
        cs_hi = tuple(x[1:] for x in k["cs_hi"])
        col = lambda pair, j: (pair[0][:, j], pair[1][:, j])  # noqa: E731
        tx, ty, tz = t.unbind(-1)
        a0 = _pick_bearing(_angle_of(ty, tx), lo[:, 0], hi[:, 0], col(cs_lo, 0), col(cs_hi, 0))
        x = tx * a0.c + ty * a0.s
        z = tz - k["d1"]
        L1, L2, L3 = k["L1"], k["L2"], k["L3"]
        r = torch.sqrt(x * x + z * z)
        L_sum = L1 + L2 + L3
        A = 4.0 * L1 * L3
        E = 2.0 * A + 2.0 * L2 * (L1 + L3)
        D = (L_sum - r) * (L_sum + r)
        u = 2.0 * D / (E + torch.sqrt(torch.clamp(E * E - 4.0 * A * D, min=0.0)))
        clo, chi, cs_clo, cs_chi = k["coupled_lo"], k["coupled_hi"], k["cs_coupled_lo"], k["cs_coupled_hi"]
        a2 = _clamp_angle(_angle_from_one_minus_cos(u), clo, chi, cs_clo, cs_chi)
        c2x, s2x = a2.c * a2.c - a2.s * a2.s, 2.0 * a2.s * a2.c
        w_z = L1 + L2 * a2.c + L3 * c2x
        w_x = L2 * a2.s + L3 * s2x
        a1 = _angle_of(x * w_z - z * w_x, z * w_z + x * w_x)
        q1 = _wrap_to_range(a1.q, lo[:, 1], hi[:, 1])
        q1_clamped = (q1 < lo[:, 1]) | (q1 > hi[:, 1])
        a1 = _clamp_angle(_Angle(q1, a1.c, a1.s), lo[:, 1], hi[:, 1], col(cs_lo, 1), col(cs_hi, 1))
        # Near the fold with q1 clamped: q2 from the angular equation, kept where it misses less.
        x_link = a1.c * x - a1.s * z
        b2 = _angle_from_sin(x_link / (L2 + 2.0 * L3 * a2.c), clo, chi, cs_clo, cs_chi)
        b2x_c, b2x_s = b2.c * b2.c - b2.s * b2.s, 2.0 * b2.s * b2.c
        v_z, v_x = L1 + L2 * b2.c + L3 * b2x_c, L2 * b2.s + L3 * b2x_s
        use = q1_clamped & (u < _FOLD_U) & (
            _squared_miss(x, z, a1.c, a1.s, v_x, v_z) < _squared_miss(x, z, a1.c, a1.s, w_x, w_z))
        a2 = _where(use, b2, a2)
        return a0, a1, a2, a2

    def _thumb(self, t: torch.Tensor, k: dict) -> tuple[_Angle, _Angle, _Angle, _Angle]:
        """t (N, 3): thumb target in its joint-0 frame -> the 4 joint angles, each (N,)."""
        lo, hi = k["lo"][0], k["hi"][0]
        cs_lo = (k["cs_lo"][0][0], k["cs_lo"][1][0])
        cs_hi = (k["cs_hi"][0][0], k["cs_hi"][1][0])
        col = lambda pair, j: (pair[0][j], pair[1][j])  # noqa: E731
        tx, ty, tz = t.unbind(-1)
        psi = _angle_of(tz, ty)
        p0c, p0s = k["cs_psi0"]
        a0 = _clamp_angle(_Angle(_wrap_to_range(k["psi0"] - psi.q, lo[0], hi[0]), p0c * psi.c + p0s * psi.s,
                                 p0s * psi.c - p0c * psi.s), lo[0], hi[0], col(cs_lo, 0), col(cs_hi, 0))
        c0, s0 = a0.c, a0.s
        o1 = k["o1"]
        px, py, pz = tx - o1[0], (c0 * ty - s0 * tz) - o1[1], (s0 * ty + c0 * tz) - o1[2]
        a1 = _pick_bearing(_angle_of(py, px), lo[1], hi[1], col(cs_lo, 1), col(cs_hi, 1))
        x = px * a1.c + py * a1.s
        z = pz - k["a"]
        b, c = k["b"], k["c"]
        r = torch.sqrt(x * x + z * z)
        u = (b + c - r) * (b + c + r) / (2.0 * b * c)
        q3_lo, cs_q3_lo = k["q3_lo"], k["cs_q3_lo"]
        a3 = _clamp_angle(_angle_from_one_minus_cos(u), q3_lo, hi[3], cs_q3_lo, col(cs_hi, 3))
        w_x, w_z = c * a3.s, b + c * a3.c
        a2 = _angle_of(x * w_z - z * w_x, z * w_z + x * w_x)
        q2 = _wrap_to_range(a2.q, lo[2], hi[2])
        q2_clamped = (q2 < lo[2]) | (q2 > hi[2])
        a2 = _clamp_angle(_Angle(q2, a2.c, a2.s), lo[2], hi[2], col(cs_lo, 2), col(cs_hi, 2))
        x_link = a2.c * x - a2.s * z
        b3 = _angle_from_sin(x_link / c, q3_lo, hi[3], cs_q3_lo, col(cs_hi, 3))
        use = q2_clamped & (u < _FOLD_U) & (
            _squared_miss(x, z, a2.c, a2.s, c * b3.s, b + c * b3.c) < _squared_miss(x, z, a2.c, a2.s, w_x, w_z))
        return a0, a1, a2, _where(use, b3, a3)
