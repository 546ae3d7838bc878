"""Recording -> trajectory conversion: a known trajectory pushed through the frame chain comes back."""
import json

import numpy as np
import pytest

from dsr.data.calibration import invert_transform, make_transform
from dsr.data.recording import ConversionOptions, Recording, convert_recording, load_recording, save_recording
from dsr.kernels import axis_angle_to_matrix, geodesic_angle
from tests.conftest import random_rotations

NUM_FRAMES = 40
NUM_CAMERAS = 2


def geodesic_track(rng, n):
    """(n, 4, 4) poses with linear position and constant body angular velocity: linear interpolation of the
    position and slerp of the rotation reproduce it exactly between any two of its frames."""
    R0 = random_rotations(rng, 1)[0]
    omega = rng.normal(size=3) * 0.05
    s = np.arange(n, dtype=np.float64)
    R = R0 @ axis_angle_to_matrix(s[:, None] * omega)
    p = rng.normal(size=3) * 0.3 + s[:, None] * rng.normal(size=3) * 0.01
    return make_transform(R, p)


def make_case(seed=0, n=NUM_FRAMES, with_alignment=True):
    """A known trajectory and the recording it produces through the frame chain."""
    rng = np.random.default_rng(seed)
    T_wrist_to_world = geodesic_track(rng, n)
    T_O_to_world = geodesic_track(rng, n)
    kp0, kp1 = rng.normal(size=(2, 25, 3)) * 0.08
    keypoints_wrist = kp0 + np.linspace(0, 1, n)[:, None, None] * (kp1 - kp0)

    T_S_to_W = make_transform(random_rotations(rng, 1)[0], rng.uniform(-0.05, 0.05, 3))
    T_wrist_to_S = make_transform(random_rotations(rng, 1)[0], rng.uniform(-0.02, 0.02, 3)) if with_alignment else np.eye(4)
    T_C_to_world = make_transform(random_rotations(rng, NUM_CAMERAS), rng.uniform(-1, 1, (NUM_CAMERAS, 3)))
    wrist_camera = 1
    # T_wrist_to_world = T_C_to_world[c] T_W_to_C T_S_to_W T_wrist_to_S, solved for T_W_to_C.
    T_W_to_C = (invert_transform(T_C_to_world[wrist_camera]) @ T_wrist_to_world
                @ invert_transform(T_S_to_W @ T_wrist_to_S))
    keypoints_S = keypoints_wrist @ T_wrist_to_S[:3, :3].T + T_wrist_to_S[:3, 3]
    T_O_to_C = np.einsum("kij,tjl->ktil", invert_transform(T_C_to_world), T_O_to_world)
    rec = Recording(fps=30.0, keypoints_S=keypoints_S, T_W_to_C=T_W_to_C, wrist_camera=wrist_camera,
                    T_C_to_world=T_C_to_world, T_O_to_C=T_O_to_C, object_confidence=np.full((NUM_CAMERAS, n), 0.9),
                    object_name="mug", task_text="pick up the mug")
    truth = dict(T_wrist_to_world=T_wrist_to_world, T_O_to_world=T_O_to_world, keypoints=keypoints_wrist)
    return rec, truth, T_S_to_W, T_wrist_to_S


def assert_matches(traj, truth, frames, atol=1e-9):
    np.testing.assert_allclose(traj.wrist_pos, truth["T_wrist_to_world"][frames, :3, 3], atol=atol)
    np.testing.assert_allclose(traj.wrist_rot, truth["T_wrist_to_world"][frames, :3, :3], atol=atol)
    np.testing.assert_allclose(traj.object_pos, truth["T_O_to_world"][frames, :3, 3], atol=atol)
    np.testing.assert_allclose(traj.object_rot, truth["T_O_to_world"][frames, :3, :3], atol=atol)
    np.testing.assert_allclose(traj.keypoints, truth["keypoints"][frames], atol=atol)


@pytest.mark.parametrize("with_alignment", [False, True])
@pytest.mark.parametrize("mode", ["best", "fuse"])
def test_round_trip_recovers_the_trajectory(with_alignment, mode):
    rec, truth, T_S_to_W, T_wrist_to_S = make_case(1, with_alignment=with_alignment)
    segments, report = convert_recording(rec, T_S_to_W, ConversionOptions(
        camera_mode=mode, T_wrist_to_S=T_wrist_to_S if with_alignment else None))
    assert len(segments) == 1 and report["segments"] == [[0, NUM_FRAMES]]
    assert_matches(segments[0], truth, slice(None))
    assert segments[0].meta.object_name == "mug" and segments[0].meta.fps == 30.0
    assert report["camera"]["max_camera_disagreement_pos_m"] < 1e-9


def test_wrong_alignment_does_not_round_trip():
    rec, truth, T_S_to_W, T_wrist_to_S = make_case(2)
    segments, _ = convert_recording(rec, T_S_to_W)  # T_wrist_to_S left out
    assert np.abs(segments[0].wrist_rot - truth["T_wrist_to_world"][:, :3, :3]).max() > 1e-3


def test_short_gaps_are_interpolated_and_long_gaps_split():
    rec, truth, T_S_to_W, T_wrist_to_S = make_case(3)
    rec.T_W_to_C[5:8] = np.nan          # 3 frames: interpolated
    rec.keypoints_S[12] = np.nan        # 1 frame: interpolated
    rec.T_O_to_C[:, 15:17] = np.nan     # both cameras, 2 frames: interpolated
    rec.T_O_to_C[0, 20:30] = np.nan     # one camera only: the other covers it
    rec.T_W_to_C[25:33] = np.nan        # 8 frames > max_gap: split
    rec.keypoints_S[:2] = np.nan        # leading gap: trimmed
    segments, report = convert_recording(rec, T_S_to_W, ConversionOptions(max_gap_frames=5, T_wrist_to_S=T_wrist_to_S))
    assert report["segments"] == [[2, 25], [33, NUM_FRAMES]]
    assert report["streams"]["wrist_cube"] == {"missing_frames": 11, "interpolated_gaps": [[5, 8]], "split_gaps": [[25, 33]]}
    assert report["streams"]["glove_keypoints"]["interpolated_gaps"] == [[12, 13]]
    assert report["streams"]["glove_keypoints"]["split_gaps"] == [[0, 2]]
    assert report["streams"]["object"]["interpolated_gaps"] == [[15, 17]]
    assert report["camera"]["frames_per_camera_used"]["1"] >= 10
    assert_matches(segments[0], truth, slice(2, 25))
    assert_matches(segments[1], truth, slice(33, NUM_FRAMES))
    for seg in segments:
        np.testing.assert_allclose(np.einsum("tji,tjk->tik", seg.wrist_rot, seg.wrist_rot),
                                   np.broadcast_to(np.eye(3), seg.wrist_rot.shape), atol=1e-12)


def test_short_segments_are_dropped_and_reported():
    rec, _, T_S_to_W, _ = make_case(4, with_alignment=False)
    rec.T_W_to_C[3:10] = np.nan
    segments, report = convert_recording(rec, T_S_to_W, ConversionOptions(max_gap_frames=2, min_segment_frames=5))
    assert report["dropped_short_segments"] == [[0, 3]]
    assert report["segments"] == [[10, NUM_FRAMES]]
    assert report["frames_kept"] == NUM_FRAMES - 10


def test_best_camera_follows_confidence_and_fuse_averages():
    rec, truth, T_S_to_W, _ = make_case(5, with_alignment=False)
    # Camera 0 sees the object shifted by +d and turned by +a about z, camera 1 by -d and -a (in the world).
    d, a = np.array([0.01, -0.02, 0.005]), 0.05
    for cam, sign in ((0, 1.0), (1, -1.0)):
        offset = make_transform(axis_angle_to_matrix(np.array([0.0, 0.0, sign * a])), sign * d)
        T_world = truth["T_O_to_world"] @ offset
        rec.T_O_to_C[cam] = invert_transform(rec.T_C_to_world[cam]) @ T_world
    rec.object_confidence[0] = 0.8
    rec.object_confidence[1] = 0.8
    rec.object_confidence[1, :10] = 0.9

    best, rep_best = convert_recording(rec, T_S_to_W, ConversionOptions(camera_mode="best"))
    assert rep_best["camera"]["frames_per_camera_used"] == {"0": NUM_FRAMES - 10, "1": 10}
    minus = truth["T_O_to_world"] @ make_transform(axis_angle_to_matrix(np.array([0.0, 0.0, -a])), -d)
    np.testing.assert_allclose(best[0].object_pos[:10], minus[:10, :3, 3], atol=1e-9)
    assert rep_best["camera"]["max_camera_disagreement_rot_rad"] == pytest.approx(2 * a)

    rec.object_confidence[1, :10] = 0.8  # equal weights: the fused pose is the truth
    fused, rep_fuse = convert_recording(rec, T_S_to_W, ConversionOptions(camera_mode="fuse"))
    assert rep_fuse["camera"]["frames_fused"] == NUM_FRAMES
    np.testing.assert_allclose(fused[0].object_pos, truth["T_O_to_world"][:, :3, 3], atol=1e-9)
    assert geodesic_angle(fused[0].object_rot, truth["T_O_to_world"][:, :3, :3]).max() < 1e-9

    rec.object_confidence[1] = np.nan  # one camera only: nothing to fuse
    single, rep_single = convert_recording(rec, T_S_to_W, ConversionOptions(camera_mode="fuse"))
    assert rep_single["camera"]["frames_fused"] == 0 and rep_single["camera"]["frames_per_camera_used"]["0"] == NUM_FRAMES


def test_low_confidence_counts_as_missing():
    rec, truth, T_S_to_W, _ = make_case(6, with_alignment=False)
    rec.object_confidence[:, 10:13] = 0.1
    segments, report = convert_recording(rec, T_S_to_W, ConversionOptions(min_confidence=0.5))
    assert report["streams"]["object"]["interpolated_gaps"] == [[10, 13]]


def test_recording_file_round_trip_and_validation(tmp_path):
    rec, truth, T_S_to_W, T_wrist_to_S = make_case(7)
    path = save_recording(tmp_path / "rec.npz", rec)
    loaded = load_recording(path)
    assert loaded.object_name == "mug" and loaded.wrist_camera == 1
    segments, _ = convert_recording(loaded, T_S_to_W, ConversionOptions(T_wrist_to_S=T_wrist_to_S))
    assert_matches(segments[0], truth, slice(None))

    fields = dict(np.load(path))
    fields["T_O_to_C"] = fields["T_O_to_C"][:, :-1]
    np.savez(tmp_path / "short.npz", **fields)
    with pytest.raises(ValueError, match=r"short.npz: field 'T_O_to_C': expected shape \(2, 40, 4, 4\), got \(2, 39, 4, 4\)"):
        load_recording(tmp_path / "short.npz")
    fields = dict(np.load(path))
    del fields["T_C_to_world"]
    np.savez(tmp_path / "nocam.npz", **fields)
    with pytest.raises(ValueError, match="nocam.npz: field 'T_C_to_world' is missing"):
        load_recording(tmp_path / "nocam.npz")
    fields = dict(np.load(path))
    fields["wrist_camera"] = np.int64(5)
    np.savez(tmp_path / "cam.npz", **fields)
    with pytest.raises(ValueError, match="cam.npz: field 'wrist_camera'"):
        load_recording(tmp_path / "cam.npz")
    fields = dict(np.load(path))
    fields["T_C_to_world"][0, 0, 0] = np.nan
    np.savez(tmp_path / "nan.npz", **fields)
    with pytest.raises(ValueError, match="nan.npz: field 'T_C_to_world': contains NaN"):
        load_recording(tmp_path / "nan.npz")


def test_bad_options_are_errors():
    rec, _, T_S_to_W, _ = make_case(8)
    with pytest.raises(ValueError, match="camera_mode"):
        convert_recording(rec, T_S_to_W, ConversionOptions(camera_mode="median"))
    with pytest.raises(ValueError, match="T_S_to_W"):
        convert_recording(rec, np.eye(3))


def test_cli_convert_recording(tmp_path, capsys):
    """The CLI end to end: the segments are written by dsr.data.io.save_trajectory and load back validated."""
    from dsr.cli import main
    from dsr.data.calibration import CalibrationResult, save_calibration
    from dsr.data.io import load_trajectory

    rec, truth, T_S_to_W, T_wrist_to_S = make_case(9)
    rec.T_W_to_C[20:30] = np.nan
    save_recording(tmp_path / "rec.npz", rec)
    save_calibration(tmp_path / "calib.json", CalibrationResult(T_S_to_W, "svd", np.ones(3, bool), np.zeros(3), 0.0, 0.0, 0.0))
    np.savetxt(tmp_path / "align.txt", T_wrist_to_S)
    out = tmp_path / "out"
    assert main(["data", "convert-recording", "--recording", str(tmp_path / "rec.npz"), "--calibration",
                 str(tmp_path / "calib.json"), "--out-dir", str(out), "--wrist-to-s", str(tmp_path / "align.txt")]) == 0
    assert sorted(p.name for p in out.glob("*.npz")) == ["rec_seg00.npz", "rec_seg01.npz"]
    assert_matches(load_trajectory(out / "rec_seg01.npz"), truth, slice(30, NUM_FRAMES), atol=1e-8)
    report = json.loads((out / "rec_conversion.json").read_text())
    assert report["segments"] == [[0, 20], [30, NUM_FRAMES]]
    assert "2 segment(s)" in capsys.readouterr().out
