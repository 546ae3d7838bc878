"""The reference samplers (dsr.references): resampling to the policy rate, demonstrations and shards as
references, a bank's object placed at its o0, and the re-anchoring of a drifted sample."""
from __future__ import annotations

import numpy as np
import pytest

from dsr.references import DataSampler, to_policy_rate
from dsr.rl.config import load_rl_config
from tests.conftest import tiny_rl_config as _tiny


def test_references_are_resampled_to_the_policy_rate():
    s = DataSampler("bowl", 0.05)
    from dsr.data.demos import make_task_demos

    demo = make_task_demos("bowl")[0]
    duration = (demo.num_frames - 1) / demo.meta.fps
    assert s.features[0].shape[0] == int(np.floor(duration * 20 + 1e-9)) + 1
    x = np.stack([s.features[0]] * 2)
    same = to_policy_rate(x, 20.0, 0.05)
    assert same is x or np.array_equal(same, x)
    half = to_policy_rate(x, 20.0, 0.1)
    np.testing.assert_allclose(half[:, 1, :3], x[:, 2, :3], atol=1e-12)  # frame 1 at 10 Hz = frame 2 at 20 Hz
    refs = s(np.arange(3), np.random.default_rng(0))
    assert len(refs) == 3 and all(r.shape[1] == 93 for r in refs)


def test_the_demonstrations_are_data_not_the_run_seed_and_shards_load(tmp_path):
    from dsr.data.augment import augment_demos
    from dsr.data.config import AugmentConfig
    from dsr.data.demos import make_task_demos
    from dsr.data.io import save_shard, save_trajectory
    from dsr.references import make_reference_sampler

    def features(**cfg):
        return make_reference_sampler(load_rl_config("tiny", **cfg), policy_dt=0.05).features

    base = features(seed=0, references={"source": "data"})
    same = features(seed=3, references={"source": "data"})  # another run seed: the same demonstrations
    assert len(base) == len(same) and all(np.array_equal(a, b) for a, b in zip(base, same))
    other = features(seed=0, references={"source": "data", "demo_seed": 1})
    assert not any(a.shape == b.shape and np.allclose(a, b) for a, b in zip(base, other))
    # a folder of single-trajectory files and of shards (dsr data augment) is read whole
    demos = make_task_demos("bowl")
    save_trajectory(tmp_path / "bowl_single.npz", demos[0])
    augmented, _ = augment_demos(demos, AugmentConfig(num_per_task=5, d_range_m=0.05, num_frames=60), seed=0)
    save_shard(tmp_path / "bowl_000.npz", augmented, {"tasks": ["bowl"]})
    folder = DataSampler("bowl", 0.05, tmp_path)
    assert len(folder) == 6  # sorted: the shard bowl_000 (5), then bowl_single
    from dsr.data.features import to_features
    from dsr.data.poses import resample_trajectory

    for got, tr in zip(folder.features[:5], augmented):
        np.testing.assert_allclose(got, to_features(resample_trajectory(tr, fps=20.0)), atol=1e-9)
    np.testing.assert_allclose(folder.features[5], base[0], atol=1e-9)
    (tmp_path / "bowl_zz.npz").write_bytes(b"not a zip")
    from dsr.data.io import DataValidationError

    with pytest.raises(DataValidationError, match="bowl_zz.npz.*readable .npz"):
        DataSampler("bowl", 0.05, tmp_path)


def test_bank_sampler_places_the_object_at_o0(tmp_path):
    from dsr.io_utils import atomic_save_npz
    from dsr.references import BankSampler
    from dsr.rl.train import make_env

    demos = DataSampler("bowl", 1 / 30.0).features[:3]  # 30 fps, as the prior's output
    feats = np.stack([d[:min(len(x) for x in demos)] for d in demos])
    from dsr.references import initial_o0

    o0 = initial_o0("bowl", np.random.default_rng(1), 3)  # differs from the features' first frames
    atomic_save_npz(tmp_path / "bank.npz", o0=o0, features=feats, fps=np.float64(30.0))
    bank = BankSampler(tmp_path / "bank.npz", 0.05)
    assert len(bank) == 3 and bank.features.shape[1] < feats.shape[1]
    cfg = _tiny(references={"source": "bank", "bank": str(tmp_path / "bank.npz")})
    env, vec = make_env(cfg)
    qpos = env.backend.qpos()[:, env.layout.object_qpos_adr[:3]]
    np.testing.assert_allclose(qpos, env.refs.object_pos[:, 0], atol=1e-12)
    # placed at the pose the prior was conditioned on (o0), the reference's later frames untouched
    assert all(np.min(np.abs(o0[:, :3] - p).max(axis=1)) < 1e-12 for p in qpos)
    np.testing.assert_array_equal(bank.features[:, 1:], to_policy_rate(feats, 30.0, 0.05)[:, 1:])
    env.close()


def _rigid(x, R, p, frames):
    """Features x (T, 93) with the wrist and object poses of ``frames`` moved by the world transform (R, p)."""
    from dsr import kernels
    from dsr.data.features import FEATURE_SLICES as FS

    y = x.copy()
    for k in ("wrist", "object"):
        rot = kernels.rot6d_to_matrix(np.ascontiguousarray(x[frames, FS[f"{k}_rot6d"]]))
        y[frames, FS[f"{k}_pos"]] = x[frames, FS[f"{k}_pos"]] @ R.T + p
        y[frames, FS[f"{k}_rot6d"]] = kernels.matrix_to_rot6d(np.ascontiguousarray(R @ rot))
    return y


def test_anchor_to_rest_undoes_a_rigid_drift_of_the_sample_from_the_hand_arrival_on():
    from hypothesis import given, settings
    from hypothesis import strategies as st

    from dsr import kernels
    from dsr.references import anchor_to_rest, task_object_radius

    demo = DataSampler("bowl", 0.05).features[0]
    radius = task_object_radius("bowl")
    unchanged = anchor_to_rest(demo[None], radius)[0]  # the demo's object rests until the grasp
    np.testing.assert_allclose(unchanged[25:], demo[25:], atol=1e-9)

    @settings(max_examples=15, deadline=None)
    @given(st.lists(st.floats(-0.05, 0.05), min_size=3, max_size=3), st.floats(-0.3, 0.3))
    def check(shift, yaw):
        R = kernels.axis_angle_to_matrix(np.array([[0.0, 0.0, yaw]]))[0]
        p = np.array(shift) + demo[0, 9:12] - R @ demo[0, 9:12]
        drifted = _rigid(demo, R, p, slice(1, None))  # frame 0 stays at o0, as the samplers set it
        fixed = anchor_to_rest(drifted[None], radius)[0]
        from dsr.data.features import FEATURE_SLICES as FS
        from dsr.sim.reference import FINGERTIP_KEYPOINTS

        rot = kernels.rot6d_to_matrix(np.ascontiguousarray(demo[:, FS["wrist_rot6d"]]))
        tips = np.einsum("tij,tkj->tki", rot, demo[:, FS["keypoints"]].reshape(-1, 25, 3)[:, FINGERTIP_KEYPOINTS])
        tips += demo[:, None, FS["wrist_pos"]]
        t_a = int(np.argmax(np.linalg.norm(tips - demo[:, None, FS["object_pos"]], axis=2).min(1) < radius + 0.05))
        np.testing.assert_allclose(fixed[t_a:], demo[t_a:], atol=1e-9)  # the sample's grasp onto the real object
        np.testing.assert_allclose(fixed[:t_a + 1, FS["object_pos"]], demo[:t_a + 1, FS["object_pos"]], atol=1e-12)
        np.testing.assert_array_equal(fixed[:, FS["keypoints"]], drifted[:, FS["keypoints"]])

    check()
    with pytest.raises(ValueError, match="features"):
        anchor_to_rest(demo, radius)


def test_bank_sample_at_moves_the_nearest_entry_rigidly_onto_the_pose(tmp_path):
    from dsr import kernels
    from dsr.data.features import FEATURE_SLICES as FS
    from dsr.io_utils import atomic_save_npz
    from dsr.references import BankSampler, initial_o0

    demos = DataSampler("bowl", 1 / 30.0).features[:3]
    feats = np.stack([d[:min(len(x) for x in demos)] for d in demos])
    o0 = initial_o0("bowl", np.random.default_rng(1), 3)
    atomic_save_npz(tmp_path / "bank.npz", o0=o0, features=feats, fps=np.float64(30.0))
    bank = BankSampler(tmp_path / "bank.npz", 0.05)
    asked = o0[[2, 0]].copy()
    asked[:, :2] += [[0.03, -0.02], [-0.01, 0.04]]
    asked[:, 3:] = kernels.matrix_to_rot6d(kernels.axis_angle_to_matrix(np.array([[0, 0, 0.1], [0, 0, -0.2]]))
                                           @ kernels.rot6d_to_matrix(np.ascontiguousarray(asked[:, 3:])))
    x = bank.sample_at(asked)
    assert x.shape == (2,) + bank.features.shape[1:]
    np.testing.assert_allclose(x[:, 0, FS["object_pos"]], asked[:, :3], atol=1e-12)
    np.testing.assert_allclose(x[:, 0, FS["object_rot6d"]], asked[:, 3:], atol=1e-12)
    # rigid: the wrist-object distance of every frame is the nearest entry's (entries 2 and 0)
    dist = lambda f: np.linalg.norm(f[..., FS["wrist_pos"]] - f[..., FS["object_pos"]], axis=-1)  # noqa: E731
    np.testing.assert_allclose(dist(x), dist(bank.features[[2, 0]]), atol=1e-12)
    np.testing.assert_array_equal(x[..., FS["keypoints"]], bank.features[[2, 0]][..., FS["keypoints"]])
