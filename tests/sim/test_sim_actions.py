"""The six action representations (dsr.sim.actions): dimensions, the reference at zero action, limits, NaN."""
from __future__ import annotations

import math

import numpy as np
import pytest

from dsr import kernels
from dsr.kernels import ArmKinematics, HandKinematics
from dsr.sim.actions import ACTION_DIMS, ReferenceFrame, make_action
from dsr.sim.config import ACTION_REPRESENTATIONS, ActionConfig

N = 5
ARM = ArmKinematics.wrist()
HAND = HandKinematics.from_description()


def reference(rng, n=N) -> ReferenceFrame:
    R = kernels.axis_angle_to_matrix(0.3 * rng.standard_normal((n, 3)))
    return ReferenceFrame(
        wrist_pos=np.array([0.45, 0.0, 0.3]) + 0.05 * rng.standard_normal((n, 3)),
        wrist_quat=kernels.matrix_to_quat(R), tips_wrist=HAND.fk(0.5 * (HAND.q_min + HAND.q_max) + np.zeros((n, 16))).reshape(n, 12),
        arm_q=np.clip(ARM.q_min + 0.5 * (ARM.q_max - ARM.q_min) + 0.1 * rng.standard_normal((n, 7)), ARM.q_min, ARM.q_max),
        hand_q=np.clip(0.5 * (HAND.q_min + HAND.q_max) + 0.1 * rng.standard_normal((n, 16)), HAND.q_min, HAND.q_max))


def make(name, **kw):
    act = make_action(ActionConfig(representation=name, **kw), N, (ARM.q_min, ARM.q_max), (HAND.q_min, HAND.q_max), 0.05)
    return act


def started(name, ref, **kw):
    act = make(name, **kw)
    act.reset(None, ref, ref.arm_q, ref.hand_q)
    return act


@pytest.mark.parametrize("name", ACTION_REPRESENTATIONS)
def test_dimensions_and_one_target_per_part(name):
    ref = reference(np.random.default_rng(0))
    act = started(name, ref)
    assert act.dim == ACTION_DIMS[name] == {"task_residual": 18, "task_absolute": 18, "joint_residual": 23,
                                            "joint_absolute": 23, "object_centric": 22, "kinematic_retargeting": 0}[name]
    t = act(np.zeros((N, act.dim)), ref)
    assert (t.wrist_pos is None) == (t.wrist_quat is None) != (t.arm_q is None)
    assert (t.tips_wrist is None) != (t.hand_q is None)
    if act.dim:  # kinematic retargeting has no policy and ignores its (absent) action
        with pytest.raises(ValueError, match="actions"):
            act(np.zeros((N, act.dim + 1)), ref)


@pytest.mark.parametrize("name", ["task_residual", "kinematic_retargeting", "task_absolute", "object_centric"])
def test_zero_action_gives_the_reference_wrist(name):
    rng = np.random.default_rng(1)
    ref = reference(rng)
    act = started(name, ref)
    for _ in range(3):
        t = act(np.zeros((N, act.dim)), ref)
    np.testing.assert_allclose(t.wrist_pos, ref.wrist_pos, atol=1e-12)
    ang = kernels.geodesic_angle(kernels.quat_to_matrix(t.wrist_quat), kernels.quat_to_matrix(ref.wrist_quat))
    assert ang.max() < 1e-9
    if t.tips_wrist is not None:
        np.testing.assert_allclose(t.tips_wrist, ref.tips_wrist, atol=1e-12)


def test_joint_residual_zero_action_is_the_reference_ik():
    ref = reference(np.random.default_rng(2))
    act = started("joint_residual", ref)
    t = act(np.zeros((N, 23)), ref)
    np.testing.assert_allclose(t.arm_q, ref.arm_q)
    np.testing.assert_allclose(t.hand_q, ref.hand_q)


def test_task_residual_stays_within_table6_bounds():
    ref = reference(np.random.default_rng(3))
    act = started("task_residual", ref)
    for _ in range(200):  # full push: 0.02 m/s * 0.05 s per step accumulates past the 0.10 m bound
        t = act(np.ones((N, 18)), ref)
    d = t.wrist_pos - ref.wrist_pos
    np.testing.assert_allclose(d, 0.10, atol=1e-9)
    ang = kernels.geodesic_angle(kernels.quat_to_matrix(t.wrist_quat), kernels.quat_to_matrix(ref.wrist_quat))
    np.testing.assert_allclose(ang, math.sqrt(3) * math.radians(40.0), atol=1e-9)
    np.testing.assert_allclose(t.tips_wrist - ref.tips_wrist, 0.05, atol=1e-9)


def test_task_residual_first_step_follows_table6_scale_and_ema():
    ref = reference(np.random.default_rng(4))
    act = started("task_residual", ref)
    t = act(np.ones((N, 18)), ref)
    # u_f = 0.8, delta = 0.02 m * 0.8 * 0.05 s
    np.testing.assert_allclose(t.wrist_pos - ref.wrist_pos, 0.02 * 0.8 * 0.05, atol=1e-12)


def test_absolute_hand_spans_the_joint_range():
    ref = reference(np.random.default_rng(5))
    for name, dim in (("joint_absolute", 23), ("object_centric", 22)):
        act = started(name, ref)
        assert np.allclose(act(-np.ones((N, dim)), ref).hand_q, HAND.q_min)
        assert np.allclose(act(np.ones((N, dim)), ref).hand_q, HAND.q_max)
        assert np.allclose(act(np.zeros((N, dim)), ref).hand_q, 0.5 * (HAND.q_min + HAND.q_max))


def test_joint_targets_respect_joint_limits():
    rng = np.random.default_rng(6)
    ref = reference(rng)
    for name in ("joint_absolute", "joint_residual"):
        act = started(name, ref, joint_scale=20.0, joint_residual_limit=3.0)
        for _ in range(50):
            t = act(rng.choice([-1.0, 1.0], size=(N, 23)), ref)
            assert np.all(t.arm_q >= ARM.q_min - 1e-12) and np.all(t.arm_q <= ARM.q_max + 1e-12)
            assert np.all(t.hand_q >= HAND.q_min - 1e-12) and np.all(t.hand_q <= HAND.q_max + 1e-12)


def test_task_absolute_clips_to_the_workspace():
    ref = reference(np.random.default_rng(7))
    act = started("task_absolute", ref)
    for _ in range(100):
        t = act(np.ones((N, 18)), ref)
    np.testing.assert_allclose(t.wrist_pos, np.broadcast_to(ActionConfig().workspace_high, (N, 3)))
    np.testing.assert_allclose(t.tips_wrist, ActionConfig().fingertip_box)


@pytest.mark.parametrize("name", ACTION_REPRESENTATIONS)
def test_nonfinite_and_out_of_range_actions(name):
    ref = reference(np.random.default_rng(8))
    a, b = started(name, ref), started(name, ref)
    u = np.full((N, ACTION_DIMS[name]), np.nan)
    ta = a(u, ref)
    tb = b(np.zeros_like(u), ref)
    for x, y in zip(ta, tb):
        if x is not None:
            np.testing.assert_allclose(x, y, atol=1e-12)
    c, d = started(name, ref), started(name, ref)
    for x, y in zip(c(np.full_like(u, 7.0), ref), d(np.ones_like(u), ref)):  # clipped to [-1, 1]
        if x is not None:
            np.testing.assert_allclose(x, y, atol=1e-12)


def test_reset_clears_only_the_selected_instances():
    ref = reference(np.random.default_rng(9))
    act = started("task_residual", ref)
    act(np.ones((N, 18)), ref)
    act.reset([1, 3], ref, ref.arm_q, ref.hand_q)
    assert np.all(act.integrator.delta[[1, 3]] == 0) and np.all(act.integrator.delta[[0, 2, 4]] != 0)


def test_unknown_representation():
    cfg = ActionConfig()
    object.__setattr__(cfg, "representation", "telekinesis")
    with pytest.raises(ValueError, match="representation"):
        make_action(cfg, N, (ARM.q_min, ARM.q_max), (HAND.q_min, HAND.q_max))
