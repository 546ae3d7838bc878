"""The safety layer (dsr.deploy.safety): no streamed 1 kHz command exceeds a position, velocity, acceleration or
jerk limit (the stream differentiated numerically) and none is NaN, for >= 10^6 random and adversarial policy
outputs; the watchdog stops smoothly; limit hits are counted and logged."""
from __future__ import annotations

import logging

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dsr.deploy.safety import COUNTER_NAMES, HAND_LIMITS, JointLimits, SafetyLayer, Watchdog, stop_displacement

HARD = JointLimits.hard()
SOFT = JointLimits.soft()
DT = 0.001
PATTERNS = ("uniform", "saturated", "alternating", "nan_inf", "beyond", "mixed")


@pytest.fixture(autouse=True)
def _quiet_safety_log():
    """The adversarial streams hit limits on every tick; keep pytest's log capture small (the logging itself is
    tested in test_limit_hits_are_counted_and_logged)."""
    logger = logging.getLogger("dsr.deploy.safety")
    old = logger.level
    logger.setLevel(logging.ERROR)
    yield
    logger.setLevel(old)


class StreamChecker:
    """Numerical differentiation of a (B, n) command stream, tick by tick, started at rest at q0; keeps the
    largest ratios to the limits and whether anything was non-finite."""

    def __init__(self, q0):
        self.q, self.v, self.a = q0.copy(), np.zeros_like(q0), np.zeros_like(q0)
        self.ratio = {"v_soft": 0.0, "a_soft": 0.0, "j_soft": 0.0, "v_hard": 0.0, "a_hard": 0.0, "j_hard": 0.0}
        self.pos_out_hard = 0
        self.pos_out_soft = 0.0
        self.nonfinite = 0
        self.ticks = 0

    def push(self, q, q_min_soft, q_max_soft):
        self.nonfinite += int((~np.isfinite(q)).sum())
        v = (q - self.q) / DT
        a = (v - self.v) / DT
        j = (a - self.a) / DT
        for name, x, soft, hard in (("v", v, SOFT.v_max, HARD.v_max), ("a", a, SOFT.a_max, HARD.a_max),
                                    ("j", j, SOFT.j_max, HARD.j_max)):
            self.ratio[f"{name}_soft"] = max(self.ratio[f"{name}_soft"], float(np.max(np.abs(x) / soft)))
            self.ratio[f"{name}_hard"] = max(self.ratio[f"{name}_hard"], float(np.max(np.abs(x) / hard)))
        self.pos_out_hard += int(((q < HARD.q_min) | (q > HARD.q_max)).sum())
        self.pos_out_soft = max(self.pos_out_soft, float(np.max(np.maximum(q_min_soft - q, q - q_max_soft))))
        self.q, self.v, self.a = q.copy(), v, a
        self.ticks += 1

    def assert_safe(self):
        assert self.nonfinite == 0
        assert self.pos_out_hard == 0
        assert self.pos_out_soft <= 1e-12, self.pos_out_soft
        # the soft limits hold up to floating-point rounding of the differences (~1e-12 relative)
        for k in ("v_soft", "a_soft", "j_soft"):
            assert self.ratio[k] <= 1.0 + 1e-9, (k, self.ratio)
        for k in ("v_hard", "a_hard", "j_hard"):
            assert self.ratio[k] < 1.0, (k, self.ratio)


def adversarial_outputs(rng, pattern: str, shape, k: int) -> np.ndarray:
    """Policy outputs u (B, 23) for output number k of a stream: normalized like an action in [-1, 1], some
    deliberately outside, non-finite or alternating."""
    if pattern == "mixed":
        pattern = PATTERNS[rng.integers(0, len(PATTERNS) - 1)]
    if pattern == "uniform":
        return rng.uniform(-1.0, 1.0, shape)
    if pattern == "saturated":
        return rng.choice([-1.0, 1.0], shape)
    if pattern == "alternating":
        return np.full(shape, 1.0 if k % 2 == 0 else -1.0) * np.where(rng.uniform(size=shape[1]) < 0.5, 1.0, -1.0)
    if pattern == "beyond":
        return rng.uniform(-10.0, 10.0, shape)
    u = rng.choice([-1.0, 1.0], shape)
    r = rng.uniform(size=shape)
    u[r < 0.1] = np.nan
    u[(r >= 0.1) & (r < 0.15)] = np.inf
    u[(r >= 0.15) & (r < 0.2)] = -np.inf
    return u


def to_joint_command(u: np.ndarray) -> np.ndarray:
    """u in [-1, 1] spans 1.25x the hard joint range (saturated outputs ask for positions beyond the limits)."""
    c, h = (HARD.q_min + HARD.q_max) / 2, (HARD.q_max - HARD.q_min) / 2
    return c + 1.25 * h * u


def run_stream(seed: int, pattern: str, hold: int, batch: int, outputs_per_row: int, start: str) -> int:
    rng = np.random.default_rng(seed)
    layer = SafetyLayer(batch=batch)
    if start == "at_limits":  # rest exactly on a soft limit, random side per joint
        q0 = np.where(rng.uniform(size=(batch, 23)) < 0.5, SOFT.q_min, SOFT.q_max)
    else:
        q0 = SOFT.q_min + rng.uniform(size=(batch, 23)) * (SOFT.q_max - SOFT.q_min)
    layer.reset(q0)
    chk = StreamChecker(q0)
    for k in range(outputs_per_row):
        cmd = to_joint_command(adversarial_outputs(rng, pattern, (batch, 23), k))
        for _ in range(hold):
            chk.push(layer.step(cmd), SOFT.q_min, SOFT.q_max)
    chk.assert_safe()
    assert layer.counters["limit_violation"] == 0
    return batch * outputs_per_row


def test_property_one_million_adversarial_outputs():
    """>= 10^6 policy outputs in total: 24 hypothesis examples x 2000 streams x 25 outputs (held 1-4 ticks, the
    harshest: a new extreme command every few ms), plus 8 examples x 250 streams x 12 outputs held 50 ticks (one
    20 Hz policy period each). Every emitted command is checked after numerical differentiation."""
    total = []

    @settings(max_examples=24, deadline=None)
    @given(seed=st.integers(0, 2**32 - 1), pattern=st.sampled_from(PATTERNS), hold=st.sampled_from([1, 2, 4]),
           start=st.sampled_from(["random", "at_limits"]))
    def fast(seed, pattern, hold, start):
        total.append(run_stream(seed, pattern, hold, 2000, 25, start))

    @settings(max_examples=8, deadline=None)
    @given(seed=st.integers(0, 2**32 - 1), pattern=st.sampled_from(PATTERNS),
           start=st.sampled_from(["random", "at_limits"]))
    def policy_rate(seed, pattern, start):
        total.append(run_stream(seed, pattern, 50, 250, 12, start))

    fast()
    policy_rate()
    assert sum(total) >= 1_000_000, sum(total)


def test_feasible_input_passes_through_exactly():
    """In sync with a stream inside the limits, the filter is transparent (no tracking error added)."""
    t = np.arange(1, 2001) * DT
    q = SOFT.q_min + 0.5 * (SOFT.q_max - SOFT.q_min)
    amp = 0.2 * (1 - np.cos(2 * np.pi * t / 2.0))[:, None]  # starts at rest; peak jerk 0.2 (2 pi / 2)^3 ~ 6 rad/s^3
    layer = SafetyLayer()
    layer.reset(q)
    out = np.array([layer.step(q + a) for a in amp])
    np.testing.assert_allclose(out, q + amp, atol=1e-12, rtol=0)
    assert all(layer.counters[k] == 0 for k in COUNTER_NAMES)


def test_nan_command_holds_last_safe_command_and_stops():
    layer = SafetyLayer()
    q0 = (SOFT.q_min + SOFT.q_max) / 2
    layer.reset(q0)
    for k in range(200):  # moving toward +0.3 rad
        layer.step(q0 + 0.3 * min(k / 200, 1.0))
    v_before = np.abs(layer.v).max()
    assert v_before > 0.5
    bad = np.full(23, np.nan)
    chk = StreamChecker(layer.q.copy())
    chk.v, chk.a = layer.v.copy(), layer.a.copy()
    for _ in range(800):
        chk.push(layer.step(bad)[None], SOFT.q_min, SOFT.q_max)
    chk.assert_safe()
    assert np.abs(layer.v).max() < 1e-3  # came to rest
    assert layer.counters["nonfinite_command"] == 800


def test_watchdog_stops_smoothly():
    """At full speed, the policy stops delivering: the arm decelerates with bounded jerk to rest, its speed
    never growing, and stays within all limits."""
    layer = SafetyLayer()
    q0 = SOFT.q_min + 0.3 * (SOFT.q_max - SOFT.q_min)
    layer.reset(q0)
    wd = Watchdog(deadline_ticks=51)
    chk = StreamChecker(q0[None])
    target = SOFT.q_max.copy()
    for _ in range(400):  # ramping to high speed toward the far limit
        wd.feed()
        wd.tick()
        chk.push(layer.step(target)[None], SOFT.q_min, SOFT.q_max)
    speed0 = np.abs(layer.v[0]).copy()
    assert speed0[:7].max() > 1.0
    speeds = []
    for _ in range(1000):  # no more policy steps
        expired = wd.tick()
        chk.push(layer.step(None, stop=expired)[None], SOFT.q_min, SOFT.q_max)
        speeds.append(np.abs(layer.v[0]).copy())
    chk.assert_safe()
    assert wd.tripped
    speeds = np.array(speeds)[51:]  # after the deadline
    assert speeds[-1].max() < 1e-3
    assert np.all(np.diff(speeds[:, :7], axis=0) <= 1e-9)  # monotone deceleration of the arm: no rebound
    # jerk-limited at the stop fraction: the deceleration ramps in over several ticks, not as a step
    assert chk.ratio["j_soft"] <= 1.0 + 1e-9


def test_stop_displacement_matches_simulated_braking():
    """The closed-form stop distance against a fine simulation of the same maneuver."""
    rng = np.random.default_rng(3)
    J, A = 3750.0, 7.5
    for _ in range(40):
        v, a = rng.uniform(-2.2, 2.2), rng.uniform(-A, A)
        d = float(stop_displacement(v, a, J, A))
        h, q, vv, aa, qmax = 2e-6, 0.0, v, a, 0.0
        while vv > 0 or aa > 0:
            if aa < 0 and vv - aa * aa / (2 * J) <= 0:
                j = J
            else:
                j = -J if aa > -A else 0.0
            aa = min(max(aa + j * h, -A), A)
            vv += aa * h
            q += vv * h
            qmax = max(qmax, q)
        assert abs(qmax - d) < 1e-4 * max(1.0, d), (v, a, d, qmax)


def test_limit_hits_are_counted_and_logged(caplog):
    layer = SafetyLayer()
    layer.reset((SOFT.q_min + SOFT.q_max) / 2)
    with caplog.at_level(logging.DEBUG, logger="dsr.deploy.safety"):
        layer.step(HARD.q_max + 1.0)  # a jump beyond the limits
        hits = layer.summary()
    assert layer.counters["position_target_clipped"] == 23 and layer.counters["jerk_limited"] > 0
    assert hits["position_target_clipped"] == 23
    assert any("position_target_clipped" in r.getMessage() for r in caplog.records)
    assert any(r.levelno == logging.WARNING and "limit hits" in r.getMessage() for r in caplog.records)


def test_limits_come_from_the_description():
    from dsr.robot.description import load_description

    d = load_description()
    np.testing.assert_array_equal(HARD.v_max[:7], d.arm.dq_max)
    np.testing.assert_array_equal(HARD.j_max[:7], d.arm.dddq_max)
    np.testing.assert_array_equal(HARD.q_min[7:], d.hand.q_min)
    assert np.all(HARD.v_max[7:] == HAND_LIMITS["v_max"])
    assert np.all(SOFT.q_max < HARD.q_max) and np.all(SOFT.j_max < HARD.j_max)
    with pytest.raises(ValueError, match="margins"):
        JointLimits.soft(margins={"bogus": 1.0})


def test_bad_reset_raises():
    layer = SafetyLayer()
    with pytest.raises(ValueError, match="q0"):
        layer.reset(HARD.q_max + 0.1)
    with pytest.raises(ValueError, match="q0"):
        layer.reset(np.full(23, np.nan))
    with pytest.raises(RuntimeError, match="reset"):
        SafetyLayer().step(np.zeros(23))
