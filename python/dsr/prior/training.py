"""Training runs of the priors as ``dsr prior train`` and ``dsr prior tune-tcvae`` start them (the command line and
the pipelines, ``dsr reproduce --train`` and ``dsr demo --retrain``, call these):

- ``training_inputs``: the resolved profile (with the epochs / seed / threads overrides), the augmented data and
  the table of its task texts' embeddings;
- ``train_priors``: each method in turn through ``dsr.prior.train.train_method`` (resuming an interrupted run
  unless ``restart``), with the wall times recorded in ``<out>/train_times_<methods>.json``.
"""
from __future__ import annotations

import time
from pathlib import Path

from dsr.prior import METHODS

__all__ = ["training_inputs", "train_priors"]


def training_inputs(data="data", config="cpu", epochs: int | None = None, seed: int | None = None,
                    threads: int | None = None):
    """(config, data, text table): the profile name or YAML path ``config`` with ``train.epochs``,
    ``train.seed`` and ``train.num_threads`` overridden where given, the augmented data under the data root
    ``data`` (``<data>/augmented``) and {task text: embedding}."""
    from dsr.prior.config import load_config
    from dsr.prior.dataset import load_augmented
    from dsr.prior.text import embed_texts

    cfg = load_config(config)
    if epochs is not None:
        cfg.train.epochs = epochs
    if seed is not None:
        cfg.train.seed = seed
    if threads is not None:
        cfg.train.num_threads = threads
    cfg.validate()
    augmented = load_augmented(data, cfg.train.max_per_task)
    texts = sorted(set(augmented.texts))
    return cfg, augmented, dict(zip(texts, embed_texts(texts)))


def train_priors(data="data", out="runs/prior", config="cpu", methods=METHODS, epochs: int | None = None,
                 seed: int | None = None, device: str = "cpu", threads: int | None = None, restart: bool = False,
                 progress: bool = True, log=print) -> dict:
    """Trains ``methods`` (of mmfp, tcvae, ditfull) on the augmented data under ``data`` into ``<out>/<method>/``;
    returns {method: wall time [s]}."""
    from dsr.io_utils import atomic_write_json
    from dsr.prior.train import train_method

    methods = list(methods)
    unknown = [m for m in methods if m not in METHODS]
    if unknown or not methods:
        raise ValueError(f"methods: expected some of {', '.join(METHODS)}, got {methods}")
    t0 = time.perf_counter()
    cfg, augmented, table = training_inputs(data, config, epochs, seed, threads)
    t_data = time.perf_counter() - t0
    log(f"data: {len(augmented)} trajectories, {len(table)} tasks, T={augmented.x.shape[1]} ({t_data:.1f} s incl. "
        "text encoder)")
    times = {}
    for m in methods:
        t = time.perf_counter()
        train_method(m, cfg, augmented, out, table, device=device, resume=not restart, progress=progress)
        times[m] = time.perf_counter() - t
    total = time.perf_counter() - t0
    atomic_write_json(Path(out) / f"train_times_{'_'.join(methods)}.json",
                      {"methods_s": times, "data_and_text_s": t_data, "total_s": total, "profile": cfg.profile,
                       "num_trajectories": len(augmented)})
    log("training times: " + ", ".join(f"{m} {s:.1f} s" for m, s in times.items()) + f"; total {total:.1f} s")
    return times
