"""Rotation kernels: parity with the NumPy reference, round trips, and bad-input errors."""
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from dsr import _core, kernels
from dsr.reference import rotation as ref
from tests.conftest import random_rotations

N = 1000


def test_parity_with_reference(rng):
    R = random_rotations(rng, N)
    q = rng.normal(size=(N, 4))
    r6 = rng.normal(size=(N, 6))
    v = rng.normal(size=(N, 3)) * rng.uniform(0, 1.1, size=(N, 1))  # angles up to ~pi and beyond
    t = rng.uniform(0, 1, size=N)
    R1 = random_rotations(rng, N)
    cases = [
        (kernels.rot6d_to_matrix(r6), ref.rot6d_to_matrix(r6)),
        (kernels.matrix_to_rot6d(R), ref.matrix_to_rot6d(R)),
        (kernels.quat_to_matrix(q), ref.quat_to_matrix(q)),
        (kernels.matrix_to_quat(R), ref.matrix_to_quat(R)),
        (kernels.axis_angle_to_matrix(v), ref.axis_angle_to_matrix(v)),
        (kernels.matrix_to_axis_angle(R), ref.matrix_to_axis_angle(R)),
        (kernels.quat_slerp(q, kernels.matrix_to_quat(R1), t), ref.quat_slerp(q, ref.matrix_to_quat(R1), t)),
        (kernels.geodesic_angle(R, R1), ref.geodesic_angle(R, R1)),
    ]
    for got, want in cases:
        np.testing.assert_allclose(got, want, atol=1e-9, rtol=0)


def test_parity_at_branch_edges(rng):
    """Small angles and angles near pi take special branches in both implementations."""
    axis = rng.normal(size=(200, 3))
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    theta = np.concatenate([np.geomspace(1e-12, 1e-3, 100), np.pi - np.geomspace(1e-9, 1e-1, 100)])
    v = axis * theta[:, None]
    R = kernels.axis_angle_to_matrix(v)
    np.testing.assert_allclose(R, ref.axis_angle_to_matrix(v), atol=1e-12)
    np.testing.assert_allclose(kernels.matrix_to_axis_angle(R), ref.matrix_to_axis_angle(R), atol=1e-9)
    np.testing.assert_allclose(kernels.matrix_to_axis_angle(R), v, atol=1e-7)
    np.testing.assert_allclose(kernels.matrix_to_quat(R), ref.matrix_to_quat(R), atol=1e-12)


unit_quats = arrays(np.float64, (4,), elements=st.floats(-1, 1)).filter(lambda q: np.linalg.norm(q) > 1e-3)


@settings(max_examples=300, deadline=None)
@given(unit_quats)
def test_round_trips(q):
    R = kernels.quat_to_matrix(q)
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(R) == pytest.approx(1.0, abs=1e-12)
    np.testing.assert_allclose(kernels.quat_to_matrix(kernels.matrix_to_quat(R)), R, atol=1e-12)
    np.testing.assert_allclose(kernels.rot6d_to_matrix(kernels.matrix_to_rot6d(R)), R, atol=1e-12)
    np.testing.assert_allclose(kernels.axis_angle_to_matrix(kernels.matrix_to_axis_angle(R)), R, atol=1e-10)
    qn = q / np.linalg.norm(q)
    q_back = kernels.matrix_to_quat(R)
    assert q_back[0] >= 0.0
    assert min(np.linalg.norm(q_back - qn), np.linalg.norm(q_back + qn)) < 1e-9  # q and -q are one rotation


@settings(max_examples=200, deadline=None)
@given(unit_quats, unit_quats, st.floats(0, 1))
def test_slerp_is_geodesic(q0, q1, t):
    R0, R1 = kernels.quat_to_matrix(q0), kernels.quat_to_matrix(q1)
    Rt = kernels.quat_to_matrix(kernels.quat_slerp(q0, q1, t))
    total = kernels.geodesic_angle(R0, R1)
    assert kernels.geodesic_angle(R0, Rt) == pytest.approx(t * total, abs=1e-7)
    assert kernels.geodesic_angle(Rt, R1) == pytest.approx((1 - t) * total, abs=1e-7)


def test_single_item_and_out(rng):
    R = random_rotations(rng, 5)
    out = np.empty((5, 4))
    res = kernels.matrix_to_quat(R, out=out)
    assert res is out
    np.testing.assert_allclose(kernels.matrix_to_quat(R[2]), out[2], atol=0)
    assert kernels.matrix_to_quat(R[2]).shape == (4,)


@pytest.mark.parametrize(
    "call, match",
    [
        (lambda: _core.quat_to_matrix(np.zeros((3, 5)), np.empty((3, 3, 3))), r"quat_wxyz: expected shape \(N, 4\)"),
        (lambda: _core.quat_to_matrix(np.zeros((3, 4), np.float32), np.empty((3, 3, 3))), r"quat_wxyz: expected a float64"),
        (lambda: _core.quat_to_matrix(np.zeros((4, 3)).T, np.empty((3, 3, 3))), r"quat_wxyz: expected a C-contiguous"),
        (lambda: _core.quat_to_matrix(np.full((3, 4), np.nan), np.empty((3, 3, 3))), r"quat_wxyz: contains a non-finite"),
        (lambda: _core.quat_to_matrix(np.ones((3, 4)), np.empty((2, 3, 3))), r"out: expected shape \(N, 3, 3\) with N = 3"),
        (lambda: kernels.quat_to_matrix(np.zeros(4)), r"quat_wxyz: zero-norm quaternion at row 0"),
        (lambda: kernels.quat_slerp(np.ones(4), np.zeros(4), 0.3), r"q1_wxyz: zero-norm quaternion"),
        (lambda: _core.geodesic_angle(np.ones((3, 3, 3)), np.ones((2, 3, 3)), np.empty(3)), r"R1: expected shape"),
        (lambda: kernels.matrix_to_quat(np.ones((3, 3, 2))), r"R: expected shape"),
        (lambda: kernels.matrix_to_quat(np.array([["a"] * 3] * 3)), r"R: expected a real numeric"),
        (lambda: kernels.quat_slerp(np.ones((2, 4)), np.ones((3, 4)), 0.5), r"q1_wxyz: expected batch size N = 2"),
        (lambda: kernels.matrix_to_quat(np.ones((3, 3, 3)), out=np.empty((3, 4), np.float32)), r"out: expected a writable"),
    ],
)
def test_bad_input_raises_value_error(call, match):
    with pytest.raises(ValueError, match=match):
        call()


def test_aliasing_output_is_rejected():
    buf = np.zeros((4, 3, 3))
    with pytest.raises(ValueError, match="share memory"):
        _core.matrix_to_rot6d(buf, buf.reshape(-1)[:24].reshape(4, 6))
