"""The fidelity report's metrics on cases with known answers, the demonstration fingerprint, the trained-range
warning, the smooth decoder's basis, and the report end to end on a tiny prior."""
import json

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from dsr.cli import main  # noqa: E402
from dsr.data.features import FEATURE_SLICES as FS  # noqa: E402
from dsr.evaluation.prior_fidelity import (PCABaseline, extrapolation_offsets, nearest_distances,  # noqa: E402
                                           physical_errors)
from dsr.prior.fingerprint import compare_fingerprints, demo_fingerprint, demo_signatures  # noqa: E402
from dsr.prior.nn import bspline_basis  # noqa: E402


def test_pca_reconstructs_a_rank_16_set_exactly_and_not_a_rank_17_one(rng):
    basis = rng.normal(size=(16, 10 * 7))
    x = (rng.normal(size=(60, 16)) @ basis + rng.normal(size=10 * 7)).reshape(60, 10, 7)
    pca = PCABaseline.fit(x[:40], 16)
    np.testing.assert_allclose(pca.reconstruct(x[40:]), x[40:], atol=1e-9)
    y = x + 0.1 * rng.normal(size=(60, 1, 1)) * rng.normal(size=(1, 10, 7))
    assert np.abs(PCABaseline.fit(y[:40], 16).reconstruct(y[40:]) - y[40:]).max() > 1e-3
    with pytest.raises(ValueError, match="components"):
        PCABaseline.fit(x[:5], 16)


def test_nearest_distance_is_the_rms_offset_to_the_closest_reference(rng):
    ref = rng.normal(size=(30, 5, 4))
    q = ref[[3, 7]] + np.array([0.0, 0.25])[:, None, None]
    np.testing.assert_allclose(nearest_distances(q, ref, chunk=1), [0.0, 0.25], atol=1e-7)


def _features(n=3, T=20, rng=None):
    from dsr import kernels

    rng = rng or np.random.default_rng(0)
    x = np.zeros((n, T, 93))
    x[:, :, FS["wrist_pos"]] = rng.normal(size=(n, T, 3))
    x[:, :, FS["object_pos"]] = rng.normal(size=(n, T, 3))
    R = kernels.axis_angle_to_matrix(rng.normal(size=(n * T, 3)))
    x[:, :, FS["wrist_rot6d"]] = kernels.matrix_to_rot6d(R).reshape(n, T, 6)
    x[:, :, FS["object_rot6d"]] = kernels.matrix_to_rot6d(R).reshape(n, T, 6)
    x[:, :, FS["keypoints"]] = rng.normal(size=(n, T, 75))
    return x, R


def test_physical_errors_of_known_offsets():
    from dsr import kernels
    from dsr.data.hand import FINGERTIP_KEYPOINTS

    x, R = _features()
    e0 = physical_errors(x, x)
    assert all(v == pytest.approx(0.0, abs=1e-6) for v in e0.values())
    y = x.copy()
    y[:, :, FS["wrist_pos"]] += [0.003, 0.0, 0.004]  # 5 mm
    kp = y[:, :, FS["keypoints"]].reshape(3, 20, 25, 3)
    kp[:, :, FINGERTIP_KEYPOINTS, 2] += 0.002
    y[:, :, FS["keypoints"]] = kp.reshape(3, 20, 75)
    R10 = kernels.axis_angle_to_matrix(np.array([[0.0, 0.0, np.deg2rad(10.0)]]))[0]
    y[:, :, FS["object_rot6d"]] = kernels.matrix_to_rot6d(np.ascontiguousarray(R @ R10)).reshape(3, 20, 6)
    e = physical_errors(x, y)
    assert e["wrist_pos_mm"] == pytest.approx(5.0) and e["fingertip_mm"] == pytest.approx(2.0)
    assert e["object_rot_deg"] == pytest.approx(10.0, abs=1e-4) and e["wrist_rot_deg"] == pytest.approx(0.0, abs=1e-5)
    assert e["object_pos_mm"] == pytest.approx(0.0)


def test_bspline_basis_is_a_clamped_partition_of_unity_that_reproduces_cubics():
    B = bspline_basis(220, 44).double().numpy()
    assert B.shape == (220, 44) and np.all(B >= 0)
    np.testing.assert_allclose(B.sum(1), 1.0, atol=1e-6)
    np.testing.assert_allclose(B[0], np.eye(44)[0], atol=1e-7)
    np.testing.assert_allclose(B[-1], np.eye(44)[-1], atol=1e-7)
    t = np.linspace(0.0, 1.0, 220)
    cubic = 2.0 - t + 3.0 * t ** 2 - 5.0 * t ** 3
    fit = B @ np.linalg.lstsq(B, cubic, rcond=None)[0]
    np.testing.assert_allclose(fit, cubic, atol=1e-5)
    # a white-noise trajectory is not in its span: the projection removes most of it
    noise = np.random.default_rng(0).normal(size=220)
    assert np.var(B @ np.linalg.lstsq(B, noise, rcond=None)[0]) < 0.35 * np.var(noise)
    with pytest.raises(ValueError, match="num_control"):
        bspline_basis(220, 3)


def test_extrapolation_offsets_lie_outside_the_trained_box():
    off = extrapolation_offsets(0.20, 30.0, 0.30, 45.0, 0.05, 15.0)
    assert len(off) == 13 * 13 * 7 - 9 * 9 * 5
    outside = (np.abs(off[:, :2]) > 0.20 + 1e-9).any(1) | (np.abs(off[:, 2]) > np.deg2rad(30.0) + 1e-9)
    assert outside.all()


@pytest.fixture(scope="module")
def two_demo_sets(tmp_path_factory):
    """The same task augmented from two demonstration sets (seeds 0 and 1): {seed: data root}."""
    roots = {}
    for seed in (0, 1):
        root = tmp_path_factory.mktemp(f"demos{seed}")
        assert main(["data", "demos", "--out", str(root), "--task", "hammer", "--seed", str(seed)]) == 0
        assert main(["data", "augment", "--out", str(root), "--task", "hammer", "--num-per-task", "21",
                     "--seed", str(seed)]) == 0
        roots[seed] = root
    return roots


def test_demo_signatures_identify_the_demonstrations_whatever_the_augmentation(two_demo_sets, tmp_path):
    from dsr.prior.dataset import load_augmented

    a = load_augmented(two_demo_sets[0])
    sigs = demo_signatures(a.x, a.tasks)
    assert list(sigs) == ["hammer"] and len(sigs["hammer"]) == 7  # 21 draws, round robin over 7 demonstrations
    root = tmp_path / "again"
    root.mkdir()
    (root / "demos").symlink_to(two_demo_sets[0] / "demos")
    assert main(["data", "augment", "--out", str(root), "--task", "hammer", "--num-per-task", "7", "--seed", "5"]) == 0
    again = load_augmented(root)
    assert demo_signatures(again.x, again.tasks) == sigs  # other draws, same demonstrations
    fp = demo_fingerprint(a.x, a.tasks)
    assert compare_fingerprints(fp, sigs)["same_demonstrations"]
    other = load_augmented(two_demo_sets[1])
    cmp = compare_fingerprints(fp, demo_signatures(other.x, other.tasks))
    assert not cmp["same_demonstrations"] and cmp["foreign"] == {"hammer": 7}
    assert not compare_fingerprints(None, sigs)["known"]


TINY = {"profile": "tiny", "model": {"d_model": 32, "num_heads": 4, "num_layers": 1, "frame_patch": 5,
                                     "decoder": "bspline", "control_points": 22},
        "train": {"epochs": 1, "batch_size": 8, "checkpoint_every": 1, "val_fraction": 0.2}, "sample": {"steps": 2}}


@pytest.fixture(scope="module")
def tiny_prior(two_demo_sets, tmp_path_factory):
    from dsr.prior.config import config_from_dict
    from dsr.prior.dataset import load_augmented
    from dsr.prior.train import train_method

    data = load_augmented(two_demo_sets[0])
    rng = np.random.default_rng(0)
    e = rng.normal(size=384).astype(np.float32)
    table = {data.texts[0]: e / np.linalg.norm(e)}
    out = tmp_path_factory.mktemp("tinyprior")
    return train_method("mmfp", config_from_dict(TINY), data, out, table, progress=False, tensorboard=False)


def test_checkpoint_records_its_demonstrations_and_o0_range_and_warns_outside_it(tiny_prior, two_demo_sets):
    import warnings

    from dsr.prior.api import ExtrapolationWarning, Prior
    from dsr.prior.dataset import load_augmented

    prior = Prior.load(tiny_prior)
    data = load_augmented(two_demo_sets[0])
    assert prior.ckpt["demo_fingerprint"] == demo_fingerprint(data.x, data.tasks)
    text = data.texts[0]
    box = prior.ckpt["o0_range"][text]
    inside = data.o0[prior.ckpt["split"]["train"][:3]]
    with warnings.catch_warnings():
        warnings.simplefilter("error", ExtrapolationWarning)
        x = prior.sample(text, inside)
    assert x.shape == (3, 220, 93) and np.isfinite(x).all()
    far = inside.copy()
    far[0, 0] = box["xy_max"][0] + 0.15
    with pytest.warns(ExtrapolationWarning, match=r"1 of 3 initial object positions lie outside the trained range .*\(x in \["):
        prior.sample(text, far)


def test_fidelity_cli_end_to_end_on_a_tiny_prior(tiny_prior, two_demo_sets, tmp_path, capsys):
    from dsr.assets import find

    out = tmp_path / "fid"
    teacher = find("teacher", "hammer")
    assert main(["prior", "fidelity", str(tiny_prior), "--data", str(two_demo_sets[0]), "--train-data",
                 str(two_demo_sets[0]), "--out", str(out), "--num-envs", "2", "--teacher", f"hammer={teacher}",
                 "--grid-xy-step-cm", "10", "--grid-yaw-step-deg", "15"]) == 0
    rec = json.loads((out / "fidelity.json").read_text())
    feas = rec["feasibility"]["hammer"]
    assert set(feas) == {"kinematic_retargeting", "teacher"} and feas["teacher"]["checkpoint"] == str(teacher)
    for cell in feas.values():
        assert cell["prior"]["episodes"] == cell["data"]["episodes"] == 2
        assert 0.0 <= cell["prior"]["sr"] <= 1.0 and 0.0 <= cell["data"]["sr"] <= 1.0
    assert (out / "banks" / "prior_hammer.npz").is_file()
    assert rec["fingerprint"]["same_demonstrations"]
    assert set(rec["reconstruction"]) == {"model", "pca16", "bspline22_projection"}
    for row in rec["reconstruction"].values():
        assert np.isfinite(row["overall"]["nmse"]) and set(row["per_task"]) == {"hammer"}
    # x, y in 10 cm steps over +/-20 cm, yaw in 15 deg steps over +/-30 deg; the shell: +/-30 cm, +/-45 deg
    assert rec["table1"]["mmfp"]["n"] == 5 * 5 * 5 and rec["extrapolation"]["mmfp"]["n"] == 7 * 7 * 7 - 5 * 5 * 5
    assert rec["validity"]["data"]["overall"] == 1.0  # augmentation keeps every draw valid
    assert rec["memorization"]["mmfp"]["heldout_to_train_median"] == pytest.approx(0.0, abs=1e-6)  # same data
    assert "smoothness" in rec and rec["smoothness"]["mmfp"]["overall"]["trans_ratio"] > 0
    md = (out / "fidelity.md").read_text()
    assert "## Reconstruction" in md and "fingerprint match" in md
    assert f"--teacher hammer={teacher}" in md  # the regenerate line names the teachers it ran
    assert (out / "prior_fig3_trajectories.png").is_file() and (out / "prior_fig8_latent.png").is_file()
    # held-out data from other demonstrations is flagged in the report
    other = tmp_path / "fid_other"
    assert main(["prior", "fidelity", str(tiny_prior), "--data", str(two_demo_sets[1]), "--out", str(other),
                 "--no-feasibility", "--grid-xy-step-cm", "20", "--grid-yaw-step-deg", "30"]) == 0
    assert "other demonstrations" in (other / "fidelity.md").read_text()
    assert "--no-feasibility --out DIR" in (other / "fidelity.md").read_text()
    assert "WARNING" in capsys.readouterr().out


def test_the_signal_is_scored_against_the_noise_free_twin_and_a_foreign_twin_is_refused(tiny_prior, two_demo_sets,
                                                                                         tmp_path):
    from dsr.prior.api import Prior
    from dsr.prior.dataset import load_augmented

    twin = tmp_path / "twin"
    assert main(["data", "demos", "--out", str(twin), "--task", "hammer", "--seed", "0", "--profile", "noise_free"]) == 0
    assert main(["data", "augment", "--out", str(twin), "--task", "hammer", "--num-per-task", "21", "--seed", "0",
                 "--profile", "noise_free"]) == 0
    out = tmp_path / "fid"
    assert main(["prior", "fidelity", str(tiny_prior), "--data", str(two_demo_sets[0]), "--clean-data", str(twin),
                 "--out", str(out), "--no-feasibility", "--grid-xy-step-cm", "20", "--grid-yaw-step-deg", "30"]) == 0
    rec = json.loads((out / "fidelity.json").read_text())
    clean = rec["reconstruction_clean"]
    assert set(clean["rows"]) == {"model", "bspline22_projection", "model, noise-free input"}
    noisy, quiet = load_augmented(two_demo_sets[0]), load_augmented(twin)
    prior = Prior.load(tiny_prior)
    noise = float(((prior.norm.norm_x(noisy.x) - prior.norm.norm_x(quiet.x)) ** 2).mean())
    assert clean["noise_nmse"] == pytest.approx(noise, rel=1e-9) and noise > 0
    # the noisy input scored against itself and against its twin differ by the noise
    assert clean["rows"]["model"]["overall"]["nmse"] != rec["reconstruction"]["model"]["overall"]["nmse"]
    md = (out / "fidelity.md").read_text()
    assert "## Reconstruction of the signal" in md and f"--clean-data {twin}" in md
    with pytest.raises(ValueError, match="not the held-out data's noise-free twin"):
        main(["prior", "fidelity", str(tiny_prior), "--data", str(two_demo_sets[0]), "--clean-data",
              str(two_demo_sets[1]), "--out", str(tmp_path / "bad"), "--no-feasibility"])
    assert not (tmp_path / "bad").exists()  # refused before anything is written


def test_a_shipped_prior_keeps_its_records_and_samples_as_the_run_checkpoint(tiny_prior, tmp_path):
    from dsr.assets import strip_checkpoint
    from dsr.prior.api import Prior

    shipped = strip_checkpoint(tiny_prior, tmp_path / "prior_mmfp.pt", "prior")
    full, small = Prior.load(tiny_prior), Prior.load(shipped)
    assert small.ckpt["weights_dtype"] == "float16" and shipped.stat().st_size < 0.7 * tiny_prior.stat().st_size
    for key in ("demo_fingerprint", "o0_range", "split"):
        assert small.ckpt[key] == full.ckpt[key]
    text = next(iter(full.texts))
    o0 = full.norm.o0_mean[None]  # inside the trained range
    a, b = full.sample(text, o0, seed=3), small.sample(text, o0, seed=3)
    assert np.abs(a - b)[..., :3].max() < 2e-3  # wrist positions within 2 mm


def test_goals_read_the_record_and_pool_feasibility_over_tasks():
    from dsr.evaluation.prior_fidelity import goals

    def cell(p, d):
        return {"prior": {"sr": p, "episodes": 100}, "data": {"sr": d, "episodes": 100}}

    rec = {"method": "mmfp",
           "reconstruction": {"model": {"overall": {"nmse": 0.01, "wrist_pos_mm": 4.0, "fingertip_mm": 6.0}},
                              "pca16": {"overall": {"nmse": 0.03}}},
           "smoothness": {"mmfp": {"overall": {"trans_ratio": 1.2, "rot_ratio": 1.6}}},
           "table1": {"mmfp": {"pos_mean_m": 0.01, "rot_mean_deg": 2.0}},
           "extrapolation": {"mmfp": {"pos_mean_m": 0.03}, "tcvae": {"pos_mean_m": 0.05}},
           "validity": {"mmfp": {"overall": 0.96}},
           # book: no success on data; pooled, the ratio is (0.5 + 0.4 + 0) / (0.5 + 0.5 + 0)
           "feasibility": {"bowl": {"kinematic_retargeting": cell(0.5, 0.5)},
                           "hammer": {"kinematic_retargeting": cell(0.4, 0.5)},
                           "book": {"kinematic_retargeting": cell(0.0, 0.0)}}}
    g = {name: (value, ok) for name, value, ok in goals(rec)}
    assert g["autoencoder normalized MSE <= 0.02"][1] and not g["autoencoder normalized MSE <= 0.25 x PCA's"][1]
    assert g["reconstruction: wrist error <= 5 mm"][1] and not g["reconstruction: fingertip error <= 5 mm"][1]
    assert not g["sample jerk <= 1.5 x the data's (translational / rotational)"][1]
    assert g["task validity >= 95 %"][1] and g["extrapolation: first-frame error below TC-VAE's (Table 1's ordering)"][1]
    ratio, ok = g["feasibility, kinematic retargeting: SR on prior / SR on data >= 0.9 (pooled)"]
    assert ratio == "0.90" and ok


def test_fidelity_cli_rejects_bad_flags_and_a_foreign_task_before_any_work(tiny_prior, two_demo_sets, tmp_path):
    base = ["prior", "fidelity", str(tiny_prior), "--data", str(two_demo_sets[0]), "--out", str(tmp_path / "f")]
    with pytest.raises(ValueError, match="--trials: expected >= 1, got 0"):
        main(base + ["--trials", "0"])
    with pytest.raises(ValueError, match="--grid-xy-step-cm: expected > 0, got -5"):
        main(base + ["--grid-xy-step-cm", "-5"])
    with pytest.raises(SystemExit):
        main(base + ["--teacher", "hammer"])  # TASK=CHECKPOINT expected
    assert not (tmp_path / "f" / "fidelity.json").exists()
