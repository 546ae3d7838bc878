import numpy as np
import pytest

from dsr.data.importers import MANO21_TO_DSR25, import_world_keypoints
from dsr.data.poses import resample_trajectory
from dsr.data.schema import TrajectoryMeta
from dsr.reference.rotation import axis_angle_to_matrix


def _sequence(T=12):
    """A hand-made 21-keypoint sequence: a flat hand translating and turning about z."""
    local = np.zeros((21, 3))
    for f in range(5):
        for j in range(4):
            local[1 + 4 * f + j] = [0.0, 0.03 - 0.015 * f, 0.03 + 0.025 * (j + 1)]
    t = np.arange(T)
    wR = axis_angle_to_matrix(np.stack([np.zeros(T), np.zeros(T), 0.1 * t], -1))
    wp = np.stack([0.4 + 0.01 * t, 0.02 * t, 0.2 + 0 * t], -1)
    x = np.einsum("tij,kj->tki", wR, local) + wp[:, None]
    return local, x, wp, wR


def test_import_21_points():
    local, x, wp, wR = _sequence()
    T = x.shape[0]
    meta = TrajectoryMeta("test", "box", fps=0.0)
    tr = import_world_keypoints(x, wp, wR, np.zeros((T, 3)), np.repeat(np.eye(3)[None], T, 0), 30.0, meta)
    assert tr.keypoints.shape == (T, 25, 3) and tr.meta.fps == 30.0
    have = MANO21_TO_DSR25 >= 0
    assert np.abs(tr.keypoints[:, have] - local[MANO21_TO_DSR25[have]][None]).max() < 1e-12
    assert np.abs(tr.keypoints_world()[:, have] - x[:, MANO21_TO_DSR25[have]]).max() < 1e-12
    # point 0 of each finger is rigid in the wrist frame
    assert np.abs(tr.keypoints[:, ~have] - tr.keypoints[:1, ~have]).max() < 1e-12


def test_import_25_points_and_resample():
    local, x21, wp, wR = _sequence()
    T = x21.shape[0]
    x = np.concatenate([x21, x21[:, :4]], 1)
    meta = TrajectoryMeta("test", "box", fps=0.0)
    tr = import_world_keypoints(x, wp, wR, wp + 0.1, wR, 30.0, meta, target_fps=45.0)
    assert tr.meta.fps == 45.0 and tr.num_frames == int((T - 1) / 30 * 45) + 1
        # the wrist turns uniformly about z, so slerp at 45 Hz equals the analytic rotation
    t = np.arange(tr.num_frames) / 45.0 * 30.0
    R = axis_angle_to_matrix(np.stack([0 * t, 0 * t, 0.1 * t], -1))
    assert np.abs(tr.wrist_rot - R).max() < 1e-9
    assert np.abs(tr.wrist_pos - np.stack([0.4 + 0.01 * t, 0.02 * t, 0.2 + 0 * t], -1)).max() < 1e-12
    back = resample_trajectory(tr, num_frames=5)
    assert back.num_frames == 5 and np.array_equal(back.wrist_pos[[0, -1]], tr.wrist_pos[[0, -1]])


def test_import_rejects_bad_shapes():
    local, x, wp, wR = _sequence()
    meta = TrajectoryMeta("t", "o", fps=0.0)
    with pytest.raises(ValueError, match="keypoints_world"):
        import_world_keypoints(x[:, :20], wp, wR, wp, wR, 30.0, meta)
    with pytest.raises(ValueError, match="wrist"):
        import_world_keypoints(x, wp[:-1], wR, wp, wR, 30.0, meta)
    bad = x.copy(); bad[2, 3, 0] = np.nan
    with pytest.raises(ValueError, match="keypoints"):
        import_world_keypoints(bad, wp, wR, wp, wR, 30.0, meta)
