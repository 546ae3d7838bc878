"""Sampling time per trajectory of HOI-MMFP and DiT-Full at batch 1, 256 and 4096, in one run, with their ratio.

    PYTHONPATH=python python benchmarks/prior_sampling.py [--runs RUN_DIR] [--config cpu|paper] [--device cpu|cuda]

With --runs the trained checkpoints (<runs>/mmfp/checkpoint.pt, <runs>/ditfull/checkpoint.pt) are timed; without,
freshly initialized models of the config's size are (the solvers take a fixed number of steps, so the time does
not depend on the weights). Both use the config's solver and steps (50 Heun steps = 99 network evaluations).
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "python"))

import numpy as np  # noqa: E402
import torch  # noqa: E402


def _priors(args):
    from dsr.prior.api import Prior
    from dsr.prior.checkpoint import load_checkpoint
    from dsr.prior.config import load_config
    from dsr.prior.dataset import Normalizer
    from dsr.prior.models import build_model

    out = {}
    for m in ("mmfp", "ditfull"):
        if args.runs:
            out[m] = Prior.load(Path(args.runs) / m / "checkpoint.pt", device=args.device)
            continue
        cfg = load_config(args.config)
        norm = Normalizer(np.zeros(93), np.ones(93), np.zeros(9), np.ones(9))
        ck = {"method": m, "cfg": cfg, "normalizer": norm.to_dict(), "texts": {"task": [1.0] + [0.0] * 383}}
        out[m] = Prior(build_model(m, cfg), ck, device=args.device)
    return out


def _time(prior, text, n, device, repeats):
    o0 = np.zeros((n, 9))
    o0[:, 3], o0[:, 7] = 1.0, 1.0
    best = np.inf
    for r in range(repeats):
        if device.startswith("cuda"):
            torch.cuda.synchronize()
        t = time.perf_counter()
        prior.sample(text, o0, seed=r, batch_size=n)
        if device.startswith("cuda"):
            torch.cuda.synchronize()
        best = min(best, time.perf_counter() - t)
    return best


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--runs", default=None, help="run folder of `dsr prior train` (default: untrained models)")
    ap.add_argument("--config", default="cpu", help="profile for untrained models (default cpu)")
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--batches", default="1,256,4096")
    ap.add_argument("--repeats", type=int, default=2, help="best of this many runs (batch 1: 3x as many)")
    args = ap.parse_args(argv)
    priors = _priors(args)
    batches = [int(b) for b in args.batches.split(",")]
    print(f"device {args.device}, torch {torch.__version__}, threads {torch.get_num_threads()}, "
          f"config {priors['mmfp'].cfg.profile} (d_model {priors['mmfp'].cfg.model.d_model}, frame_patch "
          f"{priors['mmfp'].cfg.model.frame_patch}), {priors['mmfp'].cfg.sample.steps} {priors['mmfp'].cfg.sample.solver} steps")
    print("| batch | HOI-MMFP [ms/traj] | DiT-Full [ms/traj] | DiT-Full / HOI-MMFP |")
    print("|---|---|---|---|")
    for n in batches:
        text = next(iter(priors["mmfp"].texts))
        reps = args.repeats * (3 if n == 1 else 1)
        for p in priors.values():  # warm-up (first calls at a new shape are slow)
            _time(p, next(iter(p.texts)), min(n, 256), args.device, 1)
        t = {m: _time(p, next(iter(p.texts)), n, args.device, reps) / n * 1e3 for m, p in priors.items()}
        print(f"| {n} | {t['mmfp']:.3f} | {t['ditfull']:.3f} | {t['ditfull'] / t['mmfp']:.1f}x |", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
