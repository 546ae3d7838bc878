"""``dsr prior train|tune-tcvae|sample|eval|bank`` (``dsr prior fidelity``: dsr.evaluation.commands)."""
from __future__ import annotations

import argparse
import time
from pathlib import Path

from dsr.prior import METHODS


def _methods(s: str):
    ms = list(METHODS) if s == "all" else s.split(",")
    for m in ms:
        if m not in METHODS:
            raise argparse.ArgumentTypeError(f"unknown method {m!r}; choose from {', '.join(METHODS)} or all")
    return ms


def _add_training_args(p, out_help: str, epochs_help: str) -> None:
    """The arguments of dsr.prior.training (the profile, its overrides, the data), shared by `train` and
    `tune-tcvae`."""
    p.add_argument("--data", default="data", help="data root holding augmented/ (default: data)")
    p.add_argument("--out", default="runs/prior", help=out_help)
    p.add_argument("--profile", "--config", dest="config", default="cpu", metavar="NAME_OR_YAML",
                   help="prior profile: a name of configs/prior/ (tiny: seconds, for tests; cpu: all three priors "
                        "in 30 min on 2 cores; paper: App. B as written) or a YAML path (default cpu)")
    p.add_argument("--epochs", type=int, default=None, help=epochs_help)
    p.add_argument("--seed", type=int, default=None, help="override train.seed")
    p.add_argument("--device", default="cpu")
    p.add_argument("--threads", type=int, default=None, help="torch CPU threads (train.num_threads)")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")


def _train(args) -> int:
    from dsr.prior.training import train_priors

    train_priors(args.data, args.out, config=args.config, methods=args.methods, epochs=args.epochs, seed=args.seed,
                 device=args.device, threads=args.threads, restart=args.restart, progress=not args.no_progress)
    return 0


def _tune_tcvae(args) -> int:
    from dsr.io_utils import atomic_write_json
    from dsr.prior.training import training_inputs
    from dsr.prior.tune import tune_tcvae

    t0 = time.perf_counter()
    cfg, data, table = training_inputs(args.data, args.config, epochs=args.epochs, seed=args.seed,
                                       threads=args.threads)
    rec = tune_tcvae(cfg, data, args.out, table, alphas=args.alphas, sweep_epochs=args.sweep_epochs,
                     final=not args.no_final, device=args.device, progress=not args.no_progress)
    total = time.perf_counter() - t0
    times = {"sweep_s": rec["sweep_s"], "final_s": rec.get("final", {}).get("wall_s"), "total_s": total,
             "best_alpha": rec["best_alpha"], "profile": cfg.profile, "num_trajectories": len(data)}
    atomic_write_json(Path(args.out) / "train_times_tune_tcvae.json", times)
    print(f"tune-tcvae: best alpha {rec['best_alpha']:g}; sweep {rec['sweep_s']:.1f} s"
          + (f", final {times['final_s']:.1f} s" if times["final_s"] is not None else "") + f"; total {total:.1f} s")
    return 0


def _alphas(s: str):
    try:
        return [float(a) for a in s.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"--alphas: expected a comma list of numbers, got {s!r}") from None


def _sample(args) -> int:
    import numpy as np

    from dsr.data.io import save_shard
    from dsr.prior.api import Prior
    from dsr.prior.metrics import nominal_o0

    prior = Prior.load(args.checkpoint, device=args.device)
    task = args.task
    text = next((t for t, n in prior.task_names.items() if n == task), task)
    o0 = np.repeat(nominal_o0(prior.task_names.get(text, task))[None], args.num, axis=0)
    t = time.perf_counter()
    x = prior.sample(text, o0, seed=args.seed, steps=args.steps, solver=args.solver)
    dt = time.perf_counter() - t
    trajs = prior.to_trajectories(x, text)
    save_shard(args.out, trajs, {"prior": prior.method, "checkpoint": str(args.checkpoint), "task_text": text,
                                 "o0": o0, "seed": args.seed})
    print(f"sampled {args.num} '{text}' trajectories with {prior.method} in {dt:.2f} s -> {args.out}")
    return 0


def _bank(args) -> int:
    from dsr.prior.bank import generate_bank

    path = generate_bank(args.checkpoint, args.out, args.num, args.task, seed=args.seed, device=args.device,
                         d_range_m=args.d_range, yaw_range_deg=args.yaw_range)
    print(f"wrote a bank of {args.num} references -> {path}")
    return 0


def _eval(args) -> int:
    from dsr.prior.report import run_evaluation

    run_evaluation(args.runs, args.out, methods=args.methods, xy_step_cm=args.xy_step_cm, yaw_step_deg=args.yaw_step_deg,
                   grid=args.grid, seed=args.seed, device=args.device, images=args.images, data_dir=args.data)
    return 0


def register(subparsers):
    """Add the ``prior`` command group to ``dsr``'s subparsers; returns the group's subparsers (``dsr prior
    fidelity`` is registered into them by dsr.evaluation.commands)."""
    p = subparsers.add_parser("prior", help="motion priors: HOI-MMFP, TC-VAE, DiT-Full (train, sample, eval, bank)")
    sub = p.add_subparsers(dest="prior_command", required=True)

    t = sub.add_parser("train", help="train priors on the augmented data (resumes an interrupted run)")
    _add_training_args(t, out_help="run folder; one sub-folder per method (default runs/prior)",
                       epochs_help="override train.epochs")
    t.add_argument("--methods", type=_methods, default=list(METHODS), help="comma list of mmfp,tcvae,ditfull or all")
    t.add_argument("--restart", action="store_true", help="ignore an existing checkpoint and start over")
    t.set_defaults(func=_train)

    v = sub.add_parser("tune-tcvae", help="tune TC-VAE's alpha on validation (short sweep), then train it")
    _add_training_args(v, out_help="run folder: <out>/tune_tcvae/ (sweep), <out>/tcvae/ (final)",
                       epochs_help="override train.epochs of the final model")
    v.add_argument("--alphas", type=_alphas, default=[0.0, 0.01, 0.05, 0.2, 1.0], help="comma list (default 0,0.01,0.05,0.2,1)")
    v.add_argument("--sweep-epochs", type=int, default=6, help="epochs per alpha in the sweep (default 6)")
    v.add_argument("--no-final", action="store_true", help="only sweep and record; do not train <out>/tcvae")
    v.set_defaults(func=_tune_tcvae)

    s = sub.add_parser("sample", help="sample N trajectories for a task at its nominal object pose",
                       description="Sample N trajectories for a task at its nominal object pose. No --profile: the "
                                   "checkpoint's config; --steps and --solver override its sample section.")
    s.add_argument("checkpoint")
    s.add_argument("--task", required=True, help="task name (bottle, hammer, ...) or task text")
    s.add_argument("--num", type=int, default=8)
    s.add_argument("--out", required=True, help="output shard .npz")
    s.add_argument("--seed", type=int, default=0)
    s.add_argument("--steps", type=int, default=None)
    s.add_argument("--solver", choices=("heun", "euler"), default=None)
    s.add_argument("--device", default="cpu")
    s.set_defaults(func=_sample)

    b = sub.add_parser("bank", help="write M references with their o0 (random object x, y, yaw) for the RL stage",
                       description="Write M references with their o0 (random object x, y, yaw) for the RL stage. "
                                   "No --profile: the checkpoint's config; --d-range and --yaw-range set the poses.")
    b.add_argument("checkpoint")
    b.add_argument("--task", required=True)
    b.add_argument("--num", type=int, default=1024)
    b.add_argument("--out", required=True, help="output .npz")
    b.add_argument("--seed", type=int, default=0)
    b.add_argument("--d-range", type=float, default=0.20, help="object x, y offsets ~ U(-d, d) [m]")
    b.add_argument("--yaw-range", type=float, default=30.0, help="object yaw offsets ~ U(-a, a) [deg]")
    b.add_argument("--device", default="cpu")
    b.set_defaults(func=_bank)

    e = sub.add_parser("eval", help="Table 1 (left), jerk, Fig. 3/8-style plots for trained runs",
                       description="Table 1 (left), jerk, Fig. 3/8-style plots for trained runs. No --profile: each "
                                   "method runs with its checkpoint's config.")
    e.add_argument("runs", help="run folder of `dsr prior train` (holds <method>/checkpoint.pt), or one prior "
                                "checkpoint file (its own method; needs --out)")
    e.add_argument("--out", default=None, help="folder for the markdown/json results (default: <runs>/eval)")
    e.add_argument("--methods", type=_methods, default=list(METHODS))
    e.add_argument("--xy-step-cm", type=float, default=1.0, help="x, y sweep step [cm] over +/-20 cm")
    e.add_argument("--yaw-step-deg", type=float, default=5.0, help="yaw sweep step [deg] over +/-30 deg")
    e.add_argument("--grid", action="store_true", help="full x-y-yaw grid instead of one-axis sweeps")
    e.add_argument("--seed", type=int, default=0)
    e.add_argument("--device", default="cpu")
    e.add_argument("--images", default=None, help="folder for the PNG figures (default: <out>)")
    e.add_argument("--data", default=None, help="data root: add the augmented data as a reference row")
    e.set_defaults(func=_eval)
    return sub
