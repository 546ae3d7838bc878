"""Prior metrics: sweep layout, first-frame wrist error, jerk on trajectories with known derivatives."""
import numpy as np
import pytest

from dsr import kernels
from dsr.data.demos import canonical_start_pose
from dsr.data.features import FEATURE_SLICES
from dsr.prior.metrics import apply_offsets, first_frame_wrist_error, jerk_summary, nominal_o0, sweep_offsets, wrist_jerk


def features_from(p, R):
    """(N, T, 3) positions and (N, T, 3, 3) rotations -> (N, T, 93) with the wrist parts set."""
    N, T = p.shape[:2]
    x = np.zeros((N, T, 93))
    x[..., FEATURE_SLICES["wrist_pos"]] = p
    x[..., FEATURE_SLICES["wrist_rot6d"]] = kernels.matrix_to_rot6d(np.ascontiguousarray(R.reshape(-1, 3, 3))).reshape(N, T, 6)
    return x


def test_sweep_layout():
    off, lab = sweep_offsets()
    assert off.shape == (41 + 41 + 13, 3) and list(np.unique(lab)) == ["x", "y", "yaw"]
    assert np.isclose(off[lab == "x", 0].min(), -0.20) and np.isclose(off[lab == "x", 0].max(), 0.20)
    np.testing.assert_allclose(np.diff(off[lab == "x", 0]), 0.01)
    np.testing.assert_allclose(np.rad2deg(off[lab == "yaw", 2]), np.arange(-30, 31, 5))
    assert np.all(off[lab == "x", 1:] == 0) and np.all(off[lab == "yaw", :2] == 0)
    grid, glab = sweep_offsets(xy_step_m=0.1, yaw_step_deg=15.0, grid=True)
    assert grid.shape == (5 * 5 * 5, 3) and set(glab) == {"grid"}


def test_apply_offsets_moves_and_yaws_the_object():
    o0 = nominal_o0("hammer")
    off = np.array([[0.1, -0.05, 0.0], [0.0, 0.0, np.deg2rad(30.0)]])
    o = apply_offsets(o0, off)
    np.testing.assert_allclose(o[0, :3], o0[:3] + [0.1, -0.05, 0.0])
    np.testing.assert_allclose(o[0, 3:], o0[3:], atol=1e-12)
    R0, R1 = (kernels.rot6d_to_matrix(np.ascontiguousarray(v[None]))[0] for v in (o0[3:], o[1, 3:]))
    assert np.rad2deg(kernels.geodesic_angle(R0[None], R1[None])[0]) == pytest.approx(30.0)
    np.testing.assert_allclose(R1[2], R0[2], atol=1e-12)  # a yaw keeps the world z row


def test_first_frame_error_against_canonical_start():
    p0, R0 = canonical_start_pose()
    T = 5
    p = np.broadcast_to(p0, (2, T, 3)).copy()
    R = np.broadcast_to(R0, (2, T, 3, 3)).copy()
    p[1, 0] += [0.03, 0.04, 0.0]
    R[1, 0] = kernels.axis_angle_to_matrix(np.array([[0.0, 0.0, np.deg2rad(10.0)]]))[0] @ R0
    e_p, e_r = first_frame_wrist_error(features_from(p, R))
    np.testing.assert_allclose(e_p, [0.0, 0.05], atol=1e-12)
    np.testing.assert_allclose(e_r, [0.0, 10.0], atol=1e-6)


def test_jerk_of_cubic_and_constant_angular_acceleration():
    fps, T = 30.0, 60
    t = np.arange(T) / fps
    c = np.array([0.2, -0.1, 0.05])
    p = (c[None] * t[:, None] ** 3)[None]  # jerk = 6 c, exactly reproduced by third differences
    alpha = 0.7  # rotation angle 0.5 alpha t^2 + t^3 about z: body angular velocity alpha t + 3 t^2
    ang = 0.5 * alpha * t ** 2 + t ** 3
    R = kernels.axis_angle_to_matrix(np.stack([np.zeros(T), np.zeros(T), ang], 1))[None]
    jt, jr = wrist_jerk(features_from(p, R), fps)
    np.testing.assert_allclose(jt, np.linalg.norm(6 * c), rtol=1e-6)
    # finite differences of w over frames: second difference of a quadratic in t is exact: 6 [rad/s^3]
    np.testing.assert_allclose(jr, 6.0, rtol=1e-5)
    s = jerk_summary(features_from(p, R), fps)
    assert s["trans_rms"] == pytest.approx(np.linalg.norm(6 * c), rel=1e-6) and s["rot_rms"] == pytest.approx(6.0, rel=1e-5)
    # a constant velocity has no jerk
    jt0, jr0 = wrist_jerk(features_from(np.linspace(0, 1, T)[None, :, None] * np.ones(3), np.broadcast_to(np.eye(3), (1, T, 3, 3))), fps)
    np.testing.assert_allclose(jt0, 0.0, atol=1e-7)
    np.testing.assert_allclose(jr0, 0.0, atol=1e-9)
