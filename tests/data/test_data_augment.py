from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from dsr.data.augment import augment_demos, augment_one, first_interaction_frame
from dsr.data.config import AugmentConfig, load_config
from dsr.data.demos import TASK_NAMES, canonical_start_pose, make_task_demos
from dsr.data.hand import canonical_open_hand
from dsr.data.poses import compose, invert
from dsr.reference.rotation import axis_angle_to_matrix, geodesic_angle


@pytest.fixture(scope="module")
def demos():
    return {t: make_task_demos(t, 7, seed=0) for t in TASK_NAMES}


@pytest.fixture(scope="module")
def augmented(demos):
    cfg = AugmentConfig(num_per_task=60)
    return {t: augment_demos(demos[t], cfg, seed=3) for t in ("bottle", "hammer")}


def _orthonormal(R):
    return np.abs(np.swapaxes(R, -1, -2) @ R - np.eye(3)).max() < 1e-9 and np.all(np.abs(np.linalg.det(R) - 1) < 1e-9)


def test_demos_grasp_is_rigid_and_object_rests_otherwise(demos):
    for task, ds in demos.items():
        assert len(ds) == 7
        for d in ds:
            assert d.meta.synthetic and d.meta.source == "scripted-demonstrator"
            g0, g1 = d.meta.extra["grasp_frames"]
            rel_p, rel_R = compose(*invert(d.object_pos, d.object_rot), d.wrist_pos, d.wrist_rot)
            assert np.abs(rel_p[g0:g1 + 1] - rel_p[g0]).max() < 1e-9
            assert np.abs(rel_R[g0:g1 + 1] - rel_R[g0]).max() < 1e-9
            assert np.abs(d.object_pos[:g0] - d.object_pos[0]).max() == 0
            assert np.abs(d.object_pos[g1:] - d.object_pos[-1]).max() == 0
            assert abs(d.object_pos[0, 2] - d.object_pos[-1, 2]) < 1e-9 or task == "bottle"  # back on the table
            assert first_interaction_frame(d, AugmentConfig().delta_c) <= g0
        yaws = [d.meta.extra["initial_yaw_rad"] for d in ds]
        assert np.ptp(yaws) > np.deg2rad(45)


def test_manipulation_relation_preserved_native_frames(demos):
    cfg = AugmentConfig()
    for task in TASK_NAMES:
        d = demos[task][2]
        out, p = augment_one(d, 0.4, (0.1, -0.15), 1.1, cfg, num_frames=None)
        t_c, n = p["t_c"], p["num_reach_samples"]
        R_sym = np.eye(3) if d.meta.symmetry_axis is None else axis_angle_to_matrix(d.meta.symmetry_axis * 1.1)
        o_R = out.object_rot[n:] @ R_sym.T
        rel = compose(*invert(out.object_pos[n:], o_R), out.wrist_pos[n:], out.wrist_rot[n:])
        ref = compose(*invert(d.object_pos[t_c:], d.object_rot[t_c:]), d.wrist_pos[t_c:], d.wrist_rot[t_c:])
        assert np.abs(rel[0] - ref[0]).max() < 1e-9 and np.abs(rel[1] - ref[1]).max() < 1e-9
        assert np.abs(out.keypoints[n:] - d.keypoints[t_c:]).max() < 1e-12


def test_manipulation_relation_after_resampling(demos):
    from scipy.spatial.transform import Rotation, Slerp

    cfg = AugmentConfig()
    d = demos["hammer"][0]
    out, p = augment_one(d, -0.3, (0.05, 0.1), 0.0, cfg)
    t_c, n = p["t_c"], p["num_reach_samples"]
    M = d.num_frames - t_c
    total = (p["reach_frames"] + M - 1) / d.meta.fps
    u = np.linspace(0, total, cfg.num_frames)[n:] * d.meta.fps - p["reach_frames"]
    ref_p, ref_R = compose(*invert(d.object_pos[t_c:], d.object_rot[t_c:]), d.wrist_pos[t_c:], d.wrist_rot[t_c:])
    R_ref = Slerp(np.arange(M), Rotation.from_matrix(ref_R))(np.clip(u, 0, M - 1)).as_matrix()
    P_ref = np.stack([np.interp(u, np.arange(M), ref_p[:, k]) for k in range(3)], -1)
    rel = compose(*invert(out.object_pos[n:], out.object_rot[n:]), out.wrist_pos[n:], out.wrist_rot[n:])
    assert np.abs(rel[0] - P_ref).max() < 1e-9 and np.abs(rel[1] - R_ref).max() < 1e-9


def test_invariants_of_augmented_sets(augmented):
    sp, sR = canonical_start_pose()
    h0 = canonical_open_hand()
    for task, (trajs, params) in augmented.items():
        for tr in trajs:
            assert tr.num_frames == 220
            assert np.abs(tr.wrist_pos[0] - sp).max() < 1e-12 and np.abs(tr.wrist_rot[0] - sR).max() < 1e-12
            assert np.abs(tr.keypoints[0] - h0).max() < 1e-12
            assert _orthonormal(tr.wrist_rot) and _orthonormal(tr.object_rot)
            assert np.all(np.isfinite(tr.keypoints))


def test_symmetric_rotation_keeps_axis(demos):
    cfg = AugmentConfig()
    d = demos["bottle"][1]
    a = d.meta.symmetry_axis
    base, _ = augment_one(d, 0.2, (0.0, 0.1), 0.0, cfg)
    for phi in (-2.5, 0.7, 3.0):
        out, p = augment_one(d, 0.2, (0.0, 0.1), phi, cfg)
        assert p["phi"] == phi
        assert np.abs(out.object_rot @ a - base.object_rot @ a).max() < 1e-12  # the axis in the world is unchanged
        assert np.abs(out.object_pos - base.object_pos).max() == 0 and np.array_equal(out.wrist_pos, base.wrist_pos)
        assert np.allclose(geodesic_angle(out.object_rot, base.object_rot), abs(phi))
    h, ph = augment_one(demos["hammer"][0], 0.2, (0.0, 0.1), 1.0, cfg)
    assert ph["phi"] == 0.0  # not symmetric: no rotation


def test_initial_object_poses_cover_ranges(demos, augmented):
    cfg = AugmentConfig()
    trajs, params = augmented["hammer"]
    ds = demos["hammer"]
    d = np.array([p["d"] for p in params])
    th = np.array([p["theta"] for p in params])
    # the augmented initial object pose is G o_1 of its demo
    for tr, p in zip(trajs, params):
        o1 = ds[p["demo"]].object_pos[0]
        assert np.allclose(tr.object_pos[0], o1 + p["d"], atol=1e-12)
        yaw0 = np.arctan2(ds[p["demo"]].object_rot[0, 1, 0], ds[p["demo"]].object_rot[0, 0, 0])
        yaw = np.arctan2(tr.object_rot[0, 1, 0], tr.object_rot[0, 0, 0])
        assert abs(np.angle(np.exp(1j * (yaw - yaw0 - p["theta"])))) < 1e-9
    assert np.all(np.abs(d[:, :2]) <= cfg.d_range_m) and np.all(np.abs(th) <= np.deg2rad(cfg.theta_range_deg))
    assert np.abs(d[:, :2]).max(0).min() > 0.8 * cfg.d_range_m
    assert th.min() < -0.6 * np.deg2rad(30) and th.max() > 0.6 * np.deg2rad(30)


def test_no_interaction_raises(demos):
    with pytest.raises(ValueError, match="delta_c"):
        first_interaction_frame(demos["book"][0], 1e-4)


def test_config_rejects_unknown_keys(tmp_path):
    p = tmp_path / "c.yaml"
    p.write_text("augment:\n  num_per_task: 5\n  d_range_m: 0.1\n")
    cfg = load_config(p)
    assert cfg.augment.num_per_task == 5 and cfg.augment.d_range_m == 0.1 and cfg.demos.num_per_task == 7
    p.write_text("augment:\n  num_per_taks: 5\n")
    with pytest.raises(ValueError, match="num_per_taks"):
        load_config(p)
    p.write_text("augment:\n  num_per_task: five\n")
    with pytest.raises(ValueError, match="num_per_task"):
        load_config(p)


BOWL_REGION = ((0.50, 0.23), (0.18, 0.09))  # configs/tasks/bowl.yaml, target


@settings(max_examples=6, deadline=None)
@given(seed=st.integers(0, 10_000), margin=st.sampled_from([0.0, 0.02]))
def test_goal_in_region_redraws_only_the_draws_that_leave_it(demos, seed, margin):
    cfg = AugmentConfig(num_per_task=21, num_frames=40, goal_margin_m=margin)
    free, free_params = augment_demos(demos["bowl"], replace(cfg, goal_in_region=False), seed=seed,
                                      target_region=BOWL_REGION)
    kept, params = augment_demos(demos["bowl"], cfg, seed=seed, target_region=BOWL_REGION)
    (c, h) = (np.asarray(v) for v in BOWL_REGION)
    inside = lambda tr: np.all(np.abs(tr.object_pos[-1, :2] - c) <= h - margin)
    assert all(inside(tr) for tr in kept)
    for a, b, p, fp in zip(free, kept, params, free_params):
        assert p["demo"] == fp["demo"]
        if inside(a):  # a draw that passes is the unfiltered run's draw
            assert p["redraws"] == 0 and np.array_equal(a.object_pos, b.object_pos)
        else:
            assert p["redraws"] > 0 and p["theta"] != fp["theta"]
    if margin > 0:
        assert sum(p["redraws"] > 0 for p in params) > 0  # 21 draws with theta in +/-30 deg: some leave


def test_goal_in_region_off_without_region(demos):
    cfg = AugmentConfig(num_per_task=7, num_frames=30)
    a, pa = augment_demos(demos["bowl"], cfg, seed=5)
    b, pb = augment_demos(demos["bowl"], cfg, seed=5, target_region=((0.0, 0.0), (0.0, 0.0)))
    assert all(np.array_equal(x.object_pos, y.object_pos) for x, y in zip(a, b))
    assert all(p["redraws"] == 0 for p in pa + pb)


def test_goal_in_region_errors(demos):
    cfg = AugmentConfig(num_per_task=2, num_frames=30)
    with pytest.raises(ValueError, match="target region"):  # far from every placement
        augment_demos(demos["bowl"], cfg, seed=0, target_region=((-2.0, 0.0), (0.01, 0.01)))
    for margin in (0.09, -0.01):
        with pytest.raises(ValueError, match="goal_margin_m"):
            augment_demos(demos["bowl"], replace(cfg, goal_margin_m=margin), seed=0, target_region=BOWL_REGION)
