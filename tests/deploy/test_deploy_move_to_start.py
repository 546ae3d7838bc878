"""Move-to-start (dsr.deploy.move_to_start): ruckig's jerk-limited move, sampled at 1 kHz through the safety
layer, from random start configurations reaches the target within 1e-6 rad and stays within every limit."""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dsr.deploy.move_to_start import START_INSET, clamp_start, plan_move_to_start
from dsr.deploy.safety import JointLimits, SafetyLayer
from tests.deploy.test_deploy_safety import StreamChecker

SOFT = JointLimits.soft()


def run_move(q0, q1, speed_fraction=0.5):
    layer = SafetyLayer()
    layer.reset(q0)
    plan = plan_move_to_start(q0, q1, SOFT, speed_fraction=speed_fraction)
    chk = StreamChecker(q0[None])
    plan_chk = StreamChecker(q0[None])
    for q in plan.samples:
        plan_chk.push(q[None], SOFT.q_min, SOFT.q_max)
        chk.push(layer.step(q)[None], SOFT.q_min, SOFT.q_max)
    return plan, layer, chk, plan_chk


@settings(max_examples=6, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), speed=st.sampled_from([0.3, 0.5, 0.9]))
def test_random_moves_reach_the_target_within_limits(seed, speed):
    rng = np.random.default_rng(seed)
    lo, hi = SOFT.q_min + START_INSET, SOFT.q_max - START_INSET
    q0, q1 = (lo + rng.uniform(size=23) * (hi - lo) for _ in range(2))
    plan, layer, chk, plan_chk = run_move(q0, q1, speed)
    assert np.max(np.abs(plan.samples[-1] - q1)) == 0.0
    assert np.max(np.abs(layer.q[0] - q1)) <= 1e-6  # the command at the end of the move
    chk.assert_safe()
    # the plan itself is inside speed x the soft limits (ruckig's guarantee, seen through the differences)
    for k in ("v_soft", "a_soft", "j_soft"):
        assert plan_chk.ratio[k] <= speed + 1e-6, (k, plan_chk.ratio)
    # the safety layer passed the plan through: it never had to intervene
    assert layer.counters["jerk_limited"] == layer.counters["position_braking"] == 0
    np.testing.assert_allclose(layer.q[0], q1, atol=1e-9)


def test_move_to_a_demonstration_start_pose():
    """The target of a real episode: IK of a demo's first wrist pose and hand IK of its fingertips."""
    from dsr.data.demos import make_demo
    from dsr.data.features import to_features
    from dsr.deploy.policy import ZeroResidualPolicy
    from dsr.deploy.runtime import FixedReference, PolicyRuntime

    rt = PolicyRuntime(ZeroResidualPolicy(), FixedReference(to_features(make_demo("bowl", 0.1, seed=2))))
    start = rt.start(np.array([0.55, 0.0, 0.03, 1.0, 0.0, 0.0, 0.0]))
    q1 = clamp_start(start["q"], SOFT)
    from dsr.robot.description import load_description

    q0 = np.concatenate([load_description().arm.q_home, q1[7:] * 0.0 + SOFT.q_min[7:] + START_INSET])
    plan, layer, chk, _ = run_move(q0, q1)
    assert np.max(np.abs(layer.q[0] - q1)) <= 1e-6
    chk.assert_safe()
    assert 0.1 < plan.duration < 10.0


def test_bad_inputs_raise():
    q = (SOFT.q_min + SOFT.q_max) / 2
    with pytest.raises(ValueError, match="q_target"):
        plan_move_to_start(q, SOFT.q_max + 0.1, SOFT)
    with pytest.raises(ValueError, match="q_current"):
        plan_move_to_start(np.full(23, np.nan), q, SOFT)
    with pytest.raises(ValueError, match="speed_fraction"):
        plan_move_to_start(q, q, SOFT, speed_fraction=0.0)
