"""``dsr data import``: readers, the wrist frame from keypoints, mirroring, scale, the CLI and bad files."""
import csv
import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from dsr import kernels
from dsr.cli import main
from dsr.data.hand import DEFAULT_HAND, hand_keypoints
from dsr.data.importers import (INDEX_MCP, LITTLE_MCP, MANO21_TO_DSR25, MIDDLE_MCP, MIRROR, ROBOT_HAND_SIZE_M, WRIST,
                                import_recording, mirror_recording, wrist_frame_from_keypoints)
from dsr.data.io import DataValidationError, load_trajectory
from dsr.data.recording_formats import KeypointRecording, csv_columns, read_keypoint_recording
from dsr.data.schema import TrajectoryMeta

from tests.conftest import random_rotations

T = 30
HAVE = MANO21_TO_DSR25 >= 0


def _to21(kp25):
    """(T, 25, 3) wrist-frame keypoints -> (T, 21, 3) in the 21-point order, the wrist keypoint at the origin."""
    out = np.zeros(kp25.shape[:1] + (21, 3))
    out[:, MANO21_TO_DSR25[HAVE]] = kp25[:, HAVE]
    return out


def _canonical_local(T=T, scale=1.0):
    """The canonical hand closing over T frames, wrist frame: (25-point (T, 25, 3), 21-point (T, 21, 3))."""
    kp25 = scale * hand_keypoints(np.linspace(0.0, 0.8, T)[:, None] * [1.0, 0.9, 0.8, 0.7, 0.6])
    return kp25, _to21(kp25)


def _poses(rng, T=T):
    """A smooth known wrist pose (T, 3), (T, 3, 3) and an object pose 5-10 cm in front of the palm."""
    t = np.linspace(0.0, 1.0, T)
    R0 = random_rotations(rng, 1)[0]
    turn = kernels.axis_angle_to_matrix(np.outer(t, rng.normal(size=3) * 0.5))
    R_wrist_to_world = turn @ R0
    p_wrist_world = np.array([0.45, -0.05, 0.25]) + np.outer(t, [0.05, 0.10, -0.08])
    p_obj_world = p_wrist_world + R_wrist_to_world @ [0.06, 0.0, 0.10]
    R_object_to_world = kernels.axis_angle_to_matrix(np.outer(t, [0.0, 0.0, 0.7]))
    return p_wrist_world, R_wrist_to_world, p_obj_world, R_object_to_world


def _place(local, p, R):
    """Wrist-frame points (T, K, 3) -> world, x = R h + p."""
    return np.einsum("tij,tkj->tki", R, local) + p[:, None]


def _recording(rng, scale=1.0, with_wrist=False):
    """A right canonical hand doing a short motion: (recording, wrist-frame 25 keypoints, p_wrist, R_wrist)."""
    kp25, kp21 = _canonical_local(scale=scale)
    pw, Rw, po, Ro = _poses(rng)
    rec = KeypointRecording(_place(kp21, pw, Rw), po, Ro, 30.0, pw if with_wrist else None,
                            Rw if with_wrist else None, "rec.npz")
    return rec, kp25, pw, Rw


def _meta():
    return TrajectoryMeta("pick up the hammer and strike", "hammer", fps=30.0)


# --- the 21-point order and the wrist frame ---------------------------------------------------------------------


def test_21_point_order_is_mediapipe_and_matches_the_mapping():
    m = MANO21_TO_DSR25.reshape(5, 5)
    # point 1 of each finger: thumb CMC, index / middle / ring / little MCP; point 4: the tips
    assert m[:, 1].tolist() == [1, 5, 9, 13, 17] and m[:, 4].tolist() == [4, 8, 12, 16, 20]
    assert m[:, 0].tolist() == [-1] * 5 and sorted(m[:, 1:].ravel().tolist()) == list(range(1, 21))
    assert (WRIST, INDEX_MCP, MIDDLE_MCP, LITTLE_MCP) == (0, m[1, 1], m[2, 1], m[4, 1])


def test_canonical_hand_in_its_own_frame_gives_the_identity():
    _, kp21 = _canonical_local(T=3)
    p, R = wrist_frame_from_keypoints(kp21)
    assert np.abs(p).max() == 0.0 and np.abs(R - np.eye(3)).max() < 1e-15
    # the convention: fingers along +z, index / thumb side at +y, fingers curl toward +x (palm normal)
    assert kp21[0, MIDDLE_MCP, 2] > 0 and kp21[0, INDEX_MCP, 1] > 0 and kp21[0, 4, 1] > 0
    assert kp21[-1, 12, 0] > 0


unit_quats = arrays(np.float64, (4,), elements=st.floats(-1, 1)).filter(lambda q: np.linalg.norm(q) > 1e-3)


@settings(max_examples=200, deadline=None)
@given(unit_quats, arrays(np.float64, (3,), elements=st.floats(-2, 2)), st.floats(0, 1))
def test_wrist_frame_recovers_a_known_pose(q, p, closure):
    kp25 = hand_keypoints(np.full((1, 5), closure))
    R = kernels.quat_to_matrix(q)
    x = _place(_to21(kp25), p[None], R[None])
    p_rec, R_rec = wrist_frame_from_keypoints(x)
    assert np.abs(R_rec[0] - R).max() < 1e-9 and np.abs(p_rec[0] - p).max() < 1e-9
    assert np.linalg.det(R_rec[0]) == pytest.approx(1.0, abs=1e-12)


def test_import_recovers_pose_and_keypoints(rng):
    rec, kp25, pw, Rw = _recording(rng)
    tr, info = import_recording(rec, "mano21", "right", _meta(), scale="auto")
    assert info["wrist_frame"] == "keypoints" and info["scale"] == pytest.approx(1.0, abs=1e-12)
    assert np.abs(tr.wrist_rot - Rw).max() < 1e-9 and np.abs(tr.wrist_pos - pw).max() < 1e-12
    assert np.abs(tr.keypoints - kp25).max() < 1e-9  # including the carpal bases, filled from the canonical hand
    assert np.array_equal(tr.object_pos, rec.object_pos) and np.array_equal(tr.object_rot, rec.object_rot)
    # a given wrist pose (the same one) gives the same trajectory
    given = KeypointRecording(rec.keypoints_world, rec.object_pos, rec.object_rot, rec.fps, pw, Rw, rec.path)
    given_tr, given_info = import_recording(given, "mano21", "right", _meta())
    assert given_info["wrist_frame"] == "given" and np.abs(given_tr.keypoints - tr.keypoints).max() < 1e-9


def test_degenerate_keypoints_are_an_error(rng):
    rec, *_ = _recording(rng)
    rec.keypoints_world[4, LITTLE_MCP] = rec.keypoints_world[4, INDEX_MCP]
    with pytest.raises(DataValidationError, match=r"rec\.npz: keypoints_world: .*span a plane.*frame 4"):
        import_recording(rec, "mano21", "right", _meta())


# --- mirroring ------------------------------------------------------------------------------------------------


def test_mirroring_twice_is_the_identity(rng):
    rec, *_ = _recording(rng, with_wrist=True)
    back = mirror_recording(mirror_recording(rec))
    for name in ("keypoints_world", "object_pos", "object_rot", "wrist_pos", "wrist_rot"):
        assert np.array_equal(getattr(back, name), getattr(rec, name)), name
    once = mirror_recording(rec)
    assert np.array_equal(once.keypoints_world[..., 1], -rec.keypoints_world[..., 1])


def test_a_mirrored_left_hand_is_a_right_hand(rng):
    kp25, kp21 = _canonical_local()
    pw, Rw, po, Ro = _poses(rng)
    # the left hand: the canonical right hand reflected in its own x-z plane, placed by a known pose
    x_left = _place(kp21 @ MIRROR, pw, Rw)
    rec = KeypointRecording(x_left, po, Ro, 30.0, path="left.npz")
    tr, info = import_recording(rec, "mediapipe21", "left", _meta())
    assert info["mirrored"] and info["scale"] == pytest.approx(1.0, abs=1e-12)
    assert np.abs(np.linalg.det(tr.wrist_rot) - 1.0).max() < 1e-12
    assert np.abs(np.linalg.det(tr.object_rot) - 1.0).max() < 1e-12
    assert np.abs(tr.wrist_rot - MIRROR @ Rw @ MIRROR).max() < 1e-9
    assert np.abs(tr.wrist_pos - pw @ MIRROR).max() < 1e-12
    assert np.abs(tr.object_pos - po @ MIRROR).max() < 1e-15
    assert np.abs(tr.object_rot - MIRROR @ Ro @ MIRROR).max() < 1e-15
    # in its wrist frame it is the right canonical hand: index / thumb at +y, fingers curling toward +x
    assert np.abs(tr.keypoints - kp25).max() < 1e-9
    # a given left-hand wrist pose (the mirror-image convention, +y toward the little finger) mirrors to the same
    given = KeypointRecording(x_left, po, Ro, 30.0, pw, Rw, "left.npz")
    tr_given, _ = import_recording(given, "mediapipe21", "left", _meta())
    assert np.abs(tr_given.wrist_rot - tr.wrist_rot).max() < 1e-9
    assert np.abs(tr_given.keypoints - tr.keypoints).max() < 1e-9


# --- scale ----------------------------------------------------------------------------------------------------


def test_auto_scale_brings_a_larger_hand_to_the_robots_size(rng):
    rec, kp25_big, pw, Rw = _recording(rng, scale=1.3)
    tr, info = import_recording(rec, "mano21", "right", _meta(), scale="auto")
    assert info["hand_size_m"] == pytest.approx(1.3 * ROBOT_HAND_SIZE_M, rel=1e-12)
    assert info["scale"] == pytest.approx(1 / 1.3, rel=1e-12) and tr.meta.extra["import"]["scale"] == info["scale"]
    assert np.abs(tr.keypoints - kp25_big / 1.3).max() < 1e-9
    assert np.abs(np.linalg.norm(tr.keypoints[:, 11], axis=-1) - ROBOT_HAND_SIZE_M).max() < 1e-12
    assert np.abs(tr.wrist_rot - Rw).max() < 1e-9  # the pose does not depend on the size
    kept, info1 = import_recording(rec, "mano21", "right", _meta(), scale="1")
    assert info1["scale"] == 1.0 and np.abs(kept.keypoints - kp25_big).max() < 1e-9
    half, info2 = import_recording(rec, "mano21", "right", _meta(), scale=0.5)
    assert info2["scale_mode"] == "factor" and np.abs(half.keypoints - 0.5 * kp25_big).max() < 1e-9
    for bad in ("0", "-1", "nan", "big"):
        with pytest.raises(ValueError, match="--scale"):
            import_recording(rec, "mano21", "right", _meta(), scale=bad)


def test_dsr25_needs_a_wrist_pose_and_keeps_the_25_points(rng):
    kp25, _ = _canonical_local()
    pw, Rw, po, Ro = _poses(rng)
    rec = KeypointRecording(_place(kp25, pw, Rw), po, Ro, 30.0, path="d.npz")
    with pytest.raises(DataValidationError, match=r"d\.npz: wrist_pos: .*dsr25"):
        import_recording(rec, "dsr25", "right", _meta())
    tr, _ = import_recording(KeypointRecording(rec.keypoints_world, po, Ro, 30.0, pw, Rw, "d.npz"), "dsr25", "right",
                             _meta(), scale=1.0)
    assert np.abs(tr.keypoints - kp25).max() < 1e-12
    with pytest.raises(DataValidationError, match="K = 21 keypoints for mano21"):
        import_recording(rec, "mano21", "right", _meta())


# --- the three file formats --------------------------------------------------------------------------------------


def _fields(rec, quat=False, wrist=False):
    """A recording as the file fields (object and wrist rotation as matrices or quaternions)."""
    f = {"keypoints_world": rec.keypoints_world, "object_pos": rec.object_pos, "fps": rec.fps}
    if quat:
        f["object_quat"] = kernels.matrix_to_quat(rec.object_rot)
    else:
        f["object_rot"] = rec.object_rot
    if wrist:
        f["wrist_pos"] = rec.wrist_pos
        f[("wrist_quat", "wrist_rot")[not quat]] = (kernels.matrix_to_quat(rec.wrist_rot) if quat else rec.wrist_rot)
    return f


def write_npz(path, fields):
    np.savez(path, **{k: np.asarray(v) for k, v in fields.items()})
    return path


def write_json(path, fields):
    path.write_text(json.dumps({k: np.asarray(v).tolist() for k, v in fields.items()}))
    return path


def write_csv(path, rec, wrist=False):
    """CSV in the documented column layout; quaternions for the rotations, 17 significant digits."""
    K = rec.keypoints_world.shape[1]
    cols = [rec.keypoints_world.reshape(-1, 3 * K), rec.object_pos, kernels.matrix_to_quat(rec.object_rot)]
    if wrist:
        cols += [rec.wrist_pos, kernels.matrix_to_quat(rec.wrist_rot)]
    data = np.concatenate(cols, axis=1)
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(csv_columns(K, wrist))
        w.writerows([[repr(float(v)) for v in row] for row in data])
    return path


@pytest.mark.parametrize("wrist", [False, True])
def test_npz_json_csv_give_the_same_trajectory(tmp_path, rng, wrist):
    rec, *_ = _recording(rng, scale=1.1, with_wrist=wrist)
    files = [write_npz(tmp_path / "a.npz", _fields(rec, wrist=wrist)),
             write_json(tmp_path / "b.json", _fields(rec, quat=True, wrist=wrist)),
             write_csv(tmp_path / "c.csv", rec, wrist=wrist)]
    trajs = []
    for f in files:
        r = read_keypoint_recording(f, "mano21", fps=30.0 if f.suffix == ".csv" else None)
        assert r.fps == 30.0 and (r.wrist_pos is not None) == wrist
        trajs.append(import_recording(r, "mano21", "right", _meta(), target_fps=20.0)[0])
    ref = import_recording(rec, "mano21", "right", _meta(), target_fps=20.0)[0]
    assert ref.num_frames == int(29 / 30 * 20) + 1 and ref.meta.fps == 20.0
    for tr in trajs:
        for name in ("wrist_pos", "wrist_rot", "object_pos", "object_rot", "keypoints"):
            assert np.abs(getattr(tr, name) - getattr(ref, name)).max() < 1e-12, name


def test_fps_flag_overrides_the_file(tmp_path, rng):
    rec, *_ = _recording(rng)
    f = write_npz(tmp_path / "a.npz", _fields(rec))
    assert read_keypoint_recording(f, "mano21").fps == 30.0
    assert read_keypoint_recording(f, "mano21", fps=60.0).fps == 60.0


# --- the command ---------------------------------------------------------------------------------------------------


def test_cli_imports_and_augment_reads_them(tmp_path, rng, capsys):
    rec, kp25_big, pw, Rw = _recording(rng, scale=1.2)
    left = KeypointRecording(_place(_to21(kp25_big) @ MIRROR, pw, Rw), rec.object_pos, rec.object_rot, 30.0)
    files = [write_npz(tmp_path / "r1.npz", _fields(rec)), write_json(tmp_path / "r2.json", _fields(rec)),
             write_csv(tmp_path / "r3.csv", rec)]
    out = tmp_path / "data"
    assert main(["data", "import", *map(str, files), "--format", "mano21", "--hand", "right", "--task", "hammer",
                 "--fps", "30", "--out", str(out)]) == 0
    assert main(["data", "import", str(write_npz(tmp_path / "l1.npz", _fields(left))), "--format", "mediapipe21",
                 "--hand", "left", "--task", "hammer", "--scale", "1", "--task-text", "strike with the hammer",
                 "--out", str(out)]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert len(lines) == 4 and "30 frames at 30 Hz" in lines[0] and "scale 0.8333 (auto)" in lines[0]
    assert "hand size 11.40 cm" in lines[0] and "left hand mirrored to right" in lines[3]
    written = sorted((out / "demos" / "hammer").glob("*.npz"))
    assert [p.stem for p in written] == ["l1", "r1", "r2", "r3"]
    trs = {p.stem: load_trajectory(p) for p in written}
    for k in ("r2", "r3"):
        assert np.abs(trs[k].keypoints - trs["r1"].keypoints).max() < 1e-12
    r1, l1 = trs["r1"], trs["l1"]
    assert r1.meta.task_text == "pick up the hammer and strike" and r1.meta.object_name == "hammer"
    assert r1.meta.source == "import:mano21:r1.npz" and not r1.meta.synthetic
    assert r1.meta.extra["import"]["scale"] == pytest.approx(1 / 1.2)
    assert np.abs(r1.keypoints - kp25_big / 1.2).max() < 1e-9
    assert l1.meta.task_text == "strike with the hammer" and l1.meta.extra["import"]["mirrored"]
    assert np.abs(l1.keypoints - kp25_big).max() < 1e-9
    assert np.abs(np.linalg.det(l1.wrist_rot) - 1).max() < 1e-12
    assert main(["data", "validate", str(out)]) == 0
    assert main(["data", "augment", "--out", str(out), "--task", "hammer", "--num-per-task", "4"]) == 0
    assert (out / "augmented" / "hammer_000.npz").is_file()


def test_cli_bad_input_writes_nothing(tmp_path, rng, monkeypatch, capsys):
    import sys

    from dsr.cli import run

    rec, *_ = _recording(rng)
    good = write_npz(tmp_path / "good.npz", _fields(rec))
    bad_fields = _fields(rec)
    bad_fields["object_pos"] = rec.object_pos[:, :2]
    bad = write_npz(tmp_path / "bad.npz", bad_fields)
    out = tmp_path / "data"
    args = ["data", "import", str(good), str(bad), "--format", "mano21", "--hand", "right", "--task", "bowl",
            "--out", str(out)]
    with pytest.raises(ValueError, match=r"bad\.npz: object_pos: expected shape \(T, 3\)"):
        main(args)
    assert not out.exists()
    monkeypatch.setattr(sys, "argv", ["dsr", *args])
    assert run() == 2
    err = capsys.readouterr().err
    assert err.startswith("dsr: error: ") and "bad.npz: object_pos" in err and "Traceback" not in err
    for extra, match in ((["--scale", "x"], "--scale"), (["--fps", "0"], "--fps"),
                         (["--target-fps", "-2"], "--target-fps")):
        with pytest.raises(ValueError, match=match):
            main(["data", "import", str(good), "--format", "mano21", "--hand", "right", "--task", "bowl",
                  "--out", str(out), *extra])
    (tmp_path / "x").mkdir()
    same = write_npz(tmp_path / "x" / "good.npz", _fields(rec))
    with pytest.raises(ValueError, match="distinct names"):
        main(["data", "import", str(good), str(same), "--format", "mano21", "--hand", "right", "--task", "bowl",
              "--out", str(out)])
    assert not out.exists()


# --- bad files ------------------------------------------------------------------------------------------------


def _bad_cases(rec):
    """(name, fields edit, field the message names, expectation in the message)."""
    T_ = rec.num_frames

    def drop(key):
        return lambda f: f.pop(key)

    def put(key, value):
        return lambda f: f.__setitem__(key, value)

    nan_kp = rec.keypoints_world.copy()
    nan_kp[3, 7, 1] = np.nan
    inf_obj = rec.object_pos.copy()
    inf_obj[5, 0] = np.inf
    zero_q = kernels.matrix_to_quat(rec.object_rot)
    zero_q[2] = 0.0
    scaled_R = rec.object_rot.copy()
    scaled_R[4] *= 1.01
    reflect_R = rec.object_rot.copy()
    reflect_R[6] = reflect_R[6] @ MIRROR
    return [
        ("missing keypoints", drop("keypoints_world"), "keypoints_world", "the field to be present"),
        ("missing object pos", drop("object_pos"), "object_pos", "the field to be present"),
        ("missing object rotation", drop("object_rot"), "object_rot/object_quat", "object_rot .* or object_quat"),
        ("both rotations", put("object_quat", zero_q), "object_rot/object_quat", "one of object_rot and object_quat"),
        ("wrong K", put("keypoints_world", rec.keypoints_world[:, :20]), "keypoints_world", r"shape \(T, 21, 3\)"),
        ("wrong T", put("object_pos", rec.object_pos[:-1]), "object_pos", f"T = {T_} frames"),
        ("one frame", put("keypoints_world", rec.keypoints_world[:1]), "keypoints_world", "T >= 2"),
        ("nan keypoint", put("keypoints_world", nan_kp), "keypoints_world", r"finite values.*\(3, 7, 1\)"),
        ("inf object", put("object_pos", inf_obj), "object_pos", "finite values"),
        ("zero quaternion", lambda f: (f.pop("object_rot"), f.__setitem__("object_quat", zero_q)), "object_quat",
         "nonzero norm.*frame 2"),
        ("non-orthonormal rotation", put("object_rot", scaled_R), "object_rot", "orthonormal.*frame \\(4,\\)"),
        ("reflection", put("object_rot", reflect_R), "object_rot", "det \\+1.*frame \\(6,\\)"),
        ("missing fps", drop("fps"), "fps", "a frame rate in the file or --fps"),
        ("zero fps", put("fps", 0.0), "fps", "a finite frame rate > 0"),
        ("negative fps", put("fps", -30.0), "fps", "a finite frame rate > 0"),
        ("wrist rot without pos", put("wrist_rot", rec.object_rot), "wrist_pos", "wrist_pos"),
        ("wrist pos without rot", put("wrist_pos", rec.object_pos), "wrist_rot/wrist_quat", "with wrist_pos"),
        ("text keypoints", put("keypoints_world", "many"), "keypoints_world", "numeric array"),
    ]


@pytest.mark.parametrize("ext", [".npz", ".json"])
def test_bad_files_name_the_file_and_the_field(tmp_path, ext):
    rec, *_ = _recording(np.random.default_rng(7))
    write = write_npz if ext == ".npz" else write_json
    for i, (name, edit, field, expected) in enumerate(_bad_cases(rec)):
        fields = _fields(rec)
        edit(fields)
        path = write(tmp_path / f"case{i}{ext}", fields)
        with pytest.raises(DataValidationError, match=rf"case{i}\{ext}: {field}: expected .*{expected}") as e:
            read_keypoint_recording(path, "mano21")
        assert e.value.field == field, name


def test_bad_csv_files(tmp_path, rng):
    rec, *_ = _recording(rng)
    good = write_csv(tmp_path / "good.csv", rec)
    with pytest.raises(DataValidationError, match=r"good\.csv: fps: expected a frame rate in the file or --fps"):
        read_keypoint_recording(good, "mano21")
    with pytest.raises(DataValidationError, match=r"good\.csv: fps \(--fps\): expected a finite frame rate > 0"):
        read_keypoint_recording(good, "mano21", fps=-1.0)
    lines = good.read_text().splitlines()

    def rewrite(name, header=lines[0], rows=lines[1:]):
        p = tmp_path / f"{name}.csv"
        p.write_text("\n".join([header, *rows]) + "\n")
        return p

    def with_cell(row, j, value):
        cells = lines[row].split(",")
        cells[j] = value
        return [*lines[1:row], ",".join(cells), *lines[row + 1:]]

    cases = {
        "unknown_col": (rewrite("unknown_col", lines[0].replace("obj_qw", "obj_qW")), "obj_qW", "only the columns"),
        "bad_kp_col": (rewrite("bad_kp_col", lines[0].replace("kp20_z", "kp20_q")), "kp20_q", "a keypoint column"),
        "missing_kp": (rewrite("missing_kp", lines[0].replace(",obj_qz", ",kp21_x")), "kp21_y",
                       "columns kp0_x .. kp21_z"),
        "text_cell": (rewrite("text_cell", rows=with_cell(1, 3, "oops")), "kp1_x", "a number, got 'oops' in row 2"),
        "short_row": (rewrite("short_row", rows=[lines[1].rsplit(",", 1)[0], *lines[2:]]), "row 2", r"\d+ cells"),
        "nan_cell": (rewrite("nan_cell", rows=with_cell(4, 0, "nan")), "keypoints_world",
                     r"finite values, got nan at index \(3, 0, 0\)"),
    }
    rec_w, *_ = _recording(rng, with_wrist=True)
    w_lines = write_csv(tmp_path / "wrist.csv", rec_w, wrist=True).read_text().splitlines()
    assert w_lines[0].endswith(",wrist_qz")
    cases["partial_group"] = (rewrite("partial_group", *[(ln.rsplit(",", 1)[0]) for ln in w_lines[:1]],
                                      rows=[ln.rsplit(",", 1)[0] for ln in w_lines[1:]]),
                              "wrist_qz", "the columns wrist_qw, wrist_qx, wrist_qy, wrist_qz together")
    for name, (path, field, expected) in cases.items():
        with pytest.raises(DataValidationError, match=rf"{name}\.csv: {field}: expected {expected}"):
            read_keypoint_recording(path, "mano21", fps=30.0)


def test_bad_extension_and_unreadable_files(tmp_path, rng):
    p = tmp_path / "rec.txt"
    p.write_text("1 2 3")
    with pytest.raises(DataValidationError, match=r"rec\.txt: file: expected a recording with extension .npz, .json, "
                                                  r".csv, got '.txt'"):
        read_keypoint_recording(p, "mano21")
    with pytest.raises(DataValidationError, match=r"missing\.npz: file: expected an existing file"):
        read_keypoint_recording(tmp_path / "missing.npz", "mano21")
    (tmp_path / "broken.npz").write_bytes(b"PK\x03\x04junk")
    with pytest.raises(DataValidationError, match=r"broken\.npz: file: expected a readable \.npz"):
        read_keypoint_recording(tmp_path / "broken.npz", "mano21")
    (tmp_path / "broken.json").write_text("{not json")
    with pytest.raises(DataValidationError, match=r"broken\.json: file: expected a JSON object"):
        read_keypoint_recording(tmp_path / "broken.json", "mano21")
    (tmp_path / "list.json").write_text("[1, 2]")
    with pytest.raises(DataValidationError, match=r"list\.json: file: expected a JSON object of fields"):
        read_keypoint_recording(tmp_path / "list.json", "mano21")
    rec, *_ = _recording(rng)
    f = write_npz(tmp_path / "k25.npz", _fields(rec))
    with pytest.raises(DataValidationError, match=r"k25\.npz: keypoints_world: expected shape \(T, 25, 3\)"):
        read_keypoint_recording(f, "dsr25")
