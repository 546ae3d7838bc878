"""Smoke tests: each prior trains a few steps on a tiny augmented dataset; resume after an interruption is exact;
the CLI trains, samples, writes a bank and evaluates."""
import json

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from dsr.cli import main  # noqa: E402
from dsr.prior import METHODS, text  # noqa: E402
from dsr.prior.config import config_from_dict  # noqa: E402

TINY = {"profile": "tiny", "model": {"d_model": 32, "num_heads": 4, "num_layers": 1, "frame_patch": 5},
        "train": {"epochs": 2, "batch_size": 8, "checkpoint_every": 1, "val_fraction": 0.2},
        "sample": {"steps": 3}}


@pytest.fixture(scope="module")
def tiny_data(tmp_path_factory):
    root = tmp_path_factory.mktemp("priordata")
    assert main(["data", "demos", "--out", str(root)]) == 0
    assert main(["data", "augment", "--out", str(root), "--num-per-task", "4"]) == 0
    return root


def _table(data):
    texts = sorted(set(data.texts))
    rng = np.random.default_rng(1)
    e = rng.normal(size=(len(texts), 384)).astype(np.float32)
    return dict(zip(texts, e / np.linalg.norm(e, axis=1, keepdims=True)))


@pytest.mark.parametrize("method", METHODS)
def test_each_method_trains_and_resumes_exactly(tiny_data, tmp_path, method, monkeypatch):
    from dsr.prior import train as train_mod
    from dsr.prior.checkpoint import load_checkpoint
    from dsr.prior.dataset import load_augmented

    cfg = config_from_dict(TINY)
    data = load_augmented(tiny_data, max_per_task=3)
    table = _table(data)
    full = train_mod.train_method(method, cfg, data, tmp_path / "a", table, progress=False, tensorboard=False)
    ck = load_checkpoint(full)
    assert ck["complete"] and ck["method"] == method
    hist = ck["train_state"]["history"]
    assert len(hist) == (4 if method == "mmfp" else 2)
    assert all(np.isfinite(h["train"]) and np.isfinite(h["val"]) for h in hist)
    assert len(ck["split"]["val"]) == 3 and len(ck["split"]["train"]) == 12
    assert set(ck["texts"]) == set(table)

    # interrupt the same run during its second epoch, then rerun: it resumes and ends bit-identical
    real_validate, calls = train_mod._validate, {"n": 0}

    def flaky(*a, **k):
        calls["n"] += 1
        if calls["n"] == 2:
            raise KeyboardInterrupt
        return real_validate(*a, **k)

    monkeypatch.setattr(train_mod, "_validate", flaky)
    with pytest.raises(KeyboardInterrupt):
        train_mod.train_method(method, cfg, data, tmp_path / "b", table, progress=False, tensorboard=False)
    assert not load_checkpoint(tmp_path / "b" / method / "checkpoint.pt").get("complete")
    monkeypatch.setattr(train_mod, "_validate", real_validate)
    msgs = []
    resumed = train_mod.train_method(method, cfg, data, tmp_path / "b", table, progress=False, tensorboard=False,
                                     log=msgs.append)
    assert any("resumed" in m for m in msgs)
    a, b = load_checkpoint(full)["model"], load_checkpoint(resumed)["model"]
    for k in a:
        assert torch.equal(a[k], b[k]), k
    # a different config in the same run folder is refused
    other = config_from_dict({**TINY, "train": {**TINY["train"], "lr": 1e-2}})
    with pytest.raises(ValueError, match=r"config mismatch.*train\.lr"):
        train_mod.train_method(method, other, data, tmp_path / "b", table, progress=False, tensorboard=False)


def test_cli_train_sample_bank_eval(tiny_data, tmp_path, fake_text_cache, capsys):
    import yaml

    from dsr.data.io import load_shard
    from dsr.prior.bank import load_bank

    cfg = tmp_path / "tiny.yaml"
    cfg.write_text(yaml.safe_dump({**TINY, "train": {**TINY["train"], "epochs": 1, "max_per_task": 2}}))
    runs = tmp_path / "runs"
    assert main(["prior", "train", "--data", str(tiny_data), "--out", str(runs), "--config", str(cfg),
                 "--no-progress"]) == 0
    for m in METHODS:
        assert (runs / m / "checkpoint.pt").is_file() and (runs / m / "config.yaml").is_file()
    assert (runs / "mmfp" / "tb").is_dir()
    assert main(["prior", "sample", str(runs / "ditfull" / "checkpoint.pt"), "--task", "hammer", "--num", "3",
                 "--out", str(tmp_path / "s.npz")]) == 0
    trajs, meta = load_shard(tmp_path / "s.npz")
    assert len(trajs) == 3 and trajs[0].num_frames == 220 and meta["prior"] == "ditfull"
    assert main(["prior", "bank", str(runs / "mmfp" / "checkpoint.pt"), "--task", "bowl", "--num", "5",
                 "--out", str(tmp_path / "bank.npz")]) == 0
    bank = load_bank(tmp_path / "bank.npz")
    assert bank["o0"].shape == (5, 9) and bank["wrist_rot"].shape == (5, 220, 3, 3)
    assert np.abs(bank["offsets"][:, :2]).max() <= 0.2
    np.testing.assert_allclose(bank["o0"][:, :2] - bank["offsets"][:, :2], np.tile(bank["o0"][0, :2] - bank["offsets"][0, :2], (5, 1)))
    with pytest.raises(ValueError, match="not a training task"):
        main(["prior", "bank", str(runs / "mmfp" / "checkpoint.pt"), "--task", "juggle", "--num", "2",
              "--out", str(tmp_path / "b2.npz")])
    assert main(["prior", "eval", str(runs), "--xy-step-cm", "10", "--yaw-step-deg", "30", "--out",
                 str(tmp_path / "eval")]) == 0
    table = (tmp_path / "eval" / "table1_left.md").read_text()
    for name in ("HOI-MMFP", "TC-VAE", "DiT-Full"):
        assert name in table
    metrics = json.loads((tmp_path / "eval" / "metrics.json").read_text())
    assert metrics["summary"]["mmfp"]["n"] == 5 * (5 + 5 + 3)
    assert (tmp_path / "eval" / "prior_fig3_trajectories.png").is_file()
    assert (tmp_path / "eval" / "prior_fig8_latent.png").is_file()
    # the full-grid mode (coarse here) writes the same outputs
    assert main(["prior", "eval", str(runs), "--methods", "mmfp,tcvae", "--grid", "--xy-step-cm", "20",
                 "--yaw-step-deg", "30", "--out", str(tmp_path / "eval_grid")]) == 0
    grid = json.loads((tmp_path / "eval_grid" / "metrics.json").read_text())
    assert grid["summary"]["tcvae"]["n"] == 5 * 3 * 3 * 3 and "DiT-Full" not in (tmp_path / "eval_grid" / "table1_left.md").read_text()
    assert (tmp_path / "eval_grid" / "prior_fig3_trajectories.png").is_file()
    # a corrupt checkpoint is reported, not a traceback from deep inside torch
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"\x00" * 64)
    with pytest.raises(ValueError, match="bad.pt: not a readable prior checkpoint"):
        main(["prior", "sample", str(bad), "--task", "hammer", "--out", str(tmp_path / "x.npz")])


def test_cosine_schedules_and_separate_stage_epochs(tiny_data, tmp_path):
    from dsr.prior import train as train_mod
    from dsr.prior.checkpoint import load_checkpoint
    from dsr.prior.dataset import load_augmented

    cfg = config_from_dict({**TINY, "train": {**TINY["train"], "epochs": 1, "ae_epochs": 3, "lr": 1e-3,
                                              "ae_lr_schedule": "cosine", "ae_warmup_epochs": 1,
                                              "ae_min_lr_ratio": 0.1, "flow_epochs": 2,
                                              "flow_lr_schedule": "cosine", "flow_min_lr_ratio": 0.5}})
    spe, total = 4, 12
    lrs = [train_mod.stage_lr(cfg, "ae", s, total, spe) for s in range(total)]
    np.testing.assert_allclose(lrs[:4], [2.5e-4, 5e-4, 7.5e-4, 1e-3])  # linear warmup over one epoch
    np.testing.assert_allclose([lrs[4], lrs[-1]], [1e-3, 1e-4])        # cosine from lr to lr * min ratio
    assert all(a >= b for a, b in zip(lrs[3:], lrs[4:]))
    flow = [train_mod.stage_lr(cfg, "flow", s, total, spe) for s in range(total)]
    np.testing.assert_allclose([flow[0], flow[-1]], [1e-3, 5e-4])      # no warmup in stage 2
    assert all(a >= b for a, b in zip(flow, flow[1:]))
    assert {train_mod.stage_lr(cfg, "main", s, total, spe) for s in range(total)} == {1e-3}  # TC-VAE, DiT-Full
    data = load_augmented(tiny_data, max_per_task=3)
    ck = load_checkpoint(train_mod.train_method("mmfp", cfg, data, tmp_path, _table(data), progress=False,
                                                tensorboard=False))
    assert [h["stage"] for h in ck["train_state"]["history"]] == ["ae"] * 3 + ["flow"] * 2
    for key in ("ae_lr_schedule", "flow_lr_schedule"):
        with pytest.raises(ValueError, match=key):
            config_from_dict({**TINY, "train": {**TINY["train"], key: "step"}})


def test_position_std_floor_scales_only_position_features_that_spread_less():
    from dsr.prior.dataset import POSITION_FEATURES, Normalizer

    rng = np.random.default_rng(0)
    x = rng.standard_normal((6, 20, 93)) * 0.2
    x[..., 20] = 0.3 + 1e-4 * rng.standard_normal((6, 20))   # a rigid keypoint: its spread is noise
    x[..., 4] = 0.5 + 1e-4 * rng.standard_normal((6, 20))    # a rot6d feature that barely moves: not a position
    o0 = x[:, 0, 9:18]
    free = Normalizer.fit(x, o0)
    floored = Normalizer.fit(x, o0, position_std_floor_m=0.005)
    assert floored.feat_std[20] == 0.005 and free.feat_std[20] < 0.001
    assert floored.feat_std[4] == free.feat_std[4] < 0.001
    moving = np.setdiff1d(np.arange(93), [4, 20])
    np.testing.assert_array_equal(floored.feat_std[moving], free.feat_std[moving])
    np.testing.assert_array_equal(floored.feat_mean, free.feat_mean)
    assert set(POSITION_FEATURES) == set(range(0, 3)) | set(range(9, 12)) | set(range(18, 93))
    # the normalized noise of the rigid keypoint is small, not unit variance
    assert floored.norm_x(x)[..., 20].std() < 0.05 < 0.9 < free.norm_x(x)[..., 20].std()
    with pytest.raises(ValueError, match="position_std_floor_m"):
        Normalizer.fit(x, o0, position_std_floor_m=-1.0)
    with pytest.raises(ValueError, match="train.position_std_floor_m"):
        config_from_dict({"train": {"position_std_floor_m": float("nan")}})
