"""The safety layer: every joint command passes through it before it leaves the runtime (docs/deploy.md).

``SafetyLayer.step`` is a per-tick (1 kHz) jerk-limited tracking filter over B robots x n joints. Its output
stream q_k (the command) has, by construction, finite differences

    v_k = (q_k - q_{k-1}) / dt,   a_k = (v_k - v_{k-1}) / dt,   j_k = (a_k - a_{k-1}) / dt

inside the (soft) limits |j| <= J, |a| <= A, |v| <= V and q_min <= q <= q_max, for ANY input (NaN, Inf, jumps,
alternating extremes). Each tick it picks one jerk j per joint and integrates a_k = a + j dt, v_k = v + a_k dt,
q_k = q + v_k dt (the finite-difference semantic above, so the guarantee is about the emitted numbers):

1. desired jerk: a cascade tracking the input (position error -> velocity -> acceleration), with the input's own
   finite differences as feed-forward; when the filter is in sync with a feasible input it reproduces it exactly;
2. jerk box: j in [max(-J, (-A - a)/dt), min(J, (A - a)/dt)] keeps |j| <= J and |a_k| <= A (the box contains 0
   since |a| <= A, so it is never empty);
3. velocity braking: the next state must satisfy v_k + a_k^2 / (2 J) + a_k dt <= V for a_k > 0 (the velocity
   still gained while the acceleration is ramped down at -J) and the mirror bound, a closed-form jerk interval;
   the most negative jerk of the box decreases this bound (exact discrete identity, docs/deploy.md), so the set
   is invariant and, where the interval misses the box, that extreme is used;
4. position braking: the next state must satisfy q_k + D_up(v_k, a_k) + pad <= q_max, D_up the displacement of
   the time-optimal stop (jerk J, acceleration A), pad = 2 |v_k| dt + 2 |a_k| dt^2 absorbing the discretization (0 at rest),
   and the mirror bound for q_min. Where the desired jerk fails 4, the filter bisects toward the box's braking
   jerk and, if nothing passes, brakes at the box's limit (the stop maneuver itself).

Soft limits sit below the hard ones (Franka Panda: the robot description, docs/deploy.md): position 0.02 rad
(arm) / 0.01 rad (hand) inside, velocity, acceleration and jerk at 95 %. Every limit hit is counted
(``counters``) and logged (python logging: the onset of a run of hits at INFO, each hit at DEBUG; ``summary()`` for a WARNING per
episode).
"""
from __future__ import annotations

import logging
from dataclasses import dataclass, field

import numpy as np

__all__ = ["JointLimits", "TrackerGains", "SafetyLayer", "Watchdog", "HAND_LIMITS", "MARGINS", "COUNTER_NAMES"]

log = logging.getLogger("dsr.deploy.safety")

# The Allegro-style hand has no published velocity/acceleration/jerk limits: conservative values for its
# position-controlled servos (documented in docs/deploy.md); positions come from the robot description.
HAND_LIMITS = {"v_max": 6.0, "a_max": 200.0, "j_max": 20000.0}  # rad/s, rad/s^2, rad/s^3

# Soft limits = hard limits less these margins (positions) or times these factors (derivatives).
MARGINS = {"arm_position": 0.02, "hand_position": 0.01, "velocity_factor": 0.95, "acceleration_factor": 0.95,
           "jerk_factor": 0.95}

COUNTER_NAMES = ("policy_output_clamped", "nonfinite_command", "position_target_clipped", "jerk_limited", "acceleration_limited",
                 "velocity_braking", "position_braking", "braking_conflict", "stop_ticks", "rejected_policy_output",
                 "watchdog_trips", "limit_violation")


@dataclass(frozen=True)
class JointLimits:
    """Per-joint limits, (n,) arrays: q_min, q_max [rad], v_max [rad/s], a_max [rad/s^2], j_max [rad/s^3]."""

    q_min: np.ndarray
    q_max: np.ndarray
    v_max: np.ndarray
    a_max: np.ndarray
    j_max: np.ndarray
    names: tuple = ()

    def __post_init__(self):
        n = np.asarray(self.q_min).shape
        for k in ("q_min", "q_max", "v_max", "a_max", "j_max"):
            a = np.asarray(getattr(self, k), dtype=np.float64)
            if a.shape != n or a.ndim != 1 or not np.all(np.isfinite(a)):
                raise ValueError(f"JointLimits.{k}: expected a finite ({n[0] if n else '?'},) array, got {a.shape}")
            object.__setattr__(self, k, a)
        if np.any(self.q_min >= self.q_max):
            raise ValueError("JointLimits: q_min must be < q_max")
        for k in ("v_max", "a_max", "j_max"):
            if np.any(getattr(self, k) <= 0):
                raise ValueError(f"JointLimits.{k}: must be > 0")

    @property
    def n(self) -> int:
        return self.q_min.shape[0]

    @classmethod
    def hard(cls, desc=None) -> "JointLimits":
        """The 23 hard limits: the arm's from the robot description (the Franka Panda values), the hand's
        positions from the description and HAND_LIMITS for its derivatives."""
        from dsr.robot.description import load_description

        desc = load_description() if desc is None else desc
        arm, hand = desc.arm, desc.hand
        if hand is None:
            raise ValueError(f"{desc.path}: has no hand section")
        h = lambda k: np.full(16, HAND_LIMITS[k])  # noqa: E731
        return cls(q_min=np.concatenate([arm.q_min, hand.q_min]), q_max=np.concatenate([arm.q_max, hand.q_max]),
                   v_max=np.concatenate([arm.dq_max, h("v_max")]), a_max=np.concatenate([arm.ddq_max, h("a_max")]),
                   j_max=np.concatenate([arm.dddq_max, h("j_max")]),
                   names=tuple(arm.joint_names) + tuple(hand.joint_names))

    @classmethod
    def soft(cls, desc=None, margins: dict | None = None) -> "JointLimits":
        """``hard()`` less ``MARGINS`` (or the given margins): what the filter enforces."""
        m = dict(MARGINS, **(margins or {}))
        unknown = set(m) - set(MARGINS)
        if unknown:
            raise ValueError(f"margins: unknown keys {sorted(unknown)}; known: {sorted(MARGINS)}")
        hard = cls.hard(desc)
        pos = np.concatenate([np.full(7, m["arm_position"]), np.full(16, m["hand_position"])])
        return cls(q_min=hard.q_min + pos, q_max=hard.q_max - pos, v_max=hard.v_max * m["velocity_factor"],
                   a_max=hard.a_max * m["acceleration_factor"], j_max=hard.j_max * m["jerk_factor"], names=hard.names)

    def scaled(self, factor: float) -> "JointLimits":
        """The same positions, derivatives times ``factor`` (e.g. the move-to-start planner's limits)."""
        return JointLimits(self.q_min, self.q_max, self.v_max * factor, self.a_max * factor, self.j_max * factor,
                           self.names)


@dataclass(frozen=True)
class TrackerGains:
    """The cascade producing the desired jerk (not part of the guarantee, only of the tracking quality).

    kq [1/s]: position error -> velocity correction (the sqrt law of a double integrator caps it far from the
    target); kv [1/s]: velocity error -> acceleration; sqrt_acc_fraction: the deceleration the sqrt law assumes,
    as a fraction of a_max. stop_kv [1/s], stop_fraction: the watchdog's smooth stop (velocity -> 0 with
    acceleration and jerk at stop_fraction of the limits).
    """

    kq: float = 20.0
    kv: float = 100.0
    sqrt_acc_fraction: float = 0.5
    stop_kv: float = 50.0
    stop_fraction: float = 0.5
    bisection_steps: int = 6


def stop_displacement(v, a, J, A):
    """Displacement of the time-optimal stop of upward motion (the largest q reached), >= 0, elementwise.

    The maneuver: jerk -J until the acceleration reaches a_m >= -A, hold it, jerk +J to end at v = 0, a = 0
    (or, when the velocity runs out first, ramp a up at +J and stop counting when v crosses 0). v [rad/s],
    a [rad/s^2] current velocity and acceleration; J, A the jerk and acceleration limits (broadcastable).
    """
    v, a = np.broadcast_arrays(np.asarray(v, float), np.asarray(a, float))
    J = np.broadcast_to(J, v.shape)
    A = np.broadcast_to(A, v.shape)
    # case (i): decelerating with little velocity left: ramp a up right away, v hits 0 at t*
    ramp = (a <= 0) & (v <= a * a / (2 * J))
    disc = np.maximum(a * a - 2 * J * v, 0.0)
    t_star = np.maximum((-a - np.sqrt(disc)) / J, 0.0)
    d_ramp = np.where(v > 0, t_star * (v + t_star * (a / 2 + t_star * J / 6)), 0.0)
    # case (ii): down to a_m, hold, up to 0
    s2 = J * v + a * a / 2
    s = np.sqrt(np.maximum(s2, 0.0))
    a_m = -np.minimum(A, s)
    T1 = np.maximum((a - a_m) / J, 0.0)
    T2 = np.where(s > A, (s2 - A * A) / (J * A), 0.0)
    T3 = -a_m / J
    q = np.zeros_like(v)
    vv, aa = v.copy(), a.copy()
    for jj, T in ((-J, T1), (0.0, T2), (J, T3)):
        q = q + T * (vv + T * (aa / 2 + T * jj / 6))
        vv = vv + aa * T + jj * T * T / 2
        aa = aa + jj * T
    d_full = np.where(s2 > 0, np.maximum(q, 0.0), 0.0)
    return np.where(ramp, d_ramp, d_full)


class Watchdog:
    """Counts 1 kHz ticks since the last policy step; expired after ``deadline_ticks`` ticks without one
    (a policy step is due every 50 ticks at 20 Hz; the default deadline allows 1 tick of slack)."""

    def __init__(self, deadline_ticks: int = 51):
        if int(deadline_ticks) < 1:
            raise ValueError(f"deadline_ticks: expected >= 1, got {deadline_ticks}")
        self.deadline_ticks = int(deadline_ticks)
        self.ticks_since_feed = 0
        self.tripped = False

    def feed(self) -> None:
        """A policy step arrived in time."""
        self.ticks_since_feed = 0

    def tick(self) -> bool:
        """One control tick; returns whether the deadline has passed (latched in ``tripped`` until reset)."""
        self.ticks_since_feed += 1
        if self.ticks_since_feed > self.deadline_ticks and not self.tripped:
            self.tripped = True
            log.warning("watchdog: no policy step for %d ticks: smooth stop", self.ticks_since_feed)
        return self.tripped

    def reset(self) -> None:
        self.ticks_since_feed = 0
        self.tripped = False


@dataclass
class _State:
    q: np.ndarray
    v: np.ndarray
    a: np.ndarray
    qd_prev: np.ndarray
    vr_prev: np.ndarray
    ar_prev: np.ndarray
    q_min: np.ndarray
    q_max: np.ndarray
    hitting: dict = field(default_factory=dict)


class SafetyLayer:
    """Jerk-limited tracking filter with braking checks for B robots x n joints (see the module docstring).

    Args:
        limits: the enforced (soft) limits, ``JointLimits.soft()`` by default.
        batch: B, the number of independent command streams (1 on a robot; many in tests).
        dt: the control period [s] (0.001: 1 kHz).
        gains: the tracking cascade.
        hard_limits: checked on every emitted command (a hit counts ``limit_violation`` and is logged at
            ERROR; by the construction above it never happens). Default ``JointLimits.hard()``.
    """

    def __init__(self, limits: JointLimits | None = None, batch: int = 1, dt: float = 0.001,
                 gains: TrackerGains = TrackerGains(), hard_limits: JointLimits | None = None):
        self.limits = limits or JointLimits.soft()
        self.hard = hard_limits or (JointLimits.hard() if limits is None else limits)
        self.batch, self.n, self.dt = int(batch), self.limits.n, float(dt)
        if not (self.dt > 0 and np.isfinite(self.dt)):
            raise ValueError(f"dt: expected a finite value > 0, got {dt!r}")
        self.gains = gains
        L = self.limits
        self.J, self.A, self.V = L.j_max, L.a_max, L.v_max
        self.counters = {k: 0 for k in COUNTER_NAMES}
        self._state: _State | None = None
        self._names = L.names or tuple(f"joint{i}" for i in range(self.n))

    # -- state ----------------------------------------------------------------------------------------------
    def reset(self, q0) -> None:
        """Start at rest at q0 (B, n) or (n,). Raises ValueError outside the hard limits; between the soft and
        the hard limit, that row's soft limit is widened to q0 (logged), so the state starts inside its set."""
        q0 = np.array(np.broadcast_to(np.asarray(q0, dtype=np.float64), (self.batch, self.n)))
        if not np.all(np.isfinite(q0)):
            raise ValueError("q0: contains non-finite values")
        if np.any(q0 < self.hard.q_min) or np.any(q0 > self.hard.q_max):
            raise ValueError("q0: outside the hard joint limits")
        q_min = np.minimum(np.broadcast_to(self.limits.q_min, q0.shape), q0)
        q_max = np.maximum(np.broadcast_to(self.limits.q_max, q0.shape), q0)
        if np.any(q_min < self.limits.q_min) or np.any(q_max > self.limits.q_max):
            log.warning("q0: outside the soft limits (inside the hard ones): soft limits widened to q0 there")
        z = np.zeros_like(q0)
        self._state = _State(q0.copy(), z.copy(), z.copy(), q0.copy(), z.copy(), z.copy(), q_min, q_max)

    def effective_limits(self, row: int = 0) -> JointLimits:
        """The soft limits of a row with its position limits as widened by reset()."""
        st = self._state
        return JointLimits(st.q_min[row].copy(), st.q_max[row].copy(), self.V, self.A, self.J, self._names)

    @property
    def q(self) -> np.ndarray:
        """(B, n) the last emitted command."""
        return self._state.q

    @property
    def v(self) -> np.ndarray:
        return self._state.v

    @property
    def a(self) -> np.ndarray:
        return self._state.a

    def count(self, name: str, hits: int = 1, detail: str = "") -> None:
        """Counts (and logs) an event of ``name`` (one of COUNTER_NAMES)."""
        if hits <= 0:
            return
        self.counters[name] += int(hits)
        st = self._state
        first = st is None or not st.hitting.get(name, False)
        if st is not None:
            st.hitting[name] = True
        (log.info if first else log.debug)("safety: %s x%d %s", name, hits, detail)

    def _hits(self, name: str, mask: np.ndarray) -> None:
        k = int(mask.sum())
        if k:
            joints = sorted({self._names[i] for i in np.flatnonzero(mask.any(axis=0))})
            self.count(name, k, f"({', '.join(joints[:6])}{'...' if len(joints) > 6 else ''})")
        elif self._state is not None:
            self._state.hitting[name] = False

    # -- the filter -----------------------------------------------------------------------------------------
    def _next(self, j):
        st, dt = self._state, self.dt
        a1 = st.a + j * dt
        v1 = st.v + a1 * dt
        return st.q + v1 * dt, v1, a1

    def _position_ok(self, q1, v1, a1, qlim, J, A, upward: bool):
        """Whether next states (any shape; J, A, qlim broadcast) can still stop before q_max (upward) or q_min.
        The exact stop displacement is evaluated only where the cheap bound V_peak * T_stop does not already
        clear the limit (V_peak = v+ + a+^2 / 2J, T_stop = (a+ + A) / J + V_peak / A + A / J)."""
        dt = self.dt
        if not upward:  # mirror: q -> -q
            q1, v1, a1, qlim = -q1, -v1, -a1, -qlim
        ap = np.maximum(a1, 0.0)
        v_peak = np.maximum(v1, 0.0) + ap * ap / (2 * J)
        room = qlim - q1 - (2 * np.abs(v1) * dt + 2 * np.abs(a1) * dt * dt)
        ok = v_peak * ((ap + A) / J + v_peak / A + A / J) <= room
        near = ~ok
        if near.any():
            idx = np.nonzero(near)
            Jn, An = np.broadcast_to(J, near.shape)[idx], np.broadcast_to(A, near.shape)[idx]
            ok[idx] = stop_displacement(v1[idx], a1[idx], Jn, An) <= room[idx]
        return ok

    def _velocity_box(self):
        """Jerk bounds (lo, hi) keeping Phi+ = v' + a'+^2 / 2J + a'+ dt <= V and the mirror Phi- <= V, with
        a' = a + j dt, v' = v + a' dt: Phi+ = v + 2 a' dt + a'^2 / 2J for a' > 0, so (closed form)
        a' <= -2 J dt + sqrt((2 J dt)^2 + 2 J (V - v))."""
        st, dt, J, V = self._state, self.dt, self.J, self.V
        c = 2 * J * dt
        a_up = -c + np.sqrt(c * c + 2 * J * np.maximum(V - st.v, 0.0))
        a_dn = -c + np.sqrt(c * c + 2 * J * np.maximum(V + st.v, 0.0))
        return (-a_dn - st.a) / dt, (a_up - st.a) / dt

    def _desired_jerk(self, qd, stop):
        st, g, dt = self._state, self.gains, self.dt
        J, A, V = self.J, self.A, self.V
        vr = np.clip((qd - st.qd_prev) / dt, -V, V)
        ar = np.clip((vr - st.vr_prev) / dt, -A, A)
        e_q = st.qd_prev - st.q
        a_c = g.sqrt_acc_fraction * A
        f = np.sign(e_q) * np.minimum(g.kq * np.abs(e_q), np.sqrt(2 * a_c * np.abs(e_q)))
        e_v = (st.vr_prev - st.v) + f
        a_cmd = ar + g.kv * e_v
        self._hits("acceleration_limited", np.abs(a_cmd) > A)
        a_cmd = np.clip(a_cmd, -A, A)
        j_track = (a_cmd - st.a) / dt
        if stop is not None and np.any(stop):
            s = g.stop_fraction
            a_stop = np.clip(-g.stop_kv * st.v, -s * A, s * A)
            j_stop = np.clip((a_stop - st.a) / dt, -s * J, s * J)
            j_track = np.where(stop[:, None], j_stop, j_track)
        st.vr_prev, st.ar_prev = vr, ar
        return j_track

    def step(self, q_cmd, stop=None) -> np.ndarray:
        """One control tick: the commanded joint positions q_cmd (B, n) or (n,) [rad] (NaN/Inf allowed: that
        row holds its last safe command and stops smoothly) and ``stop`` (B,) bool or a bool (the watchdog's or
        a rejected policy output's smooth stop) -> the safe command (B, n) or (n,), also in ``self.q``."""
        if self._state is None:
            raise RuntimeError("SafetyLayer.step: call reset(q0) first")
        st, dt = self._state, self.dt
        qd = np.array(np.broadcast_to(np.asarray(st.q if q_cmd is None else q_cmd, dtype=np.float64),
                                      (self.batch, self.n)))
        stop = np.zeros(self.batch, bool) if stop is None else np.array(np.broadcast_to(stop, (self.batch,)), bool)
        bad = ~np.isfinite(qd)
        if bad.any():
            bad_rows = bad.any(axis=1)
            self.count("nonfinite_command", int(bad_rows.sum()))
            stop |= bad_rows
            qd[bad] = st.qd_prev[bad]
        if stop.any():
            self.count("stop_ticks", int(stop.sum()))
            qd[stop] = st.qd_prev[stop]  # a stop holds the last target (the feed-forward vanishes)
        clipped = (qd < st.q_min) | (qd > st.q_max)
        self._hits("position_target_clipped", clipped)
        qd = np.clip(qd, st.q_min, st.q_max)

        J, A = self.J, self.A
        j_des = self._desired_jerk(qd, stop)
        self._hits("jerk_limited", np.abs(j_des) > J)
        j_lo = np.maximum(-J, (-A - st.a) / dt)  # |j| <= J and |a'| <= A; contains 0 since |a| <= A
        j_hi = np.minimum(J, (A - st.a) / dt)
        v_lo, v_hi = self._velocity_box()
        # where the velocity bound asks for more than the box allows, the box's extreme (it never increases Phi)
        hi = np.maximum(np.minimum(j_hi, v_hi), j_lo)
        lo = np.minimum(np.maximum(j_lo, v_lo), hi)
        self._hits("velocity_braking", (j_des > hi) & (hi < j_hi) | (j_des < lo) & (lo > j_lo))
        j = np.clip(j_des, lo, hi)

        q1, v1, a1 = self._next(j)
        up_bad = ~self._position_ok(q1, v1, a1, st.q_max, J, A, True)
        dn_bad = ~self._position_ok(q1, v1, a1, st.q_min, J, A, False)
        self._hits("position_braking", up_bad | dn_bad)
        conflict = up_bad & dn_bad
        self._hits("braking_conflict", conflict)
        if up_bad.any() or dn_bad.any():
            j = self._brake(j, lo, hi, up_bad & ~conflict, dn_bad & ~conflict)
            if conflict.any():  # cannot happen inside the invariant set: brake along the motion
                j = np.where(conflict, np.where(st.v > 0, lo, hi), j)

        q1, v1, a1 = self._next(j)
        # the finite differences of the emitted numbers are the state (bit-for-bit what a differentiator sees)
        v_fd = (q1 - st.q) / dt
        a_fd = (v_fd - st.v) / dt
        st.q, st.v, st.a = q1, v_fd, a_fd
        st.qd_prev = qd
        viol = (q1 < self.hard.q_min) | (q1 > self.hard.q_max) | (np.abs(v_fd) > self.hard.v_max) | \
            (np.abs(a_fd) > self.hard.a_max)
        if viol.any():
            log.error("safety: emitted a command beyond a hard limit (a bug)")
            self._hits("limit_violation", viol)
        out = st.q.copy()
        return out[0] if self.batch == 1 and (q_cmd is None or np.ndim(q_cmd) == 1) else out

    def _brake(self, j, j_lo, j_hi, up_bad, dn_bad):
        """Rows/joints failing the upward (downward) check: the largest (smallest) jerk between the box's
        braking jerk and the desired one that passes, by bisection; the braking jerk if none does."""
        for bad, brake, upward in ((up_bad, j_lo, True), (dn_bad, j_hi, False)):
            if not bad.any():
                continue
            idx = np.nonzero(bad)
            sub = lambda x: x[idx]  # noqa: E731
            good, fail = sub(brake).copy(), sub(j).copy()
            st = self._state
            q0, v0, a0 = sub(st.q), sub(st.v), sub(st.a)
            J, A = self.J[idx[1]], self.A[idx[1]]
            qlim = st.q_max[idx] if upward else st.q_min[idx]

            def passes(jj):
                a1 = a0 + jj * self.dt
                v1 = v0 + a1 * self.dt
                return self._position_ok(q0 + v1 * self.dt, v1, a1, qlim, J, A, upward)

            for _ in range(self.gains.bisection_steps):
                mid = 0.5 * (good + fail)
                p = passes(mid)
                good = np.where(p, mid, good)
                fail = np.where(p, fail, mid)
            j = j.copy()
            j[idx] = good
        return j

    def summary(self, what: str = "episode") -> dict:
        """The non-zero counters, logged at WARNING when there are any (INFO otherwise)."""
        hits = {k: v for k, v in self.counters.items() if v}
        (log.warning if hits else log.info)("safety: %s limit hits (joint-ticks): %s", what, hits or "none")
        return hits

    def reject_policy_output(self, reason: str) -> None:
        """Counts and logs a rejected policy output (the runtime then holds and stops smoothly)."""
        self.count("rejected_policy_output", 1, reason)
        log.warning("safety: policy output rejected (%s): holding the last safe command", reason)
