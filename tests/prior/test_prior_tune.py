"""TC-VAE alpha tuning: the best alpha of a (mocked) sweep is picked and recorded and the final model is trained with
it; a real one-epoch sweep on tiny data through the CLI writes a complete record and a final checkpoint."""
import json

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from dsr.cli import main  # noqa: E402
from dsr.prior.config import config_from_dict  # noqa: E402
from dsr.prior.tune import RECORD_NAME, pick_alpha, tune_tcvae  # noqa: E402

TINY = {"profile": "tiny", "model": {"d_model": 32, "num_heads": 4, "num_layers": 1, "frame_patch": 5},
        "train": {"epochs": 2, "batch_size": 8, "checkpoint_every": 1, "val_fraction": 0.2, "max_per_task": 2},
        "sample": {"steps": 3}}


def test_mocked_sweep_picks_the_best_alpha_records_it_and_trains_the_final_model(tmp_path):
    cfg = config_from_dict(TINY)
    calls = []

    def fake_train(method, c, data, out, table, **kw):
        calls.append((method, c.tcvae.alpha, c.train.epochs, str(out)))
        return out / method / "checkpoint.pt"

    def fake_score(ck, data, table, **kw):
        a = calls[-1][1]  # a U-shaped criterion with its minimum at 0.2; recon error would favour alpha = 0
        return {"val_sample_mse": (a - 0.2) ** 2 + 0.1, "val_recon_mse": a}

    rec = tune_tcvae(cfg, None, tmp_path, {}, alphas=[0.0, 0.05, 0.2, 1.0], sweep_epochs=3, train_fn=fake_train,
                     score_fn=fake_score, log=lambda *_: None)
    assert rec["best_alpha"] == 0.2
    assert [c[1:3] for c in calls[:4]] == [(0.0, 3), (0.05, 3), (0.2, 3), (1.0, 3)]
    assert all("tune_tcvae/alpha_" in c[3] for c in calls[:4])
    assert calls[4][1:] == (0.2, 2, str(tmp_path))  # the final model: the chosen alpha, the full epoch count
    saved = json.loads((tmp_path / "tune_tcvae" / RECORD_NAME).read_text())
    assert saved["best_alpha"] == 0.2 and saved["criterion"] == "val_sample_mse"
    assert [s["alpha"] for s in saved["sweep"]] == [0.0, 0.05, 0.2, 1.0] and saved["final"]["alpha"] == 0.2
    assert cfg.tcvae.alpha == 0.05 and cfg.train.epochs == 2  # the caller's config is not modified


def test_pick_alpha_ties_go_to_the_smaller_alpha_and_nan_is_skipped():
    s = lambda a, v: {"alpha": a, "scores": {"val_sample_mse": v}}  # noqa: E731
    assert pick_alpha([s(1.0, 0.3), s(0.01, 0.3), s(0.2, 0.5)]) == 0.01
    assert pick_alpha([s(0.0, float("nan")), s(0.2, 0.9)]) == 0.2
    with pytest.raises(ValueError, match="no alpha"):
        pick_alpha([s(0.0, float("nan"))])
    with pytest.raises(ValueError, match="alphas"):
        tune_tcvae(config_from_dict(TINY), None, "/nonexistent", {}, alphas=[-1.0])


def test_cli_tune_tcvae_real_quick_sweep(tmp_path, fake_text_cache):
    import yaml

    from dsr.prior.checkpoint import load_checkpoint

    root = tmp_path / "data"
    assert main(["data", "demos", "--out", str(root)]) == 0
    assert main(["data", "augment", "--out", str(root), "--num-per-task", "2"]) == 0
    cfg = tmp_path / "tiny.yaml"
    cfg.write_text(yaml.safe_dump({**TINY, "train": {**TINY["train"], "epochs": 1}}))
    runs = tmp_path / "runs"
    assert main(["prior", "tune-tcvae", "--data", str(root), "--out", str(runs), "--config", str(cfg),
                 "--alphas", "0,1", "--sweep-epochs", "1", "--no-progress"]) == 0
    rec = json.loads((runs / "tune_tcvae" / RECORD_NAME).read_text())
    scores = [s["scores"] for s in rec["sweep"]]
    assert [s["alpha"] for s in rec["sweep"]] == [0.0, 1.0]
    assert all(np.isfinite(v) for sc in scores for v in sc.values())
    assert rec["best_alpha"] == min(rec["sweep"], key=lambda s: (s["scores"]["val_sample_mse"], s["alpha"]))["alpha"]
    ck = load_checkpoint(runs / "tcvae" / "checkpoint.pt")
    assert ck["complete"] and ck["config"]["tcvae"]["alpha"] == rec["best_alpha"]
    assert json.loads((runs / "train_times_tune_tcvae.json").read_text())["best_alpha"] == rec["best_alpha"]
    with pytest.raises(SystemExit):
        main(["prior", "tune-tcvae", "--alphas", "0,x"])
