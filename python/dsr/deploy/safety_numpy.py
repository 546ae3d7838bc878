"""The safety layer's NumPy backend (``SafetyLayer(backend="numpy")``): the jerk-limited tracking filter of
``cpp/src/safety_filter.cpp`` in NumPy, vectorized over B robots x n joints, and the shared pieces of both
backends (the hit-count layout ``ROW_EVENTS`` / ``JOINT_EVENTS``, ``stop_displacement``).

The algorithm (jerk cascade, jerk box, velocity braking, position braking with bisection) is described in
``dsr.deploy.safety`` and docs/deploy.md. This module holds only the arithmetic: ``step`` advances a
``FilterState`` by one tick and returns the safe command and this tick's hit counts, in the layout the C++ kernel
returns them (``row_hits`` (2,) robots: nonfinite_command, stop_ticks; ``joint_hits`` (7, n) robots per joint:
``JOINT_EVENTS``). The C++ kernel evaluates the same expressions in the same order, so both agree bit for bit
(the tests compare them through ``dsr.reference.safety_filter``, which is this module).
Units: rad, rad/s, rad/s^2, rad/s^3, dt [s].
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["ROW_EVENTS", "JOINT_EVENTS", "FilterState", "initial_state", "stop_displacement", "position_ok",
           "step"]

ROW_EVENTS = ("nonfinite_command", "stop_ticks")
JOINT_EVENTS = ("position_target_clipped", "acceleration_limited", "jerk_limited", "velocity_braking",
                "position_braking", "braking_conflict", "limit_violation")


@dataclass
class FilterState:
    """(B, n) arrays: the emitted command q and its finite differences v, a; the previous (clipped) target
    qd_prev and its clipped differences vr_prev, ar_prev; the row's position limits q_min, q_max (the soft ones,
    widened to include the reset configuration)."""

    q: np.ndarray
    v: np.ndarray
    a: np.ndarray
    qd_prev: np.ndarray
    vr_prev: np.ndarray
    ar_prev: np.ndarray
    q_min: np.ndarray
    q_max: np.ndarray


def initial_state(q0: np.ndarray, soft_q_min: np.ndarray, soft_q_max: np.ndarray) -> FilterState:
    """At rest at q0 (B, n), each row's limits the soft ones (n,) widened to include q0."""
    q0 = np.array(q0, dtype=np.float64)
    z = np.zeros_like(q0)
    return FilterState(q0.copy(), z.copy(), z.copy(), q0.copy(), z.copy(), z.copy(),
                       np.minimum(np.broadcast_to(soft_q_min, q0.shape), q0),
                       np.maximum(np.broadcast_to(soft_q_max, q0.shape), q0))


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


def position_ok(q1, v1, a1, qlim, J, A, dt: float, upward: bool):
    """Whether next states (any shape; J, A, qlim broadcast) can still stop before q_max (upward) or q_min, with
    the pad 2 |v| dt + 2 |a| dt^2 absorbing the discretization. The exact stop displacement is evaluated only
    where the cheap bound V_peak * T_stop does not already clear the limit (V_peak = v+ + a+^2 / 2J,
    T_stop = (a+ + A) / J + V_peak / A + A / J)."""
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


def _next(st: FilterState, j, dt: float):
    a1 = st.a + j * dt
    v1 = st.v + a1 * dt
    return st.q + v1 * dt, v1, a1


def _velocity_box(st: FilterState, J, V, dt: float):
    """Jerk bounds (lo, hi) keeping Phi+ = v' + a'+^2 / 2J + a'+ dt <= V and the mirror Phi- <= V, with
    a' = a + j dt, v' = v + a' dt: Phi+ = v + 2 a' dt + a'^2 / 2J for a' > 0, so (closed form)
    a' <= -2 J dt + sqrt((2 J dt)^2 + 2 J (V - v))."""
    c = 2 * J * dt
    a_up = -c + np.sqrt(c * c + 2 * J * np.maximum(V - st.v, 0.0))
    a_dn = -c + np.sqrt(c * c + 2 * J * np.maximum(V + st.v, 0.0))
    return (-a_dn - st.a) / dt, (a_up - st.a) / dt


def _desired_jerk(st: FilterState, qd, stop, J, A, V, gains, dt: float):
    """The cascade's jerk (B, n) and the acceleration_limited mask."""
    g = gains
    vr = np.clip((qd - st.qd_prev) / dt, -V, V)
    ar = np.clip((vr - st.vr_prev) / dt, -A, A)
    e_q = st.qd_prev - st.q
    a_c = g.sqrt_acc_fraction * A
    f = np.sign(e_q) * np.minimum(g.kq * np.abs(e_q), np.sqrt(2 * a_c * np.abs(e_q)))
    e_v = (st.vr_prev - st.v) + f
    a_cmd = ar + g.kv * e_v
    acc_limited = np.abs(a_cmd) > A
    a_cmd = np.clip(a_cmd, -A, A)
    j_track = (a_cmd - st.a) / dt
    if np.any(stop):
        s = g.stop_fraction
        a_stop = np.clip(-g.stop_kv * st.v, -s * A, s * A)
        j_stop = np.clip((a_stop - st.a) / dt, -s * J, s * J)
        j_track = np.where(stop[:, None], j_stop, j_track)
    st.vr_prev, st.ar_prev = vr, ar
    return j_track, acc_limited


def _brake(st: FilterState, j, j_lo, j_hi, up_bad, dn_bad, J, A, gains, dt: float):
    """Joints failing the upward (downward) check: the largest (smallest) jerk between the box's braking jerk and
    the chosen one that passes, by bisection; the braking jerk if none does."""
    for bad, brake, upward in ((up_bad, j_lo, True), (dn_bad, j_hi, False)):
        if not bad.any():
            continue
        idx = np.nonzero(bad)
        good, fail = brake[idx].copy(), j[idx].copy()
        q0, v0, a0 = st.q[idx], st.v[idx], st.a[idx]
        Ji, Ai = J[idx[1]], A[idx[1]]
        qlim = st.q_max[idx] if upward else st.q_min[idx]

        def passes(jj):
            a1 = a0 + jj * dt
            v1 = v0 + a1 * dt
            return position_ok(q0 + v1 * dt, v1, a1, qlim, Ji, Ai, dt, upward)

        for _ in range(gains.bisection_steps):
            mid = 0.5 * (good + fail)
            p = passes(mid)
            good = np.where(p, mid, good)
            fail = np.where(p, fail, mid)
        j = j.copy()
        j[idx] = good
    return j


def step(st: FilterState, q_cmd, stop, limits, hard, gains, dt: float):
    """One tick, advancing ``st`` in place.

    Args:
        st: the state (B, n). q_cmd: (B, n) commanded positions [rad] (NaN/Inf allowed: that row holds its last
            target and stops smoothly), or None (hold: the last emitted command). stop: (B,) bool or None.
        limits: the soft limits (attributes q_min, q_max, v_max, a_max, j_max, (n,); q_min/q_max unused: the
            state's widened ones apply); hard: the hard limits (q_min, q_max, v_max, a_max) checked on the output.
        gains: the cascade (attributes kq, kv, sqrt_acc_fraction, stop_kv, stop_fraction, bisection_steps).
    Returns:
        q_out (B, n) the safe command (a new array), row_hits (2,) int64, joint_hits (7, n) int64.
    """
    B, n = st.q.shape
    J, A, V = limits.j_max, limits.a_max, limits.v_max
    qd = np.array(np.broadcast_to(st.q if q_cmd is None else np.asarray(q_cmd, dtype=np.float64), (B, n)))
    stop = np.zeros(B, bool) if stop is None else np.array(np.broadcast_to(stop, (B,)), bool)
    row_hits = np.zeros(len(ROW_EVENTS), np.int64)
    joint_hits = np.zeros((len(JOINT_EVENTS), n), np.int64)
    bad = ~np.isfinite(qd)
    if bad.any():
        bad_rows = bad.any(axis=1)
        row_hits[0] = bad_rows.sum()
        stop |= bad_rows
        qd[bad] = st.qd_prev[bad]
    if stop.any():
        row_hits[1] = stop.sum()
        qd[stop] = st.qd_prev[stop]  # a stop holds the last target (the feed-forward vanishes)
    joint_hits[0] = ((qd < st.q_min) | (qd > st.q_max)).sum(axis=0)
    qd = np.clip(qd, st.q_min, st.q_max)

    j_des, acc_limited = _desired_jerk(st, qd, stop, J, A, V, gains, dt)
    joint_hits[1] = acc_limited.sum(axis=0)
    joint_hits[2] = (np.abs(j_des) > J).sum(axis=0)
    j_lo = np.maximum(-J, (-A - st.a) / dt)  # |j| <= J and |a'| <= A; contains 0 since |a| <= A
    j_hi = np.minimum(J, (A - st.a) / dt)
    v_lo, v_hi = _velocity_box(st, J, V, dt)
    # where the velocity bound asks for more than the box allows, the box's extreme (it never increases Phi)
    hi = np.maximum(np.minimum(j_hi, v_hi), j_lo)
    lo = np.minimum(np.maximum(j_lo, v_lo), hi)
    joint_hits[3] = ((j_des > hi) & (hi < j_hi) | (j_des < lo) & (lo > j_lo)).sum(axis=0)
    j = np.clip(j_des, lo, hi)

    q1, v1, a1 = _next(st, j, dt)
    up_bad = ~position_ok(q1, v1, a1, st.q_max, J, A, dt, True)
    dn_bad = ~position_ok(q1, v1, a1, st.q_min, J, A, dt, False)
    conflict = up_bad & dn_bad
    joint_hits[4] = (up_bad | dn_bad).sum(axis=0)
    joint_hits[5] = conflict.sum(axis=0)
    if up_bad.any() or dn_bad.any():
        j = _brake(st, j, lo, hi, up_bad & ~conflict, dn_bad & ~conflict, J, A, gains, dt)
        if conflict.any():  # cannot happen inside the invariant set: brake along the motion
            j = np.where(conflict, np.where(st.v > 0, lo, hi), j)

    q1, v1, a1 = _next(st, j, dt)
    # the finite differences of the emitted numbers are the state (bit-for-bit what a differentiator sees)
    v_fd = (q1 - st.q) / dt
    a_fd = (v_fd - st.v) / dt
    st.q, st.v, st.a = q1, v_fd, a_fd
    st.qd_prev = qd
    joint_hits[6] = ((q1 < hard.q_min) | (q1 > hard.q_max) | (np.abs(v_fd) > hard.v_max) |
                     (np.abs(a_fd) > hard.a_max)).sum(axis=0)
    return q1.copy(), row_hits, joint_hits
