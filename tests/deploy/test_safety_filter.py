"""The C++ safety filter (dsr._core.safety_filter_step, the SafetyLayer's default backend) against its NumPy
reference (dsr.reference.safety_filter: the SafetyLayer's NumPy backend, dsr.deploy.safety_numpy): the same
commands and the same counters and log records on long random and adversarial streams; the binding rejects bad
arguments with a ValueError naming them."""
from __future__ import annotations

import logging

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dsr import _core
from dsr.deploy.safety import COUNTER_NAMES, JointLimits, SafetyLayer, TrackerGains
from tests.deploy.test_deploy_safety import PATTERNS, StreamChecker, adversarial_outputs, to_joint_command

SOFT = JointLimits.soft()
HARD = JointLimits.hard()


@pytest.fixture(autouse=True)
def _quiet_safety_log():
    logger = logging.getLogger("dsr.deploy.safety")
    old = logger.level
    logger.setLevel(logging.ERROR)
    yield
    logger.setLevel(old)


def start_configuration(rng, batch: int, start: str) -> np.ndarray:
    if start == "at_limits":
        return np.where(rng.uniform(size=(batch, 23)) < 0.5, SOFT.q_min, SOFT.q_max)
    if start == "between_soft_and_hard":  # reset() widens those rows' soft limits
        return np.where(rng.uniform(size=(batch, 23)) < 0.5, (SOFT.q_min + HARD.q_min) / 2,
                        (SOFT.q_max + HARD.q_max) / 2)
    return SOFT.q_min + rng.uniform(size=(batch, 23)) * (SOFT.q_max - SOFT.q_min)


def run_parity(seed: int, pattern: str, hold: int, batch: int, ticks: int, start: str, gains=TrackerGains()):
    """Both backends on one stream; every output compared, the counters compared at the end. Returns the C++
    layer and the number of ticks that hit some limit (so that a test can insist the stream was adversarial)."""
    rng = np.random.default_rng(seed)
    layers = [SafetyLayer(batch=batch, gains=gains, backend=b) for b in ("cpp", "numpy")]
    q0 = start_configuration(rng, batch, start)
    for layer in layers:
        layer.reset(q0)
    chk = StreamChecker(q0)
    q_min = np.array([layers[0].effective_limits(b).q_min for b in range(batch)])
    q_max = np.array([layers[0].effective_limits(b).q_max for b in range(batch)])
    active = 0
    cmd = None
    for k in range(ticks):
        if k % hold == 0:
            cmd = to_joint_command(adversarial_outputs(rng, pattern, (batch, 23), k // hold))
        r = rng.uniform()
        stop = rng.uniform(size=batch) < 0.05 if r < 0.1 else (bool(r < 0.15) if r < 0.2 else None)
        q_in = None if rng.uniform() < 0.02 else cmd
        before = sum(layers[0].counters.values())
        out_cpp, out_ref = (layer.step(q_in, stop) for layer in layers)
        np.testing.assert_allclose(out_cpp, out_ref, rtol=0, atol=1e-9, err_msg=f"tick {k}")
        active += sum(layers[0].counters.values()) > before
        chk.push(out_cpp, q_min, q_max)
    assert layers[0].counters == layers[1].counters
    for name in ("q", "v", "a"):
        np.testing.assert_allclose(getattr(layers[0], name), getattr(layers[1], name), rtol=0, atol=1e-6)
    chk.assert_safe()
    return layers[0], active


@pytest.mark.parametrize("pattern", PATTERNS)
def test_parity_on_long_adversarial_streams(pattern):
    """3000 ticks x 16 robots per pattern, new commands every 1-3 ticks, random stops and holds."""
    layer, active = run_parity(seed=PATTERNS.index(pattern), pattern=pattern, hold=1 + PATTERNS.index(pattern) % 3,
                               batch=16, ticks=3000, start="at_limits")
    assert active > 100  # the stream did exercise the limits
    assert layer.counters["limit_violation"] == 0


def test_parity_policy_rate_stream_with_widened_limits():
    """Commands held 50 ticks (the 20 Hz policy), rows starting between the soft and the hard limits."""
    layer, _ = run_parity(seed=11, pattern="mixed", hold=50, batch=8, ticks=4000, start="between_soft_and_hard")
    hit = [k for k in ("position_target_clipped", "position_braking", "velocity_braking", "stop_ticks")
           if layer.counters[k] > 0]
    assert len(hit) >= 3, layer.counters


@settings(max_examples=12, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), pattern=st.sampled_from(PATTERNS), hold=st.sampled_from([1, 2, 5, 50]),
       start=st.sampled_from(["random", "at_limits", "between_soft_and_hard"]),
       kq=st.floats(1.0, 60.0), kv=st.floats(10.0, 300.0), bisection_steps=st.integers(0, 10))
def test_parity_property(seed, pattern, hold, start, kq, kv, bisection_steps):
    run_parity(seed, pattern, hold, batch=4, ticks=400, start=start,
               gains=TrackerGains(kq=kq, kv=kv, bisection_steps=bisection_steps))


def test_log_records_match_the_reference(caplog):
    """The same log records (level and message), in the same order, from both backends."""
    records = []
    for backend in ("cpp", "numpy"):
        rng = np.random.default_rng(5)
        layer = SafetyLayer(batch=3, backend=backend)
        layer.reset(start_configuration(rng, 3, "random"))
        caplog.clear()
        with caplog.at_level(logging.DEBUG, logger="dsr.deploy.safety"):
            for k in range(300):
                cmd = to_joint_command(adversarial_outputs(rng, "nan_inf" if k % 7 == 0 else "saturated", (3, 23), k))
                layer.step(cmd if k % 3 else layer.q, stop=k % 50 == 0)
            layer.summary()
        records.append([(r.levelno, r.getMessage()) for r in caplog.records])
    assert len(records[0]) > 20
    assert records[0] == records[1]
    assert any(level == logging.INFO for level, _ in records[0]) and any(lv == logging.DEBUG for lv, _ in records[0])


def test_feasible_input_passes_through_exactly_on_both_backends():
    t = np.arange(1, 1001) * 0.001
    q = SOFT.q_min + 0.5 * (SOFT.q_max - SOFT.q_min)
    amp = 0.2 * (1 - np.cos(2 * np.pi * t / 2.0))[:, None]
    outs = []
    for backend in ("cpp", "numpy"):
        layer = SafetyLayer(backend=backend)
        layer.reset(q)
        outs.append(np.array([layer.step(q + a) for a in amp]))
        assert all(layer.counters[k] == 0 for k in COUNTER_NAMES)
    np.testing.assert_allclose(outs[0], q + amp, atol=1e-12, rtol=0)
    np.testing.assert_array_equal(outs[0], outs[1])


def test_step_accepts_what_the_reference_accepts():
    """Lists, float32, a (1, n) command for B = 1, a (n,) command broadcast to B rows, int stop flags."""
    a, b = SafetyLayer(batch=2), SafetyLayer(batch=2, backend="numpy")
    q0 = (SOFT.q_min + SOFT.q_max) / 2
    for layer in (a, b):
        layer.reset(q0)
    for cmd, stop in ((list(q0 + 0.01), None), ((q0 + 0.02).astype(np.float32), [0, 1]), (q0[None] - 0.01, True),
                      (np.asfortranarray(np.stack([q0, q0 + 0.01])), np.array([True, False]))):
        np.testing.assert_array_equal(a.step(cmd, stop), b.step(cmd, stop))
    single = SafetyLayer()
    single.reset(q0)
    assert single.step(q0).shape == (23,) and single.step(q0[None]).shape == (1, 23) and single.step(None).shape == (23,)
    assert a.counters == b.counters


def _kernel():
    c = np.ascontiguousarray
    model = _core.SafetyFilterModel(c(SOFT.q_min), c(SOFT.q_max), c(SOFT.v_max), c(SOFT.a_max), c(SOFT.j_max),
                                    c(HARD.q_min), c(HARD.q_max), c(HARD.v_max), c(HARD.a_max))
    state = _core.SafetyFilterState(model, 2)
    state.reset(model, np.tile((SOFT.q_min + SOFT.q_max) / 2, (2, 1)))
    return model, state


def test_binding_rejects_bad_arguments():
    model, state = _kernel()
    good, out = np.tile((SOFT.q_min + SOFT.q_max) / 2, (2, 1)), np.empty((2, 23))
    assert _core.safety_filter_step(model, state, good, None, out) == 0
    cases = [
        ("q_cmd", dict(q_cmd=np.zeros((3, 23)))),
        ("q_cmd", dict(q_cmd=np.zeros(23))),  # (n,) only for B = 1
        ("q_cmd", dict(q_cmd=good.astype(np.float32))),
        ("q_cmd", dict(q_cmd=np.asfortranarray(good))),
        ("q_cmd", dict(q_cmd=[0.0] * 46)),
        ("stop", dict(stop=np.zeros(2, np.float64))),
        ("stop", dict(stop=np.zeros(3, bool))),
        ("q_out", dict(q_out=np.empty((2, 22)))),
        ("q_out", dict(q_out=np.empty((2, 23), np.float32))),
        ("q_out", dict(q_out=good)),  # shares memory with q_cmd
    ]
    for name, kw in cases:
        args = dict(q_cmd=good, stop=None, q_out=out)
        args.update(kw)
        with pytest.raises(ValueError, match=name):
            _core.safety_filter_step(model, state, args["q_cmd"], args["stop"], args["q_out"])
    read_only = np.empty((2, 23))
    read_only.flags.writeable = False
    with pytest.raises(ValueError, match="q_out"):
        _core.safety_filter_step(model, state, good, None, read_only)
    other = _core.SafetyFilterModel(*(np.ascontiguousarray(x[:7]) for x in (
        SOFT.q_min, SOFT.q_max, SOFT.v_max, SOFT.a_max, SOFT.j_max, HARD.q_min, HARD.q_max, HARD.v_max, HARD.a_max)))
    with pytest.raises(ValueError, match="state"):
        _core.safety_filter_step(other, state, good, None, out)
    with pytest.raises(ValueError, match="q0"):
        state.reset(model, np.full((2, 23), np.nan))
    with pytest.raises(ValueError, match="batch"):
        _core.SafetyFilterState(model, 0)


def test_model_rejects_bad_limits():
    args = [np.ascontiguousarray(x) for x in (SOFT.q_min, SOFT.q_max, SOFT.v_max, SOFT.a_max, SOFT.j_max,
                                              HARD.q_min, HARD.q_max, HARD.v_max, HARD.a_max)]
    for k, name in ((0, "q_min"), (2, "v_max"), (4, "j_max"), (8, "hard_a_max")):
        bad = [a.copy() for a in args]
        bad[k][3] = np.nan
        with pytest.raises(ValueError, match=name):
            _core.SafetyFilterModel(*bad)
    bad = [a.copy() for a in args]
    bad[4] = bad[4][:5]
    with pytest.raises(ValueError, match="j_max"):
        _core.SafetyFilterModel(*bad)
    with pytest.raises(ValueError, match="dt"):
        _core.SafetyFilterModel(*args, dt=0.0)
    with pytest.raises(ValueError, match="bisection_steps"):
        _core.SafetyFilterModel(*args, bisection_steps=-1)
    with pytest.raises(ValueError, match="backend"):
        SafetyLayer(backend="fortran")


def test_state_views_are_read_only_snapshots():
    layer = SafetyLayer()
    q0 = (SOFT.q_min + SOFT.q_max) / 2
    layer.reset(q0)
    q_before = layer.q
    layer.step(q0 + 0.05)
    np.testing.assert_array_equal(q_before[0], q0)  # the snapshot did not move with the state
    _, state = _kernel()
    with pytest.raises(ValueError):
        state.q[0, 0] = 1.0
