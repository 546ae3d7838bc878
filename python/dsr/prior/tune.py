"""Validation tuning of TC-VAE's alpha (the weight of the adversarial term -alpha L_aux that makes the encoder hide c
from the auxiliary MLP f_W; Sec. 4.1 of the paper: "tuned on validation").

Procedure (``tune_tcvae``): for each alpha of a small grid, train TC-VAE for a short budget (``sweep_epochs``, the
same seed, split and batch order as every run) into ``<out>/tune_tcvae/alpha_<a>/tcvae/``, then score it on the
95/5 split's validation trajectories; pick the alpha with the lowest score (ties: the smaller alpha), record the
sweep in ``<out>/tune_tcvae/tune_tcvae.json`` (atomic), and train the final model with it into ``<out>/tcvae/``.

Criterion: the **validation prior-sample error**, the normalized MSE between each validation trajectory and the
decoder's output for h ~ N(0, I) (seeded) under that trajectory's own c = (u, o0). Why this and not the
reconstruction error: alpha exists to make the decoder take the task and object pose from c instead of from h; the
reconstruction D(mu(tau), c) does not test that (with alpha = 0 the encoder can carry c in h, which reconstructs
well and samples badly), while decoding a prior draw under c is exactly what sampling does at test time. It covers
the whole trajectory, not only the first frame that Table 1 reports, so the test metric is not what is tuned on.
The record also holds the reconstruction MSE from mu, the KL, L_aux, and the first-frame wrist error of the
prior samples [m, deg] for every alpha.
"""
from __future__ import annotations

import copy
import time
from pathlib import Path

import numpy as np
import torch

from dsr.prior.config import PriorConfig

__all__ = ["DEFAULT_ALPHAS", "validation_scores", "pick_alpha", "tune_tcvae", "RECORD_NAME"]

DEFAULT_ALPHAS = (0.0, 0.01, 0.05, 0.2, 1.0)
RECORD_NAME = "tune_tcvae.json"
CRITERION = "val_sample_mse"


@torch.no_grad()
def validation_scores(checkpoint, data, text_table: dict, seed: int = 0, device="cpu") -> dict:
    """Scores of a trained TC-VAE checkpoint on its validation split (the split stored in the checkpoint).

    Returns ``val_sample_mse`` (normalized MSE of D(h ~ N(0, I), c) against the validation trajectory),
    ``val_recon_mse`` (of D(mu(tau), c)), ``val_kl``, ``val_aux`` (L1 of f_W(mu) against c), and the first-frame wrist
    error of the prior samples ``val_sample_wrist_m``, ``val_sample_wrist_deg`` (means).
    """
    from dsr.prior.dataset import Normalizer
    from dsr.prior.metrics import first_frame_wrist_error
    from dsr.prior.train import load_trained, prepare_tensors

    model, ck = load_trained(checkpoint, device=device)
    norm = Normalizer.from_dict(ck["normalizer"])
    val = data.subset(np.asarray(ck["split"]["val"], dtype=np.int64))
    V = prepare_tensors(val, norm, text_table, torch.device(device))
    g = torch.Generator().manual_seed(seed)
    x_s = model.sample(V["u"], V["o0n"], generator=g).float()
    mu, logvar = model.encode(V["x"])
    x_r = model.decode(mu, V["u"], V["o0n"]).float()
    kl = (-0.5 * (1 + logvar - mu.pow(2) - logvar.exp()).sum(-1).mean()) / (V["x"].shape[1] * V["x"].shape[2])
    pos, ang = first_frame_wrist_error(norm.denorm_x(x_s.cpu().numpy().astype(np.float64)))
    return {"val_sample_mse": float((x_s - V["x"]).pow(2).mean()), "val_recon_mse": float((x_r - V["x"]).pow(2).mean()),
            "val_kl": float(kl), "val_aux": float(model.aux_loss(mu, V["u"], V["o0n"])),
            "val_sample_wrist_m": float(pos.mean()), "val_sample_wrist_deg": float(ang.mean())}


def pick_alpha(sweep: list[dict], criterion: str = CRITERION) -> float:
    """The alpha of the sweep entry with the lowest finite ``criterion``; ties go to the smaller alpha."""
    ok = [s for s in sweep if np.isfinite(s["scores"][criterion])]
    if not ok:
        raise ValueError(f"tune-tcvae: no alpha gave a finite {criterion}")
    return float(min(ok, key=lambda s: (s["scores"][criterion], s["alpha"]))["alpha"])


def _alpha_dir(a: float) -> str:
    return f"alpha_{a:g}"


def tune_tcvae(cfg: PriorConfig, data, out_dir, text_table: dict, alphas=DEFAULT_ALPHAS, sweep_epochs: int = 6,
               final: bool = True, device="cpu", progress: bool = True, tensorboard: bool = True, log=print,
               train_fn=None, score_fn=None) -> dict:
    """Sweep alpha with ``sweep_epochs`` epochs each, pick the best on validation, write the record, and (``final``)
    train ``<out>/tcvae`` with ``cfg`` at the chosen alpha. Returns the record (also at
    ``<out>/tune_tcvae/tune_tcvae.json``). ``train_fn``/``score_fn`` default to ``train_method`` and
    ``validation_scores`` (injectable for tests). Each sweep run is resumable like any training run."""
    from dsr.io_utils import atomic_write_json
    from dsr.prior.train import train_method

    train_fn = train_fn or train_method
    score_fn = score_fn or validation_scores
    alphas = [float(a) for a in alphas]
    if not alphas or any(a < 0 or not np.isfinite(a) for a in alphas):
        raise ValueError(f"tune-tcvae: alphas must be finite and >= 0, got {alphas}")
    if sweep_epochs < 1:
        raise ValueError(f"tune-tcvae: sweep_epochs must be >= 1, got {sweep_epochs}")
    root = Path(out_dir) / "tune_tcvae"
    root.mkdir(parents=True, exist_ok=True)
    record = {"criterion": CRITERION, "alphas": alphas, "sweep_epochs": sweep_epochs, "profile": cfg.profile,
              "seed": cfg.train.seed, "val_fraction": cfg.train.val_fraction, "sweep": []}
    t_sweep = time.perf_counter()
    for a in alphas:
        c = copy.deepcopy(cfg)
        c.tcvae.alpha = a
        c.train.epochs = sweep_epochs
        c.train.checkpoint_every = min(c.train.checkpoint_every, sweep_epochs)
        t = time.perf_counter()
        ck = train_fn("tcvae", c, data, root / _alpha_dir(a), text_table, device=device, progress=progress,
                      tensorboard=tensorboard, log=log)
        train_s = time.perf_counter() - t
        scores = score_fn(ck, data, text_table, seed=cfg.train.seed, device=device)
        record["sweep"].append({"alpha": a, "checkpoint": str(ck), "wall_s": train_s, "scores": scores})
        log(f"tune-tcvae: alpha {a:g}: " + ", ".join(f"{k} {v:.4g}" for k, v in scores.items()))
        atomic_write_json(root / RECORD_NAME, record)  # partial record after every alpha
    record["sweep_s"] = time.perf_counter() - t_sweep
    best = pick_alpha(record["sweep"])
    record["best_alpha"] = best
    log(f"tune-tcvae: best alpha {best:g} by {CRITERION} (sweep {record['sweep_s']:.1f} s)")
    atomic_write_json(root / RECORD_NAME, record)
    if final:
        c = copy.deepcopy(cfg)
        c.tcvae.alpha = best
        t = time.perf_counter()
        ck = train_fn("tcvae", c, data, out_dir, text_table, device=device, progress=progress,
                      tensorboard=tensorboard, log=log)
        record["final"] = {"checkpoint": str(ck), "alpha": best, "epochs": c.train.epochs,
                           "wall_s": time.perf_counter() - t}
        atomic_write_json(root / RECORD_NAME, record)
    return record
