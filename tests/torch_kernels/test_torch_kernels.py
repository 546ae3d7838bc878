"""Torch kernels (dsr.torch_kernels): parity with the C++ kernels (dsr.kernels) on random batches in float64 on
CPU, property tests, float32, the meta device (which has no values, so any host round trip would raise), and
bad-shape errors naming the argument."""
import dataclasses

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from dsr import kernels
from dsr import torch_kernels as tk
from dsr.kernels.residual import ResidualParams
from dsr.reference.hand import HandReference
from dsr.reference.rotation import quat_to_matrix as np_quat_to_matrix

TOL = 1e-9
N = 400


def T(x) -> torch.Tensor:
    """A tensor from NumPy-style input, keeping NumPy's dtype (float64 for Python floats)."""
    return x if isinstance(x, torch.Tensor) else torch.as_tensor(np.asarray(x))


def np_(x: torch.Tensor) -> np.ndarray:
    return x.detach().cpu().numpy()


def assert_close(got: torch.Tensor, want, atol=TOL):
    np.testing.assert_allclose(np_(got), np.asarray(want), atol=atol, rtol=0)


def random_rotations(rng, n):
    return np_quat_to_matrix(rng.normal(size=(n, 4)))


def near_pi_rotations(rng, n):
    axis = rng.normal(size=(n, 3))
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    angle = np.pi - 10.0 ** rng.uniform(-12, -0.5, size=(n, 1))
    angle[: n // 10] = np.pi
    return kernels.axis_angle_to_matrix(axis * angle)


# ---- rotation ---------------------------------------------------------------------------------------------------


def test_rotation_parity(rng):
    R = np.concatenate([random_rotations(rng, N), near_pi_rotations(rng, N), np.eye(3)[None]])
    rv = rng.normal(size=(N, 3)) * rng.choice([1e-9, 1e-5, 1e-3, 1.0, 3.0], size=(N, 1))
    x6 = rng.normal(size=(N, 6))
    q0, q1 = rng.normal(size=(N, 4)), rng.normal(size=(N, 4))
    q1[:20] = q0[:20] * (1.0 + 1e-14)  # the nearly-parallel branch
    q1[20:40] = -q0[20:40]  # the sign flip
    t = rng.uniform(-0.2, 1.2, size=N)
    assert_close(tk.quat_to_matrix(T(q0)), kernels.quat_to_matrix(q0))
    assert_close(tk.matrix_to_quat(T(R)), kernels.matrix_to_quat(R))
    assert_close(tk.axis_angle_to_matrix(T(rv)), kernels.axis_angle_to_matrix(rv))
    assert_close(tk.matrix_to_axis_angle(T(R)), kernels.matrix_to_axis_angle(R))
    assert_close(tk.rot6d_to_matrix(T(x6)), kernels.rot6d_to_matrix(x6))
    assert_close(tk.matrix_to_rot6d(T(R)), kernels.matrix_to_rot6d(R))
    assert_close(tk.quat_slerp(T(q0), T(q1), T(t)), kernels.quat_slerp(q0, q1, t))
    assert_close(tk.quat_slerp(T(q0), T(q1), 0.3), kernels.quat_slerp(q0, q1, 0.3))
    R1 = random_rotations(rng, len(R))
    assert_close(tk.geodesic_angle(T(R), T(R1)), kernels.geodesic_angle(R, R1))


def test_rotation_accepts_leading_dimensions(rng):
    q = rng.normal(size=(5, 7, 4))
    R = tk.quat_to_matrix(T(q))
    assert R.shape == (5, 7, 3, 3)
    assert_close(R.reshape(-1, 3, 3), kernels.quat_to_matrix(q.reshape(-1, 4)))
    assert_close(tk.matrix_to_quat(R).reshape(-1, 4), kernels.matrix_to_quat(np_(R).reshape(-1, 3, 3)))


unit_quats = arrays(np.float64, (4,), elements=st.floats(-1.0, 1.0)).filter(lambda q: np.linalg.norm(q) > 1e-3)
rotvecs = arrays(np.float64, (3,), elements=st.floats(-3.1, 3.1))


@settings(max_examples=200, deadline=None)
@given(q=unit_quats, v=rotvecs)
def test_rotation_round_trips(q, v):
    R = tk.quat_to_matrix(T(q)[None])
    np.testing.assert_allclose(np_(R[0].T @ R[0]), np.eye(3), atol=1e-12)
    q_back = tk.matrix_to_quat(R)[0]
    assert q_back[0] >= 0.0 and abs(float(torch.linalg.norm(q_back)) - 1.0) < 1e-12
    q_unit = q / np.linalg.norm(q)
    assert min(np.abs(np_(q_back) - q_unit).max(), np.abs(np_(q_back) + q_unit).max()) < 1e-9
    assert_close(tk.rot6d_to_matrix(tk.matrix_to_rot6d(R)), np_(R), atol=1e-12)
    v_back = tk.matrix_to_axis_angle(tk.axis_angle_to_matrix(T(v)[None]))[0]
    assert float(torch.linalg.norm(v_back)) <= np.pi + 1e-12
    if np.linalg.norm(v) < np.pi - 1e-6:
        assert_close(v_back, v, atol=1e-8)
    assert float(tk.geodesic_angle(R, R)[0]) < 1e-7


# ---- residual ---------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("composition", ["world", "local"])
@pytest.mark.parametrize("action_clip", [1.0, 0.0])
def test_residual_parity_over_steps_and_resets(rng, composition, action_clip):
    params = ResidualParams(action_clip=action_clip, rotation_composition=composition)
    cpp = kernels.ResidualIntegrator(N, params)
    tor = tk.TorchResidualIntegrator(N, params)
    drift = 3.0 * rng.choice([-1.0, 1.0], size=(N, 18))  # drives components into their bounds
    for step in range(40):
        u = rng.normal(size=(N, 18)) * 2.0 + drift
        u[rng.uniform(size=(N, 18)) < 0.01] = np.nan
        u[rng.uniform(size=(N, 18)) < 0.005] = np.inf
        d_c, flags_c = cpp.step(u)
        d_t, flags_t = tor.step(T(u))
        assert_close(d_t, d_c)
        assert_close(tor.u_filtered, cpp.u_filtered)
        np.testing.assert_array_equal(np_(flags_t), flags_c)
        if step % 10 == 5:  # reset a subset, alternately by indices and by mask
            ids = rng.choice(N, size=N // 5, replace=False)
            sel = ids if step % 20 == 5 else np.isin(np.arange(N), ids)
            cpp.reset(sel)
            tor.reset(T(sel))
            assert_close(tor.delta, cpp.delta, atol=0.0)
    assert np.any(d_c == np.asarray(params.upper)) and np.any(d_c == np.asarray(params.lower))
    pos, quat, tips = rng.normal(size=(N, 3)), rng.normal(size=(N, 4)), rng.normal(size=(N, 12)) * 0.1
    for got, want in zip(tor.apply(T(pos), T(quat), T(tips)), cpp.apply(pos, quat, tips)):
        assert_close(got, want)
    delta = rng.uniform(-1, 1, size=(N, 18)) * np.asarray(params.upper)
    for got, want in zip(tk.residual_apply(T(pos), T(quat), T(tips), T(delta), params),
                         cpp.apply(pos, quat, tips, delta)):
        assert_close(got, want)


extreme = st.one_of(st.floats(allow_nan=True, allow_infinity=True),
                    st.sampled_from([np.nan, np.inf, -np.inf, 1e308, -1e308]))


@settings(max_examples=100, deadline=None)
@given(us=st.lists(arrays(np.float64, (3, 18), elements=extreme), min_size=1, max_size=4),
       action_clip=st.sampled_from([1.0, 0.0, 1e300]), alpha=st.floats(1e-3, 1.0))
def test_residual_state_stays_finite_and_bounded(us, action_clip, alpha):
    params = ResidualParams(alpha=alpha, action_clip=action_clip)
    integ = tk.TorchResidualIntegrator(3, params)
    lower, upper = T(params.lower), T(params.upper)
    for u in us:
        delta, flags = integ.step(T(u))
        assert torch.all(torch.isfinite(integ.u_filtered)) and torch.all(torch.isfinite(delta))
        assert torch.all(delta >= lower) and torch.all(delta <= upper)
        np.testing.assert_array_equal(np_(flags), ~np.isfinite(u).all(axis=1))


# ---- quintic ----------------------------------------------------------------------------------------------------


def test_quintic_functions_parity(rng):
    p0, v0, p1 = rng.normal(size=(N, 15)), rng.normal(size=(N, 15)), rng.normal(size=(N, 15))
    for got, want in zip(tk.quintic_positions(T(p0), T(v0), T(p1), 0.05, 6),
                         kernels.quintic_positions(p0, v0, p1, 0.05, 6)):
        assert_close(got, want)
    q0, q1, w0 = rng.normal(size=(N, 4)), rng.normal(size=(N, 4)), rng.normal(size=(N, 3))
    q1[:20] = q0[:20]  # zero relative rotation (the small-angle branches)
    q1[20:40] = kernels.matrix_to_quat(np_quat_to_matrix(q0[20:40]) @ near_pi_rotations(rng, 20))  # near pi
    for got, want in zip(tk.quintic_rotations(T(q0), T(w0), T(q1), 0.04, 7),
                         kernels.quintic_rotations(q0, w0, q1, 0.04, 7)):
        assert_close(got, want)


def test_quintic_interpolator_parity_with_subset_resets(rng):
    cpp = kernels.QuinticInterpolator(N, position_dim=15)
    tor = tk.TorchQuinticInterpolator(N, position_dim=15)
    pos0, quat0 = rng.normal(size=(N, 15)), rng.normal(size=(N, 4))
    cpp.reset(positions=pos0, quat_wxyz=quat0)
    tor.reset(positions=T(pos0), quat_wxyz=T(quat0))
    targets, quats = pos0.copy(), quat0.copy()
    for step in range(12):
        targets = targets + 0.05 * rng.normal(size=targets.shape)
        quats = kernels.matrix_to_quat(np_quat_to_matrix(quats) @ kernels.axis_angle_to_matrix(0.2 * rng.normal(size=(N, 3))))
        got, want = tor.step(T(targets), T(quats)), cpp.step(targets, quats)
        for g, w in zip(got.positions + got.rotations, want.positions + want.rotations):
            assert_close(g, w)
        for name in ("positions", "quat_wxyz", "v0", "w0"):
            assert_close(getattr(tor, name), getattr(cpp, name))
        if step % 4 == 1:
            ids = rng.choice(N, size=N // 4, replace=False)
            new_pos, new_quat = rng.normal(size=(ids.size, 15)), rng.normal(size=(ids.size, 4))
            mask = np.isin(np.arange(N), ids)
            cpp.reset(ids, new_pos, new_quat)
            if step % 8 == 1:
                tor.reset(T(ids), T(new_pos), T(new_quat))
            else:  # a mask with one row per selected env, in env order
                order = np.argsort(ids)
                tor.reset(T(mask), T(new_pos[order]), T(new_quat[order]))
            targets[ids], quats[ids] = new_pos, new_quat
    full = rng.normal(size=(N, 15))
    mask = rng.uniform(size=N) < 0.5
    cpp.reset(mask, full[mask])
    tor.reset(T(mask), T(full))  # a mask with full (N, D) values: the masked rows are taken
    assert_close(tor.positions, cpp.positions, atol=0.0)
    assert_close(tor.v0, cpp.v0, atol=0.0)


@settings(max_examples=50, deadline=None)
@given(p0=arrays(np.float64, (2, 3), elements=st.floats(-2, 2)), p1=arrays(np.float64, (2, 3), elements=st.floats(-2, 2)),
       v0=arrays(np.float64, (2, 3), elements=st.floats(-5, 5)), substeps=st.integers(1, 12))
def test_quintic_positions_end_at_the_target_with_the_secant_velocity(p0, p1, v0, substeps):
    res = tk.quintic_positions(T(p0), T(v0), T(p1), 0.05, substeps)
    assert_close(res.pos[:, -1], p1, atol=1e-12)
    assert_close(res.vel[:, -1], (p1 - p0) / 0.05, atol=1e-9)
    assert_close(res.acc[:, -1], np.zeros_like(p1), atol=1e-7)


# ---- arm --------------------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def arms():
    T_base = (np.array([0.3, -0.2, 0.75]), np.array([0.9, 0.1, -0.2, 0.35]))
    cpp = kernels.ArmKinematics.wrist(T_base_to_world=T_base)
    return cpp, tk.TorchArmKinematics.from_kinematics(cpp)


def test_arm_fk_and_jacobian_parity(arms, rng):
    cpp, tor = arms
    q = rng.uniform(-4.0, 4.0, size=(N, 7))
    for frame in ("tool", "flange"):
        for got, want in zip(tor.fk(T(q), frame), cpp.fk(q, frame)):
            assert_close(got, want)
    assert_close(tor.jacobian(T(q)), cpp.jacobian(q))


@pytest.mark.parametrize("early_exit", [True, False])
def test_arm_ik_parity(arms, rng, early_exit):
    cpp, tor = arms
    q_true = rng.uniform(cpp.q_min, cpp.q_max, size=(N, 7))
    pos, quat = cpp.fk(q_true)
    q_init = np.clip(q_true + rng.uniform(-0.3, 0.3, size=(N, 7)), cpp.q_min, cpp.q_max)
    pos[:60] += rng.normal(size=(60, 3))  # unreachable: the cap is hit with joints on their limits
    q_init[60:100] = np.where(rng.uniform(size=(40, 7)) < 0.5, cpp.q_min, cpp.q_max)  # start on the limits
    want = cpp.ik(pos, quat, q_init, max_iterations=30)
    got = tor.ik(T(pos), T(quat), T(q_init), max_iterations=30, early_exit=early_exit)
    assert want.converged[:60].sum() < 60 and want.converged[100:].mean() > 0.99
    assert_close(got.q, want.q)
    assert_close(got.pos_err, want.pos_err)
    assert_close(got.rot_err, want.rot_err)
    np.testing.assert_array_equal(np_(got.iterations), want.iterations)
    np.testing.assert_array_equal(np_(got.converged), want.converged.astype(bool))
    assert got.iterations.dtype == torch.int32 and got.converged.dtype == torch.bool


@settings(max_examples=30, deadline=None)
@given(fraction=arrays(np.float64, (2, 7), elements=st.floats(-0.5, 1.5)),
       target=arrays(np.float64, (2, 3), elements=st.floats(-1.5, 1.5)), max_iterations=st.integers(0, 8))
def test_arm_ik_output_within_limits_and_errors_match_fk(arms, fraction, target, max_iterations):
    _, tor = arms
    q_init = tor.q_min + T(fraction) * (tor.q_max - tor.q_min)
    quat = T([[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0]])
    res = tor.ik(T(target), quat, q_init, max_iterations=max_iterations)
    assert torch.all(res.q >= tor.q_min) and torch.all(res.q <= tor.q_max)
    assert torch.all(res.iterations <= max_iterations)
    pos, _ = tor.fk(res.q)
    assert_close(res.pos_err, np_(torch.linalg.norm(T(target) - pos, dim=1)), atol=1e-12)


# ---- hand -------------------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def hands():
    return kernels.HandKinematics.from_description(), tk.TorchHandKinematics(), HandReference()


def test_hand_fk_and_ik_parity(hands, rng):
    cpp, tor, ref = hands
    assert tor.thumb_polar_angle == pytest.approx(cpp.thumb_polar_angle, abs=1e-15)
    q = rng.uniform(cpp.q_min - 0.3, cpp.q_max + 0.3, size=(N, 16))
    assert_close(tor.fk(T(q)), cpp.fk(q))
    tips = cpp.fk(rng.uniform(cpp.q_min, cpp.q_max, size=(N, 16))) + rng.normal(scale=0.01, size=(N, 4, 3))
    centre = cpp.fk(0.5 * (cpp.q_min + cpp.q_max))
    tips[:50] = centre + rng.normal(scale=0.1, size=(50, 4, 3))  # mostly unreachable
    tips[50:60] = 0.0  # the wrist origin
    rule = ref.sample_rule_joints(rng, 100)
    rule[:, [3, 6, 7]] = rng.choice([0.0, 1e-9, 1e-7], size=(100, 1))  # straight and near-fold chains
    tips[60:160] = cpp.fk(rule)
    q_c, err_c = cpp.ik(tips)
    q_t, err_t = tor.ik(T(tips))
    assert_close(q_t, q_c)
    assert_close(err_t, err_c)


def test_hand_ik_near_fold_parity(hands):
    """Rows with the previous joint on a limit and an almost straight distal chain (the angular-equation branch)."""
    cpp, tor, ref = hands
    for others in (1.0, 0.0):
        units = np.full((16, 16), others)
        units[:, :4] = 1.0
        for j in (1e-8, 1e-7, 0.0):
            units[np.arange(16), np.arange(16)] = j
            q, valid = ref.rule_joints_from_unit(units)
            tips = cpp.fk(q[valid])
            q_c, err_c = cpp.ik(tips)
            q_t, err_t = tor.ik(T(tips))
            # At the fold the tip fixes the flexion only to ~1e-16 / q2 (~1e-9 rad here): the joints agree to the
            # task's 1e-6, the tips they reach to 1e-9.
            assert_close(q_t, q_c, atol=1e-6)
            assert_close(tor.fk(q_t), cpp.fk(q_c))
            assert float(err_t.max()) <= TOL


@settings(max_examples=60, deadline=None)
@given(unit=arrays(np.float64, (16,), elements=st.floats(0.0, 1.0)))
def test_hand_ik_reaches_rule_configurations(hands, unit):
    cpp, tor, ref = hands
    q, valid = ref.rule_joints_from_unit(unit[None])
    if not valid[0]:
        return
    tips = tor.fk(T(q))
    q_back, err = tor.ik(tips)
    assert torch.all(q_back >= tor.q_min) and torch.all(q_back <= tor.q_max)
    assert float(err.max()) <= TOL
    assert_close(tor.fk(q_back), np_(tips), atol=TOL)


# ---- reward -----------------------------------------------------------------------------------------------------


def reward_inputs(rng, n, kh=5, ka=7, nj=23):
    def near(x, scale):
        return x + rng.normal(scale=scale, size=x.shape)

    obj, wrist = rng.normal(size=(n, 3)), rng.normal(size=(n, 3))
    tips = rng.normal(size=(n, 4, 3))
    q_obj, q_wrist = rng.normal(size=(n, 4)), rng.normal(size=(n, 4))
    return dict(
        object_pos=obj, object_quat_wxyz=q_obj, ref_object_pos=near(obj, 0.03), ref_object_quat_wxyz=near(q_obj, 0.2),
        fingertip_pos=tips, ref_fingertip_pos=near(tips, 0.02), wrist_pos=wrist, wrist_quat_wxyz=q_wrist,
        ref_wrist_pos=near(wrist, 0.02), ref_wrist_quat_wxyz=near(q_wrist, 0.3), palm_pos=near(obj, 0.15),
        object_center=obj, object_radius=rng.uniform(0.02, 0.1, size=n),
        contact=(rng.uniform(size=(n, 11)) < 0.3) * 1.0, hand_contact_forces=rng.normal(size=(n, kh, 3)),
        arm_contact_forces=rng.normal(size=(n, ka, 3)), joint_vel=rng.normal(size=(n, nj)))


@pytest.mark.parametrize("widths", [(5, 7, 23), (0, 0, 0)])
def test_reward_parity_with_latch_over_steps(rng, widths):
    params = kernels.RewardParams(w_obj=3.0, a_p_obj=25.0, delta=0.05)
    cpp, tor = kernels.TeacherReward(params), tk.TorchTeacherReward(params)
    latch_c = np.zeros(N, dtype=np.uint8)
    latch_t = torch.zeros(N, dtype=torch.bool)
    for step in range(5):
        x = reward_inputs(rng, N, *widths)
        x["contact"][:, 0] = 0.5  # the threshold itself is inactive
        total_c, terms_c, _ = cpp.compute(**x, latch=latch_c)
        total_t, terms_t, latch_out = tor.compute(**{k: T(v) for k, v in x.items()}, latch=latch_t)
        assert latch_out is latch_t
        assert_close(total_t, total_c)
        assert_close(terms_t, terms_c)
        np.testing.assert_array_equal(np_(latch_t), latch_c.astype(bool))
        if step == 2:
            latch_c[: N // 2] = 0
            latch_t[: N // 2] = False
    assert 0 < latch_c.sum() < N
    total_u, _, latch_u8 = tor.compute(**{k: T(v) for k, v in x.items()}, latch=torch.zeros(N, dtype=torch.uint8))
    assert latch_u8.dtype == torch.uint8
    _, _, fresh = cpp.compute(**x)
    np.testing.assert_array_equal(np_(latch_u8), fresh)


# ---- float32, meta device, devices ------------------------------------------------------------------------------


def step_calls(rng, n=32):
    """Every kernel once, as (name, fn(dtype, device) -> tuple of tensors)."""
    arm = tk.TorchArmKinematics.wrist()
    hand = tk.TorchHandKinematics()
    q_arm = rng.uniform(arm.q_min.numpy(), arm.q_max.numpy(), size=(n, 7))
    pos, quat = (np_(x) for x in arm.fk(T(q_arm)))
    q_init = np.clip(q_arm + 0.1, arm.q_min.numpy(), arm.q_max.numpy())
    tips = np_(hand.fk(T(rng.uniform(hand.q_min.numpy(), hand.q_max.numpy(), size=(n, 16)))))
    R = random_rotations(rng, n)
    u = rng.normal(size=(n, 18))
    rw = reward_inputs(rng, n)
    p0, q0 = rng.normal(size=(n, 15)), rng.normal(size=(n, 4))
    q_hand = rng.uniform(size=(n, 16))

    def t(x, dtype, device):
        return torch.as_tensor(x, dtype=dtype, device=device)

    def residual(dt, dev):
        integ = tk.TorchResidualIntegrator(n, device=dev, dtype=dt)
        d, flags = integ.step(t(u, dt, dev))
        integ.reset(torch.arange(3, device=dev))
        return (d,) + tuple(integ.apply(t(pos, dt, dev), t(quat, dt, dev), t(tips.reshape(n, 12), dt, dev)))

    def quintic(dt, dev):
        interp = tk.TorchQuinticInterpolator(n, device=dev, dtype=dt)
        interp.reset(torch.zeros(n, dtype=torch.bool, device=dev), t(p0, dt, dev), t(q0, dt, dev))
        s = interp.step(t(p0, dt, dev), t(q0, dt, dev))
        return tuple(s.positions) + tuple(s.rotations)

    return [
        ("rotation", lambda dt, dev: (tk.matrix_to_quat(t(R, dt, dev)), tk.matrix_to_axis_angle(t(R, dt, dev)),
                                      tk.rot6d_to_matrix(t(R[:, :, :2].transpose(0, 2, 1).reshape(n, 6), dt, dev)),
                                      tk.quat_slerp(t(q0, dt, dev), t(quat, dt, dev), 0.3),
                                      tk.geodesic_angle(t(R, dt, dev), t(R, dt, dev)))),
        ("residual", residual),
        ("quintic", quintic),
        ("arm_fk", lambda dt, dev: tuple(arm.fk(t(q_arm, dt, dev))) + (arm.jacobian(t(q_arm, dt, dev)),)),
        ("arm_ik", lambda dt, dev: tuple(arm.ik(t(pos, dt, dev), t(quat, dt, dev), t(q_init, dt, dev),
                                                early_exit=False, max_iterations=10))[:3]),
        ("hand", lambda dt, dev: (hand.fk(t(q_hand, dt, dev)),) + tuple(hand.ik(t(tips, dt, dev)))),
        ("reward", lambda dt, dev: tk.TorchTeacherReward().compute(**{k: t(v, dt, dev) for k, v in rw.items()},
                                                                   latch=torch.zeros(n, dtype=torch.bool, device=dev))[:2]),
    ]


def test_float32_runs_and_stays_close_to_float64():
    rng = np.random.default_rng(3)
    for name, fn in step_calls(rng):
        out64 = fn(torch.float64, "cpu")
        out32 = fn(torch.float32, "cpu")
        for a, b in zip(out32, out64):
            assert a.dtype == torch.float32, name
            assert torch.all(torch.isfinite(a)), name
            # float32 rounding, amplified at most mildly (IK iterates, reward exponentials with weights 20)
            np.testing.assert_allclose(np_(a), np_(b), atol=2e-3, rtol=1e-3, err_msg=name)


def test_no_host_round_trip_on_the_meta_device():
    """Meta tensors carry shapes but no values: any read-back to the host (.item(), bool(), .cpu()) raises."""
    rng = np.random.default_rng(4)
    for name, fn in step_calls(rng):
        for a in fn(torch.float64, "meta"):
            assert a.device.type == "meta", name


@pytest.mark.skipif(not torch.cuda.is_available(), reason="no CUDA device")
def test_cuda_matches_cpu():
    rng = np.random.default_rng(5)
    for name, fn in step_calls(rng):
        for a, b in zip(fn(torch.float64, "cuda"), fn(torch.float64, "cpu")):
            assert a.device.type == "cuda", name
            np.testing.assert_allclose(np_(a), np_(b), atol=TOL, rtol=0, err_msg=name)


# ---- bad input --------------------------------------------------------------------------------------------------


def bad_calls():
    arm = tk.TorchArmKinematics.from_description()
    hand = tk.TorchHandKinematics()
    def z(*shape, dtype=torch.float64):
        return torch.zeros(*shape, dtype=dtype)

    integ = tk.TorchResidualIntegrator(4)
    interp = tk.TorchQuinticInterpolator(4, position_dim=3)
    rw = {k: T(v) for k, v in reward_inputs(np.random.default_rng(0), 4).items()}
    return [
        ("quat_wxyz", lambda: tk.quat_to_matrix(z(4, 3))),
        ("R", lambda: tk.matrix_to_quat(z(4, 3, 4))),
        ("rotvec", lambda: tk.axis_angle_to_matrix(z(4, 4))),
        ("rot6d", lambda: tk.rot6d_to_matrix(z(4, 5))),
        ("R1", lambda: tk.geodesic_angle(z(4, 3, 3), z(4, 3, 4))),
        ("q1_wxyz", lambda: tk.quat_slerp(z(4, 4), z(3, 4), 0.5)),
        ("t", lambda: tk.quat_slerp(z(4, 4), z(4, 4), z(3))),
        ("quat_wxyz", lambda: tk.quat_to_matrix(z(4, 4, dtype=torch.int64))),
        ("u", lambda: integ.step(z(4, 17))),
        ("u", lambda: integ.step(z(5, 18))),
        ("delta", lambda: tk.residual_step(z(4, 18), z(4, 18), z(4, 18, dtype=torch.float32))),
        ("fingertips_ref", lambda: integ.apply(z(4, 3), z(4, 4), z(4, 11))),
        ("env_ids", lambda: integ.reset(torch.tensor([0, 4]))),
        ("env_ids", lambda: integ.reset(torch.ones(3, dtype=torch.bool))),
        ("v0", lambda: tk.quintic_positions(z(4, 3), z(4, 2), z(4, 3))),
        ("substeps", lambda: tk.quintic_positions(z(4, 3), z(4, 3), z(4, 3), substeps=0)),
        ("duration", lambda: tk.quintic_rotations(z(4, 4), z(4, 3), z(4, 4), duration=-1.0)),
        ("w0", lambda: tk.quintic_rotations(z(4, 4), z(4, 2), z(4, 4))),
        ("positions", lambda: interp.step(z(4, 4), z(4, 4))),
        ("positions", lambda: interp.reset(torch.tensor([1, 2]), positions=z(3, 3))),
        ("q", lambda: arm.fk(z(4, 6))),
        ("q", lambda: arm.jacobian(z(7))),
        ("frame", lambda: arm.fk(z(4, 7), frame="elbow")),
        ("target_quat", lambda: arm.ik(z(4, 3), z(4, 3), z(4, 7))),
        ("q_init", lambda: arm.ik(z(4, 3), z(4, 4), z(3, 7))),
        ("q", lambda: hand.fk(z(4, 15))),
        ("tips_wrist", lambda: hand.ik(z(4, 12))),
        ("contact", lambda: tk.TorchTeacherReward().compute(**{**rw, "contact": z(4, 10)})),
        ("object_radius", lambda: tk.TorchTeacherReward().compute(**{**rw, "object_radius": z(4, 1)})),
        ("latch", lambda: tk.TorchTeacherReward().compute(**rw, latch=z(4))),
        ("ref_wrist_pos", lambda: tk.TorchTeacherReward().compute(**{**rw, "ref_wrist_pos": z(5, 3)})),
    ]


@pytest.mark.parametrize("index", range(len(bad_calls())))
def test_bad_input_raises_value_error_naming_the_argument(index):
    name, call = bad_calls()[index]
    with pytest.raises(ValueError, match=rf"^{name}\b"):
        call()


def test_residual_params_are_validated():
    with pytest.raises(ValueError, match="alpha"):
        tk.TorchResidualIntegrator(2, dataclasses.replace(ResidualParams(), alpha=0.0))
