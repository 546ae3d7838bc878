import json
import zipfile

import numpy as np
import pytest

from dsr.data.demos import make_demo
from dsr.data.features import compute_norm_stats, from_features, to_features
from dsr.data.io import DataValidationError, load_shard, load_trajectory, save_shard, save_trajectory, trajectory_to_arrays
from dsr.io_utils import atomic_save_npz


@pytest.fixture(scope="module")
def demo():
    return make_demo("bowl", 0.3, seed=1)


def test_feature_round_trip_exact(demo):
    x = to_features(demo)
    assert x.shape == (demo.num_frames, 93)
    back = from_features(x, demo.meta)
    for name in ("wrist_pos", "object_pos", "keypoints"):
        assert np.array_equal(getattr(back, name), getattr(demo, name))
    for name in ("wrist_rot", "object_rot"):
        assert np.abs(getattr(back, name) - getattr(demo, name)).max() < 1e-12
    assert np.abs(to_features(back) - x).max() < 1e-12


def test_norm_stats(demo, tmp_path):
    x = np.stack([to_features(demo)] * 2)
    st = compute_norm_stats(x)
    z = st.normalize(x)
    assert np.allclose(st.denormalize(z), x)
    assert np.all(np.abs(z.reshape(-1, 93).mean(0)) < 1e-6)
    st.save(tmp_path / "s.npz")
    assert np.array_equal(type(st).load(tmp_path / "s.npz").std, st.std)


def test_save_load_round_trip(demo, tmp_path):
    p = save_trajectory(tmp_path / "a.npz", demo)
    tr = load_trajectory(p)
    assert np.array_equal(tr.keypoints, demo.keypoints) and np.array_equal(tr.wrist_rot, demo.wrist_rot)
    assert tr.meta.synthetic and tr.meta.object_name == "bowl" and np.array_equal(tr.meta.symmetry_axis, [0, 0, 1])
    assert tr.meta.extra == json.loads(json.dumps(demo.meta.extra))
    assert [f.name for f in tmp_path.iterdir()] == ["a.npz"]


def test_shard_round_trip(demo, tmp_path):
    p = save_shard(tmp_path / "s.npz", [demo, demo], {"task": "bowl", "params": [1, 2]})
    trajs, meta = load_shard(p)
    assert len(trajs) == 2 and meta["task"] == "bowl"
    assert np.array_equal(trajs[1].object_rot, demo.object_rot)


def _malformed(demo):
    """(name, arrays or raw bytes, field the error must name)."""
    good = trajectory_to_arrays(demo)
    cases = []

    def mod(name, field, **changes):
        a = dict(good)
        for k, v in changes.items():
            if v is None:
                a.pop(k)
            else:
                a[k] = v
        cases.append((name, a, field))

    T = demo.num_frames
    for f in ("wrist_pos", "object_pos", "keypoints", "wrist_rot", "object_rot"):
        nan = good[f].copy(); nan.flat[7] = np.nan
        mod(f"nan_{f}", f, **{f: nan})
        inf = good[f].copy(); inf.flat[3] = np.inf
        mod(f"inf_{f}", f, **{f: inf})
        mod(f"shape_{f}", f, **{f: good[f][..., :-1]})
        mod(f"dtype_{f}", f, **{f: good[f].astype(np.float32)})
        mod(f"missing_{f}", f, **{f: None})
    for f in ("wrist_rot", "object_rot"):
        R = good[f].copy(); R[5] *= 1.01
        mod(f"scaled_{f}", f, **{f: R})
        R = good[f].copy(); R[9, :, 0] *= -1
        mod(f"reflection_{f}", f, **{f: R})
    mod("int_keypoints", "keypoints", keypoints=good["keypoints"].astype(np.int64))
    mod("frames_mismatch", "object_pos", object_pos=good["object_pos"][:-1])
    mod("T1", "wrist_pos", **{k: good[k][:1] for k in ("wrist_pos", "wrist_rot", "object_pos", "object_rot", "keypoints")})
    mod("layout21", "keypoint_layout", keypoint_layout=np.str_("mano21"))
    mod("keypoints21", "keypoints", keypoints=good["keypoints"][:, :21])
    mod("missing_fps", "fps", fps=None)
    mod("neg_fps", "fps", fps=np.float64(-30.0))
    mod("fps_string", "fps", fps=np.str_("30"))
    mod("missing_layout", "keypoint_layout", keypoint_layout=None)
    mod("version", "format_version", format_version=np.int64(99))
    mod("axis_not_unit", "symmetry_axis", symmetry_axis=np.array([0.0, 0.0, 2.0]))
    mod("axis_shape", "symmetry_axis", symmetry_axis=np.zeros(2))
    mod("extra_not_json", "extra_json", extra_json=np.str_("{not json"))
    mod("task_not_str", "task_text", task_text=np.int64(3))
    mod("synthetic_not_bool", "synthetic", synthetic=np.str_("yes"))
    return cases


def test_malformed_corpus(demo, tmp_path):
    cases = _malformed(demo)
    good_bytes = (tmp_path / "g.npz")
    atomic_save_npz(good_bytes, **trajectory_to_arrays(demo))
    raw = good_bytes.read_bytes()
    files = []
    for name, arrays, field in cases:
        p = tmp_path / f"{name}.npz"
        atomic_save_npz(p, **arrays)
        files.append((p, field))
    for i, cut in enumerate((10, len(raw) // 3, len(raw) - 30)):
        p = tmp_path / f"truncated_{i}.npz"
        p.write_bytes(raw[:cut])
        files.append((p, None))
    p = tmp_path / "not_npz.npz"; p.write_text("hello"); files.append((p, "file"))
    p = tmp_path / "npy.npz"; np.save(open(p, "wb"), np.zeros(3)); files.append((p, "file"))
    assert len(files) >= 30
    before = sorted(tmp_path.iterdir())
    for p, field in files:
        with pytest.raises(DataValidationError) as e:
            load_trajectory(p)
        msg = str(e.value)
        assert str(p) in msg and "expected" in msg, msg
        if field is not None:
            assert e.value.field == field, (p.name, msg)
    assert sorted(tmp_path.iterdir()) == before


def test_invalid_trajectory_writes_nothing(demo, tmp_path):
    from dataclasses import replace

    bad = [replace(demo, wrist_pos=np.full_like(demo.wrist_pos, np.nan)),
           replace(demo, object_rot=demo.object_rot * 2),
           replace(demo, keypoints=demo.keypoints[:, :21]),
           replace(demo, wrist_pos=demo.wrist_pos[:1], wrist_rot=demo.wrist_rot[:1], object_pos=demo.object_pos[:1],
                   object_rot=demo.object_rot[:1], keypoints=demo.keypoints[:1]),
           replace(demo, keypoints=demo.keypoints.astype(np.float32))]
    for i, tr in enumerate(bad):
        with pytest.raises(DataValidationError, match=f"x{i}.npz"):
            save_trajectory(tmp_path / f"x{i}.npz", tr)
        with pytest.raises(DataValidationError):
            save_shard(tmp_path / f"s{i}.npz", [demo, tr], {})
    assert list(tmp_path.iterdir()) == []
