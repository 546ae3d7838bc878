"""Quintic interpolation: parity with the NumPy reference, boundary conditions, continuity across policy steps,
SO(3) outputs against finite differences of the log map, bad-input errors.

Finite differences are judged by convergence: halving the step must divide the error of a second-order
difference by about 4 (we require < 0.3), which an O(1) mistake in a derivative cannot do.
"""
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from dsr import _core, kernels
from dsr.kernels.quintic import QuinticInterpolator, quintic_positions, quintic_rotations
from dsr.reference import quintic as ref
from dsr.reference import rotation as rot_ref

N = 1000
SECOND_ORDER = 0.3
FD_FLOOR = 1e-8  # roundoff floor of the differences on the grids used here


def _converges(err_coarse, err_fine):
    return err_fine < SECOND_ORDER * err_coarse + FD_FLOOR


def _random_quats(rng, n):
    return rng.normal(size=(n, 4))


def test_parity_positions(rng):
    p0, v0, p1 = rng.normal(size=(3, N, 15))
    for got, want in zip(quintic_positions(p0, v0, p1), ref.positions(p0, v0, p1)):
        np.testing.assert_allclose(got, want, atol=1e-9, rtol=0)
    for got, want in zip(quintic_positions(p0[:, :4], v0[:, :4], p1[:, :4], 0.1, 9), ref.positions(p0[:, :4], v0[:, :4], p1[:, :4], 0.1, 9)):
        np.testing.assert_allclose(got, want, atol=1e-9, rtol=0)


def test_parity_rotations(rng):
    q0, q1 = _random_quats(rng, N), _random_quats(rng, N)
    w0 = rng.normal(size=(N, 3)) * 5.0
    for got, want in zip(quintic_rotations(q0, w0, q1), ref.rotations(q0, w0, q1)):
        np.testing.assert_allclose(got, want, atol=1e-9, rtol=0)
    # Small relative rotations take the small-angle branches of log and J_r.
    q1_near = kernels.matrix_to_quat(kernels.quat_to_matrix(q0) @ kernels.axis_angle_to_matrix(rng.normal(size=(N, 3)) * 1e-6))
    for got, want in zip(quintic_rotations(q0, w0 * 1e-5, q1_near), ref.rotations(q0, w0 * 1e-5, q1_near)):
        np.testing.assert_allclose(got, want, atol=1e-9, rtol=0)


vals = st.floats(-2.0, 2.0)


@settings(max_examples=60, deadline=None)
@given(
    data=st.data(),
    dim=st.integers(1, 15),
    duration=st.floats(0.01, 0.2),
)
def test_position_boundary_conditions(data, dim, duration):
    p0, v0, p1 = (data.draw(arrays(np.float64, (3, dim), elements=vals)) for _ in range(3))
    T = duration
    for S in (1, 6, 13):
        out = quintic_positions(p0, v0, p1, T, S)
        np.testing.assert_allclose(out.pos[:, -1], p1, atol=1e-12, rtol=0)
        np.testing.assert_allclose(out.v1, (p1 - p0) / T, atol=1e-12, rtol=1e-12)
        np.testing.assert_allclose(out.vel[:, -1], out.v1, atol=1e-9, rtol=1e-12)
        np.testing.assert_allclose(out.acc[:, -1], 0.0, atol=1e-6)
    errors = []
    for S in (250, 500):
        h = T / S
        out = quintic_positions(p0, v0, p1, T, S)
        # p(h) = p0 + v0 h + O(h^3) when v(0) = v0 and a(0) = 0: the one-sided difference is second order.
        start = np.abs((out.pos[:, 0] - p0) / h - v0).max()
        # a(h) = O(h) only if a(0) = 0; (v(h) - v0) / h = a(h) / 2 + O(h^2) checks the analytic acc as well.
        start_acc = np.abs((out.vel[:, 0] - v0) / h - 0.5 * out.acc[:, 0]).max()
        interior_vel = np.abs((out.pos[:, 2:] - out.pos[:, :-2]) / (2 * h) - out.vel[:, 1:-1]).max()
        interior_acc = np.abs((out.vel[:, 2:] - out.vel[:, :-2]) / (2 * h) - out.acc[:, 1:-1]).max()
        errors.append((start, start_acc, interior_vel, interior_acc))
    for coarse, fine in zip(*errors):
        assert _converges(coarse, fine), errors


def _rot_fd(R_before, R_after, h2):
    """Body angular velocity from two rotations h2 apart: log(R_before^T R_after) / h2."""
    return kernels.matrix_to_axis_angle(np.swapaxes(R_before, -1, -2) @ R_after) / h2


@settings(max_examples=60, deadline=None)
@given(
    q0=arrays(np.float64, (2, 4), elements=vals).filter(lambda q: np.all(np.linalg.norm(q, axis=1) > 0.1)),
    rel=arrays(np.float64, (2, 3), elements=st.floats(-1.0, 1.0)),
    w0=arrays(np.float64, (2, 3), elements=st.floats(-10.0, 10.0)),
)
def test_rotation_boundary_conditions_and_finite_differences(q0, rel, w0):
    T = 0.05
    R0 = rot_ref.quat_to_matrix(q0)
    q1 = rot_ref.matrix_to_quat(R0 @ rot_ref.axis_angle_to_matrix(rel))
    out = quintic_rotations(q0, w0, q1, T, 6)
    np.testing.assert_allclose(np.linalg.norm(out.quat_wxyz, axis=-1), 1.0, atol=1e-12)
    assert np.all(out.quat_wxyz[..., 0] >= 0.0)
    np.testing.assert_allclose(kernels.quat_to_matrix(out.quat_wxyz[:, -1]), kernels.quat_to_matrix(q1), atol=1e-12)
    np.testing.assert_allclose(out.w1, rel / T, atol=1e-9)  # |rel| < pi: log(R0^T R1) = rel
    np.testing.assert_allclose(out.ang_vel[:, -1], out.w1, atol=1e-9)
    errors = []
    for S in (250, 500):
        h = T / S
        o = quintic_rotations(q0, w0, q1, T, S)
        R = kernels.quat_to_matrix(o.quat_wxyz.reshape(-1, 4)).reshape(2, S, 3, 3)
        R_all = np.concatenate([R0[:, None], R], axis=1)  # sample k = 0 is R0
        start = np.abs(_rot_fd(R0, R[:, 0], h) - w0).max()
        central = np.abs(_rot_fd(R_all[:, :-2].reshape(-1, 3, 3), R_all[:, 2:].reshape(-1, 3, 3), 2 * h).reshape(2, S - 1, 3)
                         - o.ang_vel[:, :-1]).max()
        errors.append((start, central))
    for coarse, fine in zip(*errors):
        assert _converges(coarse, fine), errors


def _run_segments(p_start, q_start, targets_p, targets_q, S, T=0.05):
    """Chains segments through QuinticInterpolator; returns the full sampled trajectory including t = 0."""
    n, dim = p_start.shape
    interp = QuinticInterpolator(n, dim, T, S)
    interp.reset(positions=p_start, quat_wxyz=q_start)
    pos, vel, R, w, knot_v0, knot_w0, ends = [p_start[:, None]], [np.zeros((n, 1, dim))], [kernels.quat_to_matrix(q_start)[:, None]], [np.zeros((n, 1, 3))], [], [], []
    for p1, q1 in zip(targets_p, targets_q):
        knot_v0.append(interp.v0.copy())
        knot_w0.append(interp.w0.copy())
        out = interp.step(p1, q1)
        pos.append(out.positions.pos)
        vel.append(out.positions.vel)
        R.append(kernels.quat_to_matrix(out.rotations.quat_wxyz.reshape(-1, 4)).reshape(n, S, 3, 3))
        w.append(out.rotations.ang_vel)
        ends.append((out.positions.pos[:, -1], out.positions.vel[:, -1], out.positions.acc[:, -1], out.rotations.quat_wxyz[:, -1], out.rotations.ang_vel[:, -1]))
    return (np.concatenate(pos, 1), np.concatenate(vel, 1), np.concatenate(R, 1), np.concatenate(w, 1), knot_v0, knot_w0, ends)


@settings(max_examples=30, deadline=None)
@given(
    steps=st.integers(2, 5),
    seed=st.integers(0, 2**32 - 1),
)
def test_continuity_across_policy_steps(steps, seed):
    rng = np.random.default_rng(seed)
    n, dim, T = 3, 15, 0.05
    p_start = rng.normal(size=(n, dim))
    q_start = rng.normal(size=(n, 4))
    targets_p, targets_q, p, R = [], [], p_start, rot_ref.quat_to_matrix(q_start)
    for _ in range(steps):
        p = p + 0.05 * rng.normal(size=(n, dim))
        R = R @ rot_ref.axis_angle_to_matrix(0.3 * rng.normal(size=(n, 3)))
        targets_p.append(p)
        targets_q.append(rot_ref.matrix_to_quat(R))
    # Nominal grid: knots hit the targets, and each segment starts with the previous end velocity.
    *_, knot_v0, knot_w0, ends = _run_segments(p_start, q_start, targets_p, targets_q, 6)
    for k in range(steps):
        end_p, end_v, end_a, end_q, end_w = ends[k]
        np.testing.assert_allclose(end_p, targets_p[k], atol=1e-12)
        np.testing.assert_allclose(end_a, 0.0, atol=1e-6)
        np.testing.assert_allclose(kernels.quat_to_matrix(end_q), kernels.quat_to_matrix(targets_q[k]), atol=1e-12)
        if k + 1 < steps:
            np.testing.assert_allclose(knot_v0[k + 1], end_v, atol=1e-9)
            np.testing.assert_allclose(knot_w0[k + 1], end_w, atol=1e-9)
    # Fine grids: central differences over the whole chained trajectory, knots included, converge.
    errors = []
    for S in (200, 400):
        h = T / S
        pos, vel, Rs, w, *_ = _run_segments(p_start, q_start, targets_p, targets_q, S)
        e_vel = np.abs((pos[:, 2:] - pos[:, :-2]) / (2 * h) - vel[:, 1:-1]).max()
        fd_w = _rot_fd(Rs[:, :-2].reshape(-1, 3, 3), Rs[:, 2:].reshape(-1, 3, 3), 2 * h).reshape(n, -1, 3)
        e_w = np.abs(fd_w - w[:, 1:-1]).max()
        knots = np.arange(1, steps) * S  # indices of the interior knots in the chained arrays
        e_knot_vel = np.abs((pos[:, knots + 1] - pos[:, knots - 1]) / (2 * h) - vel[:, knots]).max()
        e_knot_w = np.abs(fd_w[:, knots - 1] - w[:, knots]).max()
        errors.append((e_vel, e_w, e_knot_vel, e_knot_w))
    for coarse, fine in zip(*errors):
        assert _converges(coarse, fine), errors


def test_interpolator_matches_functions_and_reset(rng):
    n = 4
    interp = QuinticInterpolator(n, position_dim=3)
    p_start, q_start = rng.normal(size=(n, 3)), rng.normal(size=(n, 4))
    interp.reset(positions=p_start, quat_wxyz=q_start)
    p1, q1 = rng.normal(size=(n, 3)), rng.normal(size=(n, 4))
    out = interp.step(p1, q1)
    want_p = quintic_positions(p_start, np.zeros((n, 3)), p1)
    want_r = quintic_rotations(q_start, np.zeros((n, 3)), q1)
    np.testing.assert_array_equal(out.positions.pos, want_p.pos)
    np.testing.assert_allclose(out.rotations.quat_wxyz, want_r.quat_wxyz, atol=1e-12)  # the start is stored normalized
    np.testing.assert_array_equal(interp.v0, want_p.v1)
    np.testing.assert_allclose(interp.w0, want_r.w1, atol=1e-12)
    mask = np.array([True, False, True, False])
    interp.reset(mask, positions=np.zeros((2, 3)))
    assert np.all(interp.v0[mask] == 0) and np.all(interp.w0[mask] == 0) and np.all(interp.positions[mask] == 0)
    np.testing.assert_array_equal(interp.v0[~mask], want_p.v1[~mask])
    np.testing.assert_array_equal(interp.positions[~mask], p1[~mask])


def _core_pos(**kw):
    n, d, S = 4, 5, 6
    args = dict(p0=np.zeros((n, d)), v0=np.zeros((n, d)), p1=np.zeros((n, d)), duration=0.05, substeps=S,
                pos=np.empty((n, S, d)), vel=np.empty((n, S, d)), v1=np.empty((n, d)))
    args.update(kw)
    _core.quintic_positions(**args)


def _core_rot(**kw):
    n, S = 4, 6
    q = np.tile([1.0, 0, 0, 0], (n, 1))
    args = dict(q0_wxyz=q, w0=np.zeros((n, 3)), q1_wxyz=q.copy(), duration=0.05, substeps=S,
                quat_wxyz=np.empty((n, S, 4)), ang_vel=np.empty((n, S, 3)), w1=np.empty((n, 3)))
    args.update(kw)
    _core.quintic_rotations(**args)


@pytest.mark.parametrize(
    "call, match",
    [
        (lambda: _core_pos(p0=np.zeros(5)), r"p0: expected shape \(N, D\)"),
        (lambda: _core_pos(v0=np.zeros((4, 6))), r"v0: expected shape \(N, 5\)"),
        (lambda: _core_pos(p1=np.zeros((3, 5))), r"p1: expected shape \(N, 5\) with N = 4"),
        (lambda: _core_pos(p0=np.zeros((4, 5), np.float32)), r"p0: expected a float64"),
        (lambda: _core_pos(v0=np.zeros((5, 4)).T), r"v0: expected a C-contiguous"),
        (lambda: _core_pos(p1=np.full((4, 5), np.nan)), r"p1: contains a non-finite"),
        (lambda: _core_pos(pos=np.empty((4, 5, 5))), r"pos: expected shape \(N, 6, 5\)"),
        (lambda: _core_pos(acc=np.empty((4, 6, 4))), r"acc: expected shape \(N, 6, 5\)"),
        (lambda: _core_pos(duration=0.0), r"duration = 0"),
        (lambda: _core_pos(duration=float("nan")), r"duration = nan"),
        (lambda: _core_pos(substeps=0), r"substeps = 0"),
        (lambda: _core_rot(q1_wxyz=np.zeros((4, 4))), r"q1_wxyz: zero-norm quaternion at row 0"),
        (lambda: _core_rot(w0=np.full((4, 3), np.inf)), r"w0: contains a non-finite"),
        (lambda: _core_rot(q0_wxyz=np.ones((4, 3))), r"q0_wxyz: expected shape \(N, 4\)"),
        (lambda: _core_rot(ang_vel=np.empty((4, 5, 3))), r"ang_vel: expected shape \(N, 6, 3\)"),
        (lambda: quintic_positions(np.zeros((2, 3)), np.zeros((3, 3)), np.zeros((2, 3))), r"v0: expected batch size N = 2"),
        (lambda: quintic_positions(np.zeros((2, 3)), np.zeros((2, 3)), np.zeros((2, 4))), r"p1: expected shape"),
        (lambda: quintic_positions(np.zeros((2, 3)), np.zeros((2, 3)), np.zeros((2, 3)), substeps=2.5), r"substeps: expected an integer"),
        (lambda: quintic_rotations(np.ones((2, 4)), np.zeros((2, 3)), np.ones((3, 4))), r"q1_wxyz: expected batch size N = 2"),
        (lambda: QuinticInterpolator(2, 3).step(np.zeros((2, 4)), np.ones((2, 4))), r"positions: expected shape"),
        (lambda: QuinticInterpolator(2, 3).reset([2]), r"env_ids: expected indices in \[0, 2\)"),
        (lambda: QuinticInterpolator(2, 3).reset(quat_wxyz=np.zeros((2, 4))), r"quat_wxyz: zero-norm"),
        (lambda: QuinticInterpolator(2, 3, duration=-1.0), r"duration: expected a finite value > 0"),
    ],
)
def test_bad_input_raises_value_error(call, match):
    with pytest.raises(ValueError, match=match):
        call()


def test_output_aliasing_is_rejected():
    buf = np.zeros((4, 5))
    with pytest.raises(ValueError, match="share memory"):
        _core_pos(p0=buf, v1=buf)


def test_wrappers_write_into_out():
    from dsr.kernels.quintic import QuinticPositions, QuinticRotations, quintic_positions, quintic_rotations

    rng = np.random.default_rng(7)
    n, d = 5, 15
    p0, v0, p1 = (rng.normal(size=(n, d)) for _ in range(3))
    out = QuinticPositions(np.empty((n, 6, d)), np.empty((n, 6, d)), np.empty((n, 6, d)), np.empty((n, d)))
    res = quintic_positions(p0, v0, p1, out=out)
    assert all(a is b for a, b in zip(res, out))
    np.testing.assert_array_equal(res.pos, quintic_positions(p0, v0, p1).pos)
    q0, q1, w0 = rng.normal(size=(n, 4)), rng.normal(size=(n, 4)), rng.normal(size=(n, 3))
    rout = QuinticRotations(np.empty((n, 6, 4)), np.empty((n, 6, 3)), np.empty((n, 3)))
    rres = quintic_rotations(q0, w0, q1, out=rout)
    assert all(a is b for a, b in zip(rres, rout))
    with pytest.raises(ValueError, match="out.pos"):
        quintic_positions(p0, v0, p1, out=QuinticPositions(np.empty((n, 5, d)), *out[1:]))
