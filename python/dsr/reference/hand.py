"""NumPy reference of the hand kinematics kernels (``cpp/src/hand_kinematics.cpp``): batched FK and the same
closed-form IK and redundancy rule (docs/hand_ik.md). Vectorized over the batch; loops only over the 4 fingers
and their 4 joints.

Layouts: q (N, 16) thumb, index, middle, ring, base to tip [rad]; tips (N, 4, 3) in the wrist frame [m].
"""
from __future__ import annotations

import numpy as np

from dsr.kernels.hand import HandConstants
from dsr.reference.rotation import axis_angle_to_matrix
from dsr.robot.description import HandDescription

__all__ = ["HandReference", "fk", "ik", "sample_rule_joints"]

NUM_FINGERS = 4
JOINTS_PER_FINGER = 4
NUM_JOINTS = 16


def _wrap(a):
    return a - 2.0 * np.pi * np.round(a / (2.0 * np.pi))


def _wrap_to_range(a, lo, hi):
    mid = 0.5 * (lo + hi)
    return mid + _wrap(a - mid)


def _distance_to_range(a, lo, hi):
    return np.maximum(lo - a, 0.0) + np.maximum(a - hi, 0.0)


def _pick_bearing(a, lo, hi):
    """Of a and a + pi (mod 2 pi), the one nearer [lo, hi] (a on ties), clamped."""
    a0 = _wrap_to_range(a, lo, hi)
    a1 = _wrap_to_range(a + np.pi, lo, hi)
    chosen = np.where(_distance_to_range(a1, lo, hi) < _distance_to_range(a0, lo, hi), a1, a0)
    return np.clip(chosen, lo, hi)


STRAIGHT_CHAIN_U = 1e-14  # u = 1 - cos q below this is rounding noise of a straight chain: q = 0
# Near the fold (u below this) the radial equation fixes q only to ~1e-16 / q, which costs a first-order tip
# error once the previous joint is clamped; there q is also solved from the (well conditioned) angular equation.
FOLD_U = 1e-6


def _angle_from_one_minus_cos(u):
    q = 2.0 * np.arcsin(np.sqrt(np.clip(0.5 * u, 0.0, 1.0)))
    return np.where(u < STRAIGHT_CHAIN_U, 0.0, q)


def _squared_miss(x, z, q, w_x, w_z):
    """Squared distance between (x, z) and the chain end (w_x, w_z) turned by q about y."""
    c, s = np.cos(q), np.sin(q)
    return (s * w_z + c * w_x - x) ** 2 + (c * w_z - s * w_x - z) ** 2


class HandReference(HandConstants):
    """The hand model of a :class:`HandDescription` (default: the shipped description's hand): the kernels'
    constants (``dsr.kernels.hand.HandConstants``) and the thumb rule's polar angle psi0."""

    def __init__(self, desc: HandDescription | None = None):
        super().__init__(desc)
        lo, hi = self.q_min.reshape(4, 4), self.q_max.reshape(4, 4)
        q_mid = np.array([[0.0, 0.5 * (lo[0, 1] + hi[0, 1]), 0.5 * (lo[0, 2] + hi[0, 2]), 0.5 * (lo[0, 3] + hi[0, 3])]])
        p = self._tip_in_base(0, q_mid)[0]
        self.psi0 = float(np.arctan2(p[2], p[1]))

    # ---- forward ------------------------------------------------------------------------------------------
    def _tip_in_base(self, f: int, q4: np.ndarray) -> np.ndarray:
        n = q4.shape[0]
        R = np.broadcast_to(np.eye(3), (n, 3, 3))
        t = np.zeros((n, 3))
        for j in range(JOINTS_PER_FINGER):
            t = t + R @ self.pos[f, j]
            R = R @ axis_angle_to_matrix(self.axis[f, j] * q4[:, j:j + 1])
        return t + R @ self.tip[f]

    def fk(self, q: np.ndarray) -> np.ndarray:
        """q (N, 16) -> fingertips (N, 4, 3) in the wrist frame."""
        q = np.asarray(q, dtype=np.float64)
        out = np.empty((q.shape[0], NUM_FINGERS, 3))
        for f in range(NUM_FINGERS):
            p = self._tip_in_base(f, q[:, 4 * f:4 * f + 4])
            out[:, f] = p @ self.R_base[f].T + self.t_base[f]
        return out

    # ---- inverse ------------------------------------------------------------------------------------------
    def _finger_ik(self, f: int, t: np.ndarray) -> np.ndarray:
        k = 4 * f
        lo, hi = self.q_min[k:k + 4], self.q_max[k:k + 4]
        q = np.empty((t.shape[0], 4))
        q[:, 0] = _pick_bearing(np.arctan2(t[:, 1], t[:, 0]), lo[0], hi[0])
        x = t[:, 0] * np.cos(q[:, 0]) + t[:, 1] * np.sin(q[:, 0])
        z = t[:, 2] - self.d1[f]
        L1, L2, L3 = self.L1[f], self.L2[f], self.L3[f]
        r = np.hypot(x, z)
        L_sum = L1 + L2 + L3
        A = 4.0 * L1 * L3
        E = 2.0 * A + 2.0 * L2 * (L1 + L3)
        D = (L_sum - r) * (L_sum + r)
        u = 2.0 * D / (E + np.sqrt(np.maximum(E * E - 4.0 * A * D, 0.0)))
        q2 = np.clip(_angle_from_one_minus_cos(u), self.coupled_lo[f], self.coupled_hi[f])
        w_z = L1 + L2 * np.cos(q2) + L3 * np.cos(2.0 * q2)
        w_x = L2 * np.sin(q2) + L3 * np.sin(2.0 * q2)
        q1 = _wrap_to_range(np.arctan2(x, z) - np.arctan2(w_x, w_z), lo[1], hi[1])
        q[:, 1] = np.clip(q1, lo[1], hi[1])
        # Near the fold with q1 clamped: the target's x in the link-1 frame is sin q2 (L2 + 2 L3 cos q2), exact
        # for any q2; cos q2 of the radial solution is accurate to rounding there. Kept where it misses less.
        x_link = np.cos(q[:, 1]) * x - np.sin(q[:, 1]) * z
        s = np.clip(x_link / (L2 + 2.0 * L3 * np.cos(q2)), -1.0, 1.0)
        q2_ang = np.clip(np.arcsin(s), self.coupled_lo[f], self.coupled_hi[f])
        v_z = L1 + L2 * np.cos(q2_ang) + L3 * np.cos(2.0 * q2_ang)
        v_x = L2 * np.sin(q2_ang) + L3 * np.sin(2.0 * q2_ang)
        use = (q1 != q[:, 1]) & (u < FOLD_U) & (
            _squared_miss(x, z, q[:, 1], v_x, v_z) < _squared_miss(x, z, q[:, 1], w_x, w_z))
        q[:, 2] = q[:, 3] = np.where(use, q2_ang, q2)
        return q

    def _thumb_ik(self, t: np.ndarray) -> np.ndarray:
        lo, hi = self.q_min[0:4], self.q_max[0:4]
        q = np.empty((t.shape[0], 4))
        psi = np.arctan2(t[:, 2], t[:, 1])
        q[:, 0] = np.clip(_wrap_to_range(self.psi0 - psi, lo[0], hi[0]), lo[0], hi[0])
        c0, s0 = np.cos(q[:, 0]), np.sin(q[:, 0])
        p = np.stack([t[:, 0], c0 * t[:, 1] - s0 * t[:, 2], s0 * t[:, 1] + c0 * t[:, 2]], -1) - self.o1
        q[:, 1] = _pick_bearing(np.arctan2(p[:, 1], p[:, 0]), lo[1], hi[1])
        x = p[:, 0] * np.cos(q[:, 1]) + p[:, 1] * np.sin(q[:, 1])
        z = p[:, 2] - self.a
        b, c = self.b, self.c
        r = np.hypot(x, z)
        u = (b + c - r) * (b + c + r) / (2.0 * b * c)
        q3 = np.clip(_angle_from_one_minus_cos(u), self.q3_lo, hi[3])
        w_x, w_z = c * np.sin(q3), b + c * np.cos(q3)
        q2 = _wrap_to_range(np.arctan2(x, z) - np.arctan2(w_x, w_z), lo[2], hi[2])
        q[:, 2] = np.clip(q2, lo[2], hi[2])
        # As for the fingers: near the fold with thj2 clamped, the target's x in the thj2 frame is c sin q3.
        x_link = np.cos(q[:, 2]) * x - np.sin(q[:, 2]) * z
        q3_ang = np.clip(np.arcsin(np.clip(x_link / c, -1.0, 1.0)), self.q3_lo, hi[3])
        use = (q2 != q[:, 2]) & (u < FOLD_U) & (
            _squared_miss(x, z, q[:, 2], c * np.sin(q3_ang), b + c * np.cos(q3_ang))
            < _squared_miss(x, z, q[:, 2], w_x, w_z))
        q[:, 3] = np.where(use, q3_ang, q3)
        return q

    def ik(self, tips_wrist: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """tips_wrist (N, 4, 3) -> q (N, 16) within limits, reach error (N, 4) = |FK(q) - target| [m]."""
        tips_wrist = np.asarray(tips_wrist, dtype=np.float64)
        q = np.empty((tips_wrist.shape[0], NUM_JOINTS))
        for f in range(NUM_FINGERS):
            t_base = (tips_wrist[:, f] - self.t_base[f]) @ self.R_base[f]  # R^T (p - t), row-wise
            q[:, 4 * f:4 * f + 4] = self._thumb_ik(t_base) if f == 0 else self._finger_ik(f, t_base)
        err = np.linalg.norm(self.fk(q) - tips_wrist, axis=-1)
        return q, err

    # ---- sampling -----------------------------------------------------------------------------------------
    def rule_joints_from_unit(self, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Map uniform numbers u (n, 16) in [0, 1] to joints satisfying the redundancy rule exactly.

        Index/middle/ring: q0, q1 span their limits, q2 = q3 spans the coupled range [max(0, ..), ..] (u of q3
        unused). Thumb: thj0, thj2 span their limits, thj3 spans [max(0, q_min), q_max]; thj1 then solves the
        polar-angle rule in closed form (u of thj1 unused). Returns q (n, 16) and valid (n,): False where that
        thj1 is outside its limits.
        """
        u = np.asarray(u, dtype=np.float64)
        lo, hi = self.q_min, self.q_max
        q = lo + u * (hi - lo)
        for f in range(1, NUM_FINGERS):
            q[:, 4 * f + 2] = self.coupled_lo[f] + u[:, 4 * f + 2] * (self.coupled_hi[f] - self.coupled_lo[f])
            q[:, 4 * f + 3] = q[:, 4 * f + 2]
        q2 = q[:, 2]
        q3 = self.q3_lo + u[:, 3] * (hi[3] - self.q3_lo)
        X = self.b * np.sin(q2) + self.c * np.sin(q2 + q3)
        zz = self.o1[2] + self.a + self.b * np.cos(q2) + self.c * np.cos(q2 + q3)
        # atan2(zz, o1y + X sin q1) = psi0  <=>  o1y + X sin q1 = zz cot psi0, with the signs of (cos, sin) psi0
        with np.errstate(divide="ignore", invalid="ignore"):
            s = (zz * np.cos(self.psi0) / np.sin(self.psi0) - self.o1[1]) / X
        valid = np.abs(s) <= 1.0
        s = np.clip(np.nan_to_num(s), -1.0, 1.0)
        cand = _wrap_to_range(np.stack([np.arcsin(s), np.pi - np.arcsin(s)], -1), lo[1], hi[1])
        inside = (cand >= lo[1]) & (cand <= hi[1])
        q1 = np.where(inside[:, 0], cand[:, 0], cand[:, 1])
        y = self.o1[1] + X * np.sin(q1)
        valid &= inside.any(-1) & (np.sign(zz) == np.sign(np.sin(self.psi0))) & (np.sign(y) == np.sign(np.cos(self.psi0)))
        q[:, 1], q[:, 3] = q1, q3
        return q, valid

    def sample_rule_joints(self, rng: np.random.Generator, n: int, max_rounds: int = 1000) -> np.ndarray:
        """(n, 16) random joints within the limits that satisfy the redundancy rule (rejection on thj1)."""
        q = np.empty((n, NUM_JOINTS))
        todo = np.arange(n)
        for _ in range(max_rounds):
            qs, ok = self.rule_joints_from_unit(rng.uniform(size=(todo.size, NUM_JOINTS)))
            q[todo[ok]] = qs[ok]
            todo = todo[~ok]
            if todo.size == 0:
                return q
        raise RuntimeError("sample_rule_joints: rejection sampling did not converge")


def fk(q: np.ndarray, desc: HandDescription | None = None) -> np.ndarray:
    """q (N, 16) -> fingertips (N, 4, 3) in the wrist frame."""
    return HandReference(desc).fk(q)


def ik(tips_wrist: np.ndarray, desc: HandDescription | None = None) -> tuple[np.ndarray, np.ndarray]:
    """tips_wrist (N, 4, 3) -> (q (N, 16), reach error (N, 4))."""
    return HandReference(desc).ik(tips_wrist)


def sample_rule_joints(rng: np.random.Generator, n: int, desc: HandDescription | None = None) -> np.ndarray:
    """(n, 16) joints within limits satisfying the redundancy rule; see :meth:`HandReference.sample_rule_joints`."""
    return HandReference(desc).sample_rule_joints(rng, n)
