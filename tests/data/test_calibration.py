"""Glove-to-wrist-cube calibration (App. A.1): synthetic samples with a known T_S_to_W."""
import json

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st
from scipy.optimize import least_squares
from scipy.spatial.transform import Rotation

from dsr.data.calibration import (
    CalibrationSamples,
    calibrate,
    calibrate_samples,
    huber_cost,
    invert_transform,
    kabsch,
    load_calibration,
    load_samples,
    make_transform,
    points_in_wrist_cube,
    save_calibration,
    save_samples_json,
)
from dsr.kernels import geodesic_angle
from tests.conftest import random_rotations

NOISE_M = 0.0005  # camera-point noise, per axis [m]
OUTLIER_FRACTION = 0.2


def synth_samples(seed, n=30, noise=NOISE_M, outlier_fraction=OUTLIER_FRACTION):
    """Samples from a known T_S_to_W: fingertips in a hand-sized box of S, random cube poses in C, camera noise,
    and gross outliers (2-8 cm, random directions) on ``outlier_fraction`` of the camera points."""
    rng = np.random.default_rng(seed)
    T_S_to_W = make_transform(random_rotations(rng, 1)[0], rng.uniform(-0.05, 0.05, 3))
    p_S = rng.uniform([-0.06, -0.06, 0.05], [0.06, 0.06, 0.20], (n, 3))
    T_W_to_C = make_transform(random_rotations(rng, n), rng.uniform([-0.3, -0.3, 0.4], [0.3, 0.3, 0.9], (n, 3)))
    p_W = p_S @ T_S_to_W[:3, :3].T + T_S_to_W[:3, 3]
    p_C = np.einsum("nij,nj->ni", T_W_to_C[:, :3, :3], p_W) + T_W_to_C[:, :3, 3]
    p_C += rng.normal(scale=noise, size=p_C.shape)
    outliers = rng.choice(n, int(round(outlier_fraction * n)), replace=False)
    direction = rng.normal(size=(outliers.size, 3))
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    p_C[outliers] += direction * rng.uniform(0.02, 0.08, (outliers.size, 1))
    return CalibrationSamples.validated(p_S, p_C, T_W_to_C), T_S_to_W, np.sort(outliers)


def errors(result, T_true):
    """(rotation error [deg], translation error [mm])."""
    rot = np.degrees(geodesic_angle(result.R_S_to_W, T_true[:3, :3]))
    return float(rot), float(1000 * np.linalg.norm(result.t_S_to_W - T_true[:3, 3]))


def test_points_in_wrist_cube_inverts_the_cube_pose(rng):
    T = make_transform(random_rotations(rng, 7), rng.normal(size=(7, 3)))
    p_W = rng.normal(size=(7, 3))
    p_C = np.einsum("nij,nj->ni", T[:, :3, :3], p_W) + T[:, :3, 3]
    np.testing.assert_allclose(points_in_wrist_cube(p_C, T), p_W, atol=1e-12)
    np.testing.assert_allclose(invert_transform(T) @ T, np.broadcast_to(np.eye(4), T.shape), atol=1e-12)


def test_exact_data_is_recovered_by_every_method(rng):
    samples, T_true, _ = synth_samples(3, noise=0.0, outlier_fraction=0.0)
    for method in ("svd", "huber", "robust"):
        res = calibrate_samples(samples, method=method)
        np.testing.assert_allclose(res.T_S_to_W, T_true, atol=1e-10)
        assert res.rmse_all < 1e-10 and res.inliers.all()


def test_kabsch_handles_the_reflection_case(rng):
    # Mirrored, near-planar targets: the unconstrained SVD optimum is a reflection (checked), Kabsch must
    # still return a proper rotation.
    p_src = rng.normal(size=(20, 3)) * [0.1, 0.1, 0.001]
    p_dst = p_src * [1.0, 1.0, -1.0]
    H = (p_src - p_src.mean(0)).T @ (p_dst - p_dst.mean(0))
    U, _, Vt = np.linalg.svd(H)
    assert np.linalg.det(Vt.T @ U.T) < 0
    R, _ = kabsch(p_src, p_dst)
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
    assert np.linalg.det(R) == pytest.approx(1.0)


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), n=st.integers(3, 40))
def test_kabsch_recovers_any_rigid_transform(seed, n):
    rng = np.random.default_rng(seed)
    R_true = random_rotations(rng, 1)[0]
    t_true = rng.normal(size=3)
    p_src = rng.normal(size=(n, 3))
    R, t = kabsch(p_src, p_src @ R_true.T + t_true, rng.uniform(0.1, 1.0, n))
    np.testing.assert_allclose(R, R_true, atol=1e-9)
    np.testing.assert_allclose(t, t_true, atol=1e-9)


def test_robust_beats_huber_only_and_svd_only_with_20_percent_outliers(capsys):
    per_method = {"robust": [], "huber": [], "svd": []}
    for seed in range(20):
        samples, T_true, outliers = synth_samples(seed)
        for method in per_method:
            res = calibrate_samples(samples, method=method)
            per_method[method].append(errors(res, T_true))
            if method == "robust":
                np.testing.assert_array_equal(np.flatnonzero(~res.inliers), outliers)
                assert res.rmse_inliers < 3 * NOISE_M
    err = {m: np.array(v) for m, v in per_method.items()}
    with capsys.disabled():
        for m, e in err.items():
            print(f"\n  {m:6s} rot mean {e[:, 0].mean():.3f} max {e[:, 0].max():.3f} deg, "
                  f"trans mean {e[:, 1].mean():.3f} max {e[:, 1].max():.3f} mm", end="")
        print()
    assert err["robust"][:, 0].max() < 0.5 and err["robust"][:, 1].max() < 2.0
    # Huber alone keeps a bounded but nonzero pull from each outlier; SVD alone is pulled freely.
    assert err["robust"].mean(axis=0)[0] < 0.7 * err["huber"].mean(axis=0)[0]
    assert err["robust"].mean(axis=0)[1] < 0.7 * err["huber"].mean(axis=0)[1]
    assert np.all(err["huber"].mean(axis=0) < 0.3 * err["svd"].mean(axis=0))
    assert err["svd"][:, 0].max() > 0.5 and err["svd"][:, 1].max() > 2.0


def test_irls_reaches_the_huber_optimum_found_by_scipy():
    samples, _, _ = synth_samples(7, outlier_fraction=0.0, noise=0.002)
    p_W = points_in_wrist_cube(samples.p_C, samples.T_W_to_C)
    delta = 0.002
    res = calibrate(samples.p_S, p_W, method="huber", huber_delta=delta)
    assert res.details["irls_converged"]

    def residuals(x):
        R = Rotation.from_rotvec(x[:3]).as_matrix()
        return np.linalg.norm(p_W - (samples.p_S @ R.T + x[3:]), axis=1)

    x_irls = np.concatenate([Rotation.from_matrix(res.R_S_to_W).as_rotvec(), res.t_S_to_W])
    tight = dict(loss="huber", f_scale=delta, xtol=1e-15, ftol=1e-15, gtol=1e-15, max_nfev=20000)
    # Started at the IRLS answer, scipy's trust-region solver finds no better point: it is stationary ...
    stay = least_squares(residuals, x_irls, **tight)
    np.testing.assert_allclose(stay.x, x_irls, atol=1e-8)
    # ... and started elsewhere, scipy ends no lower than IRLS, and near it.
    moved = least_squares(residuals, x_irls + np.r_[0.01, -0.01, 0.01, 0.002, -0.002, 0.002], **tight)
    assert huber_cost(residuals(x_irls), delta) <= huber_cost(moved.fun, delta) + 1e-15
    assert geodesic_angle(res.R_S_to_W, Rotation.from_rotvec(moved.x[:3]).as_matrix()) < 1e-4
    np.testing.assert_allclose(res.t_S_to_W, moved.x[3:], atol=1e-5)


@pytest.mark.parametrize("n", [0, 1, 2])
def test_fewer_than_three_samples_is_an_error(n, rng):
    with pytest.raises(ValueError, match="at least 3 samples"):
        calibrate(rng.normal(size=(n, 3)), rng.normal(size=(n, 3)))


def test_collinear_points_are_an_error(rng):
    p_S = np.outer(np.linspace(0, 0.1, 10), [1.0, 2.0, 3.0])
    with pytest.raises(ValueError, match="source \\(p_S\\) points are collinear"):
        calibrate(p_S, p_S + 0.01)
    with pytest.raises(ValueError, match="collinear or coincident"):
        calibrate(np.zeros((5, 3)), rng.normal(size=(5, 3)))


def test_nan_is_an_error(rng):
    p = rng.normal(size=(10, 3))
    q = p.copy()
    q[4, 1] = np.nan
    with pytest.raises(ValueError, match="target \\(p_W\\) points contain NaN.*row 4"):
        calibrate(p, q)
    with pytest.raises(ValueError, match="'p_C': contains NaN"):
        CalibrationSamples.validated(p, q, np.broadcast_to(np.eye(4), (10, 4, 4)))


def test_rejection_leaving_too_few_samples_is_an_error():
    samples, _, _ = synth_samples(1, outlier_fraction=0.0, noise=0.01)
    with pytest.raises(ValueError, match="outlier rejection kept"):
        calibrate_samples(samples, outlier_threshold=1e-6, outlier_scale=0.0)


def test_bad_parameters_are_errors(rng):
    p = rng.normal(size=(10, 3))
    with pytest.raises(ValueError, match="method"):
        calibrate(p, p, method="ransac")
    with pytest.raises(ValueError, match="huber_delta"):
        calibrate(p, p, huber_delta=0.0)
    with pytest.raises(ValueError, match="outlier_threshold"):
        calibrate(p, p, outlier_threshold=-1.0)


def test_sample_files_round_trip_and_name_bad_fields(tmp_path):
    samples, T_true, _ = synth_samples(2)
    json_path = save_samples_json(tmp_path / "s.json", samples)
    loaded = load_samples(json_path)
    np.testing.assert_array_equal(loaded.T_W_to_C, samples.T_W_to_C)
    np.savez(tmp_path / "s.npz", p_S=samples.p_S, p_C=samples.p_C, T_W_to_C=samples.T_W_to_C)
    np.testing.assert_array_equal(load_samples(tmp_path / "s.npz").p_C, samples.p_C)

    np.savez(tmp_path / "bad.npz", p_S=samples.p_S, p_C=samples.p_C[:, :2], T_W_to_C=samples.T_W_to_C)
    with pytest.raises(ValueError, match=r"bad.npz: field 'p_C': expected shape \(30, 3\), got \(30, 2\)"):
        load_samples(tmp_path / "bad.npz")
    np.savez(tmp_path / "missing.npz", p_S=samples.p_S, p_C=samples.p_C)
    with pytest.raises(ValueError, match="missing.npz: field 'T_W_to_C' is missing"):
        load_samples(tmp_path / "missing.npz")
    not_rigid = samples.T_W_to_C.copy()
    not_rigid[5, :3, :3] *= 1.1
    np.savez(tmp_path / "scaled.npz", p_S=samples.p_S, p_C=samples.p_C, T_W_to_C=not_rigid)
    with pytest.raises(ValueError, match=r"scaled.npz: field 'T_W_to_C': entry \(5,\) is not a rigid transform"):
        load_samples(tmp_path / "scaled.npz")
    doc = json.loads(json_path.read_text())
    del doc["samples"][3]["p_S"]
    (tmp_path / "bad.json").write_text(json.dumps(doc))
    with pytest.raises(ValueError, match=r"bad.json: field 'samples\[3\].p_S' is missing"):
        load_samples(tmp_path / "bad.json")


def test_calibration_file_holds_transform_and_report(tmp_path):
    samples, T_true, outliers = synth_samples(4)
    res = calibrate_samples(samples)
    path = save_calibration(tmp_path / "calib.json", res)
    np.testing.assert_allclose(load_calibration(path), res.T_S_to_W, atol=0)
    report = json.loads(path.read_text())["report"]
    assert report["outlier_indices"] == outliers.tolist()
    assert report["rmse_inliers_m"] == pytest.approx(res.rmse_inliers)
    assert sorted(tmp_path.iterdir()) == [path]  # no temporary file left behind


def test_cli_calibrate(tmp_path, capsys):
    from dsr.cli import main

    samples, T_true, _ = synth_samples(5)
    save_samples_json(tmp_path / "s.json", samples)
    assert main(["data", "calibrate", "--samples", str(tmp_path / "s.json"), "--out", str(tmp_path / "c.json")]) == 0
    T = load_calibration(tmp_path / "c.json")
    assert np.degrees(geodesic_angle(T[:3, :3], T_true[:3, :3])) < 0.5
    assert "24/30 inliers" in capsys.readouterr().out
    np.savez(tmp_path / "two.npz", p_S=samples.p_S[:2], p_C=samples.p_C[:2], T_W_to_C=samples.T_W_to_C[:2])
    assert main(["data", "calibrate", "--samples", str(tmp_path / "two.npz"), "--out", str(tmp_path / "x.json")]) == 2
    assert "at least 3 samples" in capsys.readouterr().err
    assert not (tmp_path / "x.json").exists()
