"""Residual integration: parity with the NumPy reference, bounds under arbitrary input, reset, apply identities,
bad-input errors."""
import dataclasses

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from dsr import _core, kernels
from dsr.kernels.residual import ResidualIntegrator, ResidualParams
from dsr.reference import residual as ref
from dsr.reference import rotation as rot_ref

N = 500
COMPOSITIONS = ["world", "local"]


def _lower_upper(p: ResidualParams):
    return np.asarray(p.lower), np.asarray(p.upper)


def test_defaults_are_the_papers():
    p = ResidualParams()
    assert p.alpha == 0.8 and p.dt == 0.05 and p.action_clip == 1.0 and p.rotation_composition == "world"
    np.testing.assert_allclose(p.scale[:3], 0.02)
    np.testing.assert_allclose(p.scale[3:6], np.deg2rad(5.0))
    np.testing.assert_allclose(p.scale[6:], 0.03)
    np.testing.assert_allclose(p.upper[:3], 0.10)
    np.testing.assert_allclose(p.lower[3:6], -np.deg2rad(40.0))
    np.testing.assert_allclose(p.upper[6:], 0.05)
    core = p.to_core()
    np.testing.assert_array_equal(core.scale, _core.ResidualParams().scale)  # C++ defaults agree
    np.testing.assert_array_equal(core.lower, _core.ResidualParams().lower)


@pytest.mark.parametrize("composition", COMPOSITIONS)
@pytest.mark.parametrize("action_clip", [1.0, 0.0])
def test_step_parity_over_many_steps(rng, composition, action_clip):
    params = ResidualParams(action_clip=action_clip, rotation_composition=composition)
    integ = ResidualIntegrator(N, params)
    f_ref, d_ref = np.zeros((N, 18)), np.zeros((N, 18))
    drift = 3.0 * rng.choice([-1.0, 1.0], size=(N, 18))  # drives most components into their bounds
    for _ in range(120):
        u = rng.normal(size=(N, 18)) * 2.0 + drift
        u[rng.uniform(size=(N, 18)) < 0.01] = np.nan
        delta, flags = integ.step(u)
        f_ref, d_ref, flags_ref = ref.step(u, f_ref, d_ref, params)
        np.testing.assert_allclose(delta, d_ref, atol=1e-9, rtol=0)
        np.testing.assert_allclose(integ.u_filtered, f_ref, atol=1e-9, rtol=0)
        np.testing.assert_array_equal(flags, flags_ref.astype(bool))
    assert np.any(delta == np.asarray(params.upper)) or np.any(delta == np.asarray(params.lower))  # clipping hit


@pytest.mark.parametrize("composition", COMPOSITIONS)
def test_apply_parity(rng, composition):
    params = ResidualParams(rotation_composition=composition)
    integ = ResidualIntegrator(N, params)
    pos, quat, tips = rng.normal(size=(N, 3)), rng.normal(size=(N, 4)), rng.normal(size=(N, 12)) * 0.1
    delta = rng.uniform(-1, 1, size=(N, 18)) * np.asarray(params.upper)
    got = integ.apply(pos, quat, tips, delta)
    want = ref.apply(pos, quat, tips, delta, params)
    for g, w in zip(got, want):
        np.testing.assert_allclose(g, w, atol=1e-9, rtol=0)


extreme = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([np.nan, np.inf, -np.inf, 1e308, -1e308, np.finfo(float).max, -np.finfo(float).max]),
)


@settings(max_examples=150, deadline=None)
@given(
    us=st.lists(arrays(np.float64, (4, 18), elements=extreme), min_size=1, max_size=6),
    action_clip=st.sampled_from([1.0, 0.0, -1.0, 1e300]),
    alpha=st.floats(1e-3, 1.0),
    scale_exp=st.integers(-3, 300),
)
def test_clipping_keeps_residuals_bounded_for_any_input(us, action_clip, alpha, scale_exp):
    params = ResidualParams(alpha=alpha, action_clip=action_clip, scale=(10.0**scale_exp,) * 18)
    integ = ResidualIntegrator(4, params)
    lower, upper = _lower_upper(params)
    for u in us:
        delta, flags = integ.step(u)
        assert np.all(np.isfinite(integ.u_filtered)) and np.all(np.isfinite(delta))
        assert np.all(delta >= lower) and np.all(delta <= upper)
        np.testing.assert_array_equal(flags, ~np.all(np.isfinite(u), axis=1))


@settings(max_examples=100, deadline=None)
@given(u=arrays(np.float64, (6, 18), elements=st.floats(-5, 5)), mask=arrays(np.bool_, (6,)),
       nan_rows=arrays(np.bool_, (6,)))
def test_nan_rows_count_as_zero_and_reset_is_selective(u, mask, nan_rows):
    integ = ResidualIntegrator(6)
    integ.step(u)
    before_f = integ.u_filtered.copy()
    u2 = u.copy()
    u2[nan_rows, 0] = np.nan
    _, flags = integ.step(u2)
    np.testing.assert_array_equal(flags, nan_rows)
    # The NaN component acted as 0: u_f = (1 - alpha) u_f_prev there.
    np.testing.assert_allclose(integ.u_filtered[nan_rows, 0], 0.2 * before_f[nan_rows, 0], atol=1e-15)
    kept_f, kept_d = integ.u_filtered.copy(), integ.delta.copy()
    integ.reset(mask)
    assert np.all(integ.u_filtered[mask] == 0) and np.all(integ.delta[mask] == 0)
    np.testing.assert_array_equal(integ.u_filtered[~mask], kept_f[~mask])
    np.testing.assert_array_equal(integ.delta[~mask], kept_d[~mask])
    integ.reset(np.flatnonzero(~mask))
    assert np.all(integ.u_filtered == 0) and np.all(integ.delta == 0)


def test_apply_composition_identities(rng):
    n = 200
    pos, quat, tips = rng.normal(size=(n, 3)), rng.normal(size=(n, 4)), rng.normal(size=(n, 12))
    delta = rng.uniform(-0.6, 0.6, size=(n, 18))
    world = ResidualIntegrator(n, ResidualParams(rotation_composition="world"))
    local = ResidualIntegrator(n, ResidualParams(rotation_composition="local"))
    R_ref = rot_ref.quat_to_matrix(quat)
    # Zero rotation residual: both rules give the reference orientation; positions and fingertips add.
    d0 = delta.copy()
    d0[:, 3:6] = 0.0
    for integ in (world, local):
        out = integ.apply(pos, quat, tips, d0)
        np.testing.assert_allclose(kernels.quat_to_matrix(out.wrist_quat), R_ref, atol=1e-12)
        np.testing.assert_allclose(out.wrist_pos, pos + d0[:, :3], atol=1e-15)
        np.testing.assert_allclose(out.fingertips, tips + d0[:, 6:], atol=1e-15)
    # LOCAL with dr equals WORLD with the residual conjugated by R_ref: R exp(dr) = exp(R dr) R.
    conj = delta.copy()
    conj[:, 3:6] = np.einsum("nij,nj->ni", R_ref, delta[:, 3:6])
    R_local = kernels.quat_to_matrix(local.apply(pos, quat, tips, delta).wrist_quat)
    R_world_conj = kernels.quat_to_matrix(world.apply(pos, quat, tips, conj).wrist_quat)
    np.testing.assert_allclose(R_local, R_world_conj, atol=1e-12)
    # WORLD is exp(dr) R_ref: the relative rotation R R_ref^T is exp(dr).
    R_world = kernels.quat_to_matrix(world.apply(pos, quat, tips, delta).wrist_quat)
    np.testing.assert_allclose(R_world @ np.swapaxes(R_ref, 1, 2), kernels.axis_angle_to_matrix(delta[:, 3:6]), atol=1e-12)
    # The two rules differ in general (the test would be vacuous otherwise).
    assert np.max(np.abs(R_local - R_world)) > 1e-3


def test_apply_defaults_to_the_state_and_accepts_out(rng):
    integ = ResidualIntegrator(3)
    integ.step(np.ones((3, 18)))
    pos, quat, tips = np.zeros((3, 3)), np.tile([1.0, 0, 0, 0], (3, 1)), np.zeros((3, 12))
    out = kernels.RefinedTarget(np.empty((3, 3)), np.empty((3, 4)), np.empty((3, 12)))
    res = integ.apply(pos, quat, tips, out=out)
    assert res.wrist_pos is out.wrist_pos
    np.testing.assert_array_equal(res.wrist_pos, integ.delta[:, :3])


@pytest.mark.parametrize(
    "make, match",
    [
        (lambda: ResidualParams(alpha=0.0).to_core(), r"ResidualParams.alpha"),
        (lambda: ResidualParams(alpha=1.01).to_core(), r"ResidualParams.alpha"),
        (lambda: ResidualParams(lower=(0.1,) + (-0.1,) * 17).to_core(), r"ResidualParams.lower\[0\]"),
        (lambda: ResidualParams(upper=(0.1,) * 17 + (-0.1,)).to_core(), r"ResidualParams.upper\[17\]"),
        (lambda: ResidualParams(scale=(0.02,) * 5 + (0.0,) + (0.02,) * 12).to_core(), r"ResidualParams.scale\[5\]"),
        (lambda: ResidualParams(scale=(0.02,) * 17).to_core(), r"ResidualParams.scale: expected a sequence of 18"),
        (lambda: ResidualParams(rotation_composition="body").to_core(), r"rotation_composition"),
        (lambda: _core.ResidualIntegrator(_bad_core_params()), r"ResidualParams.dt"),
    ],
)
def test_bad_params_raise_value_error(make, match):
    with pytest.raises(ValueError, match=match):
        make()


def _bad_core_params():
    p = _core.ResidualParams()
    p.dt = 0.0
    return p


def _core_step(**kw):
    n = 4
    args = dict(u=np.zeros((n, 18)), u_filtered=np.zeros((n, 18)), delta=np.zeros((n, 18)),
                nonfinite=np.zeros(n, np.uint8))
    args.update(kw)
    _core.ResidualIntegrator(_core.ResidualParams()).step(**args)


def _core_apply(**kw):
    n = 4
    args = dict(wrist_pos_ref=np.zeros((n, 3)), wrist_quat_ref=np.tile([1.0, 0, 0, 0], (n, 1)),
                fingertips_ref=np.zeros((n, 12)), delta=np.zeros((n, 18)), wrist_pos=np.empty((n, 3)),
                wrist_quat=np.empty((n, 4)), fingertips=np.empty((n, 12)))
    args.update(kw)
    _core.ResidualIntegrator(_core.ResidualParams()).apply(**args)


@pytest.mark.parametrize(
    "call, match",
    [
        (lambda: _core_step(u=np.zeros((4, 17))), r"u: expected shape \(N, 18\)"),
        (lambda: _core_step(u=np.zeros((4, 18), np.float32)), r"u: expected a float64"),
        (lambda: _core_step(u=np.zeros((18, 4)).T), r"u: expected a C-contiguous"),
        (lambda: _core_step(u_filtered=np.full((4, 18), np.nan)), r"u_filtered: contains a non-finite"),
        (lambda: _core_step(delta=np.full((4, 18), np.inf)), r"delta: contains a non-finite"),
        (lambda: _core_step(delta=np.zeros((3, 18))), r"delta: expected shape \(N, 18\) with N = 4"),
        (lambda: _core_step(nonfinite=np.zeros(4, np.int32)), r"nonfinite: expected an array of dtype uint8"),
        (lambda: _core_apply(wrist_quat_ref=np.zeros((4, 4))), r"wrist_quat_ref: zero-norm quaternion at row 0"),
        (lambda: _core_apply(wrist_quat_ref=np.full((4, 4), np.nan)), r"wrist_quat_ref: contains a non-finite"),
        (lambda: _core_apply(fingertips_ref=np.zeros((4, 4, 3))), r"fingertips_ref: expected shape \(N, 12\)"),
        (lambda: _core_apply(wrist_pos=np.empty((5, 3))), r"wrist_pos: expected shape \(N, 3\) with N = 4"),
        (lambda: ResidualIntegrator(4).step(np.zeros((3, 18))), r"u: expected batch size N = 4"),
        (lambda: ResidualIntegrator(4).step(np.array([["a"] * 18] * 4)), r"u: expected a real numeric"),
        (lambda: ResidualIntegrator(4).apply(np.zeros((4, 3)), np.ones((4, 3)), np.zeros((4, 12))), r"wrist_quat_ref: expected shape"),
        (lambda: ResidualIntegrator(4).reset([4]), r"env_ids: id 4 out of range \[0, 4\)"),
        (lambda: ResidualIntegrator(4).reset(np.zeros(3, bool)), r"env_ids: a boolean mask must have shape \(4,\)"),
        (lambda: ResidualIntegrator(4).reset([0.5]), r"env_ids: expected None"),
    ],
)
def test_bad_input_raises_value_error(call, match):
    with pytest.raises(ValueError, match=match):
        call()


def test_state_aliasing_is_rejected():
    buf = np.zeros((4, 18))
    with pytest.raises(ValueError, match="share memory"):
        _core.ResidualIntegrator(_core.ResidualParams()).step(buf, buf, np.zeros((4, 18)), np.zeros(4, np.uint8))


def test_params_dataclass_is_frozen():
    with pytest.raises(dataclasses.FrozenInstanceError):
        ResidualParams().alpha = 0.5
