"""The evaluation's commands: ``dsr rl eval|select|sensitivity|table|play|joint-limits``, registered into the ``rl``
group, and ``dsr prior fidelity``, registered into the ``prior`` group (dsr.cli)."""
from __future__ import annotations

import argparse
from pathlib import Path

from dsr.evaluation.sensitivity import TERM_GROUPS
from dsr.sim.config import ACTION_REPRESENTATIONS, CONTACT_COMBINE_RULES
from dsr.tasks.registry import task_names

__all__ = ["register_rl", "register_prior"]


def _reference_overrides(args) -> dict:
    """The references section from --references/--bank/--data (dsr.rl.config.reference_overrides)."""
    from dsr.rl.config import reference_overrides

    return reference_overrides(args.references, args.bank, args.data)


def _run_checkpoint(target, command: str) -> Path:
    """A run folder's last checkpoint, or the .pt file itself."""
    from dsr.rl.train import latest_checkpoint

    p = Path(target)
    ckpt = latest_checkpoint(p) if p.is_dir() else p
    if ckpt is None or not ckpt.is_file():
        raise FileNotFoundError(f"{command}: {target}: no checkpoint (a run folder with model_*.pt, or a .pt file)")
    return ckpt


def _check_evaluation_counts(args) -> None:
    """--threads, --num-envs, --trials and --seeds of an evaluating command: integers >= 1."""
    for flag in ("threads", "num_envs", "trials", "seeds"):
        value = getattr(args, flag)
        if value < 1:
            raise ValueError(f"--{flag.replace('_', '-')}: expected an integer >= 1, got {value}")


def _evaluation_sim(args) -> dict | None:
    """The sim override of --randomization (config: each run's own; on/off for all), --contact-combine, and
    eval's --push-cm / --push-step / --requery (sim.push, sim.requery)."""
    rnd = {} if args.randomization == "config" else {"enabled": args.randomization == "on"}
    if getattr(args, "contact_combine", None):
        rnd["contact_combine"] = args.contact_combine
    sim = {"randomization": rnd} if rnd else {}
    sim.update(_object_options(args))
    return sim or None


def _object_options(args) -> dict:
    """sim.push from --push-cm (cm, 0: off) and --push-step, sim.requery from --requery (eval only)."""
    out = {}
    push_cm = getattr(args, "push_cm", 0.0)
    if push_cm:
        if not push_cm > 0:
            raise ValueError(f"--push-cm: expected a distance > 0 [cm], got {push_cm}")
        out["push"] = {"distance_m": push_cm / 100.0, "step": args.push_step}
    if getattr(args, "requery", False):
        out["requery"] = {"enabled": True}
    return out


def _eval(args) -> int:
    from dsr.evaluation.harness import checkpoint_role, distinct_labels, evaluate, write_tables
    from dsr.io_utils import atomic_write_json

    import torch

    _check_evaluation_counts(args)
    torch.set_num_threads(args.threads)
    results = []
    refs = _reference_overrides(args)
    if args.prior:
        refs["prior_checkpoint"] = args.prior
    sim = _evaluation_sim(args)
    checkpoints = [_run_checkpoint(target, "eval") for target in args.runs]
    if args.table3:  # checked before the (long) evaluation: a Table 3 cell holds one run
        seen = {}
        for ckpt in checkpoints:
            role = checkpoint_role(ckpt)
            if role in seen:
                raise ValueError(f"--table3: {seen[role]} and {ckpt} are both the {role[1]} {role[2]!r} of "
                                 f"{role[0]}; expected one run per stage and adaptation (evaluate the other without "
                                 "--table3 or in another call)")
            seen[role] = ckpt
    if args.baseline:  # a bad --profile is reported before the (long) evaluation of the runs
        from dsr.config_loader import profile_path
        from dsr.rl.config import RlConfigError

        profile_path("rl", args.profile, RlConfigError, "--profile")
    if args.blind_intrinsics and not checkpoints:
        raise ValueError("--blind-intrinsics: expected Full teacher runs to blind (it does not apply to --baseline)")
    if args.ensemble and len(checkpoints) < 2:
        raise ValueError(f"--ensemble: expected two or more teacher runs, got {len(checkpoints)}")
    groups = [checkpoints] if args.ensemble else [[c] for c in checkpoints]
    for first, *rest in groups:
        results.append(evaluate(None, None, checkpoint=first, ensemble=rest, num_envs=args.num_envs,
                                trials=args.trials, seeds=range(args.seeds), references=refs or None,
                                progress=not args.no_progress, sim=sim, blind_intrinsics=args.blind_intrinsics))
    for method in args.baseline or []:
        if not args.task:
            raise ValueError("--baseline needs --task")
        results.append(evaluate(args.task, method, num_envs=args.num_envs, trials=args.trials,
                                seeds=range(args.seeds), references=refs or None, profile=args.profile,
                                progress=not args.no_progress, sim=sim))
    if not results:
        raise ValueError("eval: give run folders/checkpoints and/or --task T --baseline kinematic_retargeting")
    distinct_labels(results)
    for r in results:
        print(f"{r.task:>12} {r.label:<22} SR {100 * r.sr:5.1f}%  OTE {r.ote_m:.3f} m  OOE {r.ooe_deg:5.1f} deg  "
              f"({r.episodes} episodes, {r.diverged} diverged, {r.wall_s:.0f} s)")
    if args.out:
        out = Path(args.out)
        atomic_write_json(out.with_suffix(".json"), [r.to_json() for r in results])
        print(write_tables(results, out.with_suffix(".md"), out.with_suffix(".csv")))
        if args.table3:
            from dsr.evaluation.harness import write_table3

            print(write_table3(results, out.with_name(out.name + "_table3.md"), out.with_name(out.name + "_table3.csv")))
    return 0


def _select(args) -> int:
    from dsr.evaluation.harness import select_checkpoint
    from dsr.io_utils import atomic_write_json

    import torch

    _check_evaluation_counts(args)
    if not Path(args.run).is_dir():
        raise ValueError(f"select: expected a teacher run folder (with model_*.pt), got {args.run!r}")
    torch.set_num_threads(args.threads)
    refs = _reference_overrides(args)
    if not refs:
        raise ValueError("select: give the validation references (--data FOLDER or --bank FILE); the run's own "
                         "training references would pick the checkpoint that fits them best")
    sim = _evaluation_sim(args)
    best, scores = select_checkpoint(args.run, refs, num_envs=args.num_envs, trials=args.trials,
                                     seeds=range(args.seeds), sim=sim, progress=not args.no_progress)
    for r in scores:
        print(f"{Path(r.checkpoint).name:>16}  SR {100 * r.sr:5.1f}%  OTE {r.ote_m:.3f} m  OOE {r.ooe_deg:5.1f} deg"
              + ("  <- best" if Path(r.checkpoint) == best else ""))
    out = Path(args.run) / "selection.json"
    atomic_write_json(out, {"best": str(best), "references": refs, "num_envs": args.num_envs,
                            "trials": args.trials, "seeds": args.seeds, "randomization": args.randomization,
                            "scores": [r.to_json() for r in scores]})
    print(f"best checkpoint: {best} (scores in {out})")
    return 0


def _sensitivity(args) -> int:
    from dsr.evaluation.sensitivity import term_sensitivity, write_sensitivity
    from dsr.io_utils import atomic_write_json

    import torch

    if args.threads < 1:
        raise ValueError(f"--threads: expected an integer >= 1, got {args.threads}")
    torch.set_num_threads(args.threads)
    ckpt = _run_checkpoint(args.run, "sensitivity")
    groups = None
    if args.groups:
        groups = [g.strip() for g in args.groups.split(",") if g.strip()]
        unknown = [g for g in groups if g not in TERM_GROUPS]
        if unknown:
            raise ValueError(f"--groups: unknown term groups {unknown}; known: {list(TERM_GROUPS)}")
    sim = {"randomization": {"contact_combine": args.contact_combine}} if args.contact_combine else None
    if args.sweep is not None:
        if args.leave_one_out:
            raise ValueError("--leave-one-out gives rows and --sweep curves: choose one")
        return _sensitivity_sweep(args, ckpt, groups, sim)
    if args.compare or args.kinematic_retargeting:
        raise ValueError("--compare and --kinematic-retargeting are curves of a sweep: add --sweep K")
    title = ("SR with every Table 9 term randomized but one group" if args.leave_one_out
             else "SR with one group of Table 9 terms randomized")
    results = term_sensitivity(ckpt, references=_reference_overrides(args) or None, groups=groups,
                               num_envs=args.num_envs, trials=args.trials, seeds=range(args.seeds), sim=sim,
                               progress=not args.no_progress, table9_ranges=args.table9_ranges,
                               leave_one_out=args.leave_one_out)
    out = Path(args.out or ckpt.parent / "sensitivity")
    atomic_write_json(out.with_suffix(".json"), [r.to_json() for r in results])
    print(write_sensitivity(results, out, title=f"{ckpt.parent.name}/{ckpt.name}: {title}"))
    print(f"wrote {out.with_suffix('.md')}, .csv, .json and .png")
    return 0


def _sensitivity_sweep(args, ckpt: Path, groups, sim) -> int:
    from dsr.evaluation.sensitivity import nominal_parameters, term_sweep, write_sweep
    from dsr.io_utils import atomic_write_json

    if args.sweep < 2:
        raise ValueError(f"--sweep: expected at least 2 values per term, got {args.sweep}")
    checkpoints = [ckpt] + [_run_checkpoint(c, "sensitivity --compare") for c in args.compare]
    points = term_sweep(checkpoints, references=_reference_overrides(args) or None, groups=groups,
                        points=args.sweep, num_envs=args.num_envs, trials=args.trials, seeds=range(args.seeds),
                        sim=sim, kinematic_retargeting=args.kinematic_retargeting,
                        table9_ranges=args.table9_ranges, progress=not args.no_progress)
    out = Path(args.out or ckpt.parent / "sensitivity_sweep")
    atomic_write_json(out.with_suffix(".json"), [{"policy": p.policy, "group": p.group, "param": p.param,
                                                  "value": p.value, **p.result.to_json()} for p in points])
    print(write_sweep(points, out, nominal=nominal_parameters(ckpt),
                      title=f"{ckpt.parent.name}/{ckpt.name}: SR against each Table 9 term (the rest nominal)"))
    print(f"wrote {out.with_suffix('.md')}, .csv, .json and .png")
    return 0


def _table(args) -> int:
    from dsr.evaluation.harness import load_results, write_table3, write_tables

    results, out = load_results(args.results), Path(args.out)
    write = write_table3 if args.style == "table3" else write_tables
    print(write(results, out.with_suffix(".md"), out.with_suffix(".csv"), title=args.title or "",
                pool_runs=args.pool_runs))
    return 0


def _latent(args) -> int:
    from dsr.evaluation.adaptation import teacher_latent_shares
    from dsr.io_utils import atomic_write_json

    if args.samples < 2:
        raise ValueError(f"--samples: expected an integer >= 2, got {args.samples}")
    ckpt = _run_checkpoint(args.run, "latent")
    shares = teacher_latent_shares(ckpt, samples=args.samples, seed=args.seed)
    print(f"share of z_dyna's variance over the Table 9 ranges carried by each component of e ({ckpt}):")
    for name, share in shares.items():
        print(f"  {name:<26} {share:6.3f}")
    if args.out:
        atomic_write_json(Path(args.out).with_suffix(".json"), {"checkpoint": str(ckpt), "shares": shares,
                                                              "samples": args.samples, "seed": args.seed})
    return 0


def _play(args) -> int:
    from dsr.evaluation.play import play

    print(play(args.run, args.out, seed=args.seed, steps=args.steps))
    return 0


def _teachers(s: str) -> dict:
    out = {}
    for item in filter(None, s.split(",")):
        task, sep, path = item.partition("=")
        if not sep or not task or not path:
            raise argparse.ArgumentTypeError(f"--teacher: expected TASK=CHECKPOINT[,TASK=CHECKPOINT], got {item!r}")
        out[task] = path
    return out


def _fidelity(args) -> int:
    from dsr.evaluation.prior_fidelity import format_fidelity, run_fidelity

    if args.trials < 1:
        raise ValueError(f"--trials: expected >= 1, got {args.trials}")
    for flag, v in (("--grid-xy-step-cm", args.grid_xy_step_cm), ("--grid-yaw-step-deg", args.grid_yaw_step_deg)):
        if not v > 0:
            raise ValueError(f"{flag}: expected > 0, got {v}")

    teachers = args.teacher
    if teachers is None:  # the shipped teachers, when the package has them
        from dsr.assets import find
        from dsr.data.demos import TASK_NAMES

        teachers = {t: str(p) for t in TASK_NAMES if (p := find("teacher", t, required=False)) is not None}
    rec = run_fidelity(args.checkpoint, args.data, args.out, train_data_dir=args.train_data, baselines=args.baselines,
                       teachers=teachers, clean_data_dir=args.clean_data, num_envs=args.num_envs, trials=args.trials,
                       grid_xy_step_cm=args.grid_xy_step_cm, grid_yaw_step_deg=args.grid_yaw_step_deg,
                       feasibility=not args.no_feasibility, seed=args.seed, device=args.device)
    print(format_fidelity(rec))
    return 0


def register_rl(rs) -> None:
    """Add the evaluation's commands to the ``rl`` group's subparsers ``rs`` (dsr.rl.commands.register's)."""
    from dsr.evaluation.joint_limits import register as register_joint_limits

    e = rs.add_parser("eval", help="SR / OTE / OOE over N envs x trials x seeds; Table 2-style md and csv")
    e.add_argument("runs", nargs="*", help="teacher or student run folders (their last checkpoint) or checkpoints")
    e.add_argument("--threads", type=int, default=1,
                   help="torch threads (default 1: the small networks and GRUs lose many times over to thread "
                        "contention when other jobs share the cores)")
    e.add_argument("--ensemble", action="store_true",
                   help="evaluate the given teacher runs as one policy: the mean of their actions (one row)")
    e.add_argument("--task", choices=task_names(), default=None, help="task of the --baseline methods")
    e.add_argument("--baseline", action="append", choices=ACTION_REPRESENTATIONS,
                   help="evaluate a representation with zero actions (kinematic_retargeting: no policy)")
    e.add_argument("--profile", default="cpu", metavar="NAME_OR_YAML",
                   help="the rl profile (a name of configs/rl/ or a YAML path) of the --baseline methods' "
                        "environment (default cpu); a run or checkpoint is evaluated with the config it was "
                        "trained with")
    e.add_argument("--num-envs", type=int, default=100)
    e.add_argument("--trials", type=int, default=10)
    e.add_argument("--seeds", type=int, default=10, help="seeds 0..K-1 (default 10)")
    e.add_argument("--references", choices=("bank", "prior", "data"), default=None)
    e.add_argument("--bank", default=None, help="evaluate every method on this bank's references")
    e.add_argument("--data", default=None, metavar="FOLDER",
                   help="evaluate every method on this folder's demonstrations (e.g. a held-out dsr data augment "
                        "set; implies --references data)")
    e.add_argument("--randomization", choices=("config", "on", "off"), default="config",
                   help="domain randomization of the evaluation: as each run's config (default), or on/off for all")
    e.add_argument("--contact-combine", choices=CONTACT_COMBINE_RULES, default=None,
                   help="how a randomized contact's friction and restitution come from its two sides (default: "
                        "each run's; see dsr.sim.randomization)")
    e.add_argument("--prior", default=None, help="prior checkpoint of --references prior (default: each run's)")
    e.add_argument("--push-cm", type=float, default=0.0,
                   help="push the object this far [cm] in a random horizontal direction at --push-step, before the "
                        "grasp (sim.push; default 0: off)")
    e.add_argument("--push-step", type=int, default=10, help="policy step of the push (default 10)")
    e.add_argument("--requery", action="store_true",
                   help="re-query the reference sampler when the object drifts before the grasp (sim.requery; a "
                        "bank or prior reference source)")
    e.add_argument("--blind-intrinsics", action="store_true",
                   help="Full teachers act with e held at its training mean, whatever object is drawn: with "
                        "--randomization on, what reading e is worth to them")
    e.add_argument("--out", default=None, help="writes OUT.json, OUT.md and OUT.csv")
    e.add_argument("--table3", action="store_true",
                   help="also OUT_table3.md/.csv: teacher/student x Full/w/o Contact/w/o Dynamics, adaptation metrics")
    e.add_argument("--no-progress", action="store_true")
    e.set_defaults(func=_eval)

    se = rs.add_parser("select", help="score every checkpoint of a run on validation references; the best by SR "
                                      "(RUN/selection.json)",
                       description="Score every checkpoint of a run on validation references; the best by SR "
                                   "(RUN/selection.json). No --profile: the run's own config (RUN/config.yaml).")
    se.add_argument("run", help="teacher run folder")
    se.add_argument("--data", default=None, metavar="FOLDER",
                    help="validation demonstrations (a dsr data augment set used neither for training nor testing)")
    se.add_argument("--bank", default=None, help="or a validation bank of prior references")
    se.add_argument("--references", choices=("bank", "prior", "data"), default=None)
    se.add_argument("--num-envs", type=int, default=100)
    se.add_argument("--trials", type=int, default=1)
    se.add_argument("--seeds", type=int, default=1, help="seeds 0..K-1 (default 1)")
    se.add_argument("--randomization", choices=("config", "on", "off"), default="config")
    se.add_argument("--threads", type=int, default=1)
    se.add_argument("--no-progress", action="store_true")
    se.set_defaults(func=_select)

    sn = rs.add_parser("sensitivity", help="SR with one group of Table 9 randomization terms at a time (the rest "
                                           "nominal): which term breaks a policy",
                       description="SR with one group of Table 9 randomization terms at a time (the rest nominal). "
                                   "No --profile: the checkpoint's own config.")
    sn.add_argument("run", help="a teacher or student run folder (its last checkpoint) or checkpoint")
    sn.add_argument("--groups", default=None,
                    help="comma-separated term groups (default all): " + ", ".join(TERM_GROUPS))
    sn.add_argument("--contact-combine", choices=CONTACT_COMBINE_RULES, default=None,
                    help="how a contact's friction and restitution come from its two sides (default: the run's)")
    sn.add_argument("--table9-ranges", action="store_true",
                    help="sample Table 9's ranges, not the run's own (e.g. a run trained on a narrower randomization)")
    sn.add_argument("--num-envs", type=int, default=100)
    sn.add_argument("--trials", type=int, default=2)
    sn.add_argument("--seeds", type=int, default=1, help="seeds 0..K-1 (default 1)")
    sn.add_argument("--references", choices=("bank", "prior", "data"), default=None)
    sn.add_argument("--bank", default=None)
    sn.add_argument("--data", default=None, metavar="FOLDER", help="evaluate on this folder's demonstrations")
    sn.add_argument("--threads", type=int, default=1)
    sn.add_argument("--leave-one-out", action="store_true",
                    help="rows of every term randomized but one group (held nominal), against 'all'")
    sn.add_argument("--sweep", type=int, default=None, metavar="K",
                    help="curves, not rows: SR with each group pinned at K values over its range (the run's, or "
                         "with --table9-ranges Table 9's), every other term nominal")
    sn.add_argument("--compare", nargs="+", default=[], metavar="RUN",
                    help="with --sweep: further runs or checkpoints of the same task (e.g. the student), a curve each")
    sn.add_argument("--kinematic-retargeting", action="store_true",
                    help="with --sweep: add the reference alone (zero residual), on the same references")
    sn.add_argument("--out", default=None, help="writes OUT.md, .csv, .json and .png (default RUN/sensitivity, "
                                                "with --sweep RUN/sensitivity_sweep)")
    sn.add_argument("--no-progress", action="store_true")
    sn.set_defaults(func=_sensitivity)

    lt = rs.add_parser("latent", help="what a Full teacher's z_dyna encodes: the share of its variance over the "
                                      "run's Table 9 ranges that each component of e carries")
    lt.add_argument("run", help="a Full teacher run folder (its last checkpoint) or checkpoint")
    lt.add_argument("--samples", type=int, default=20000, help="draws of e (default 20000)")
    lt.add_argument("--seed", type=int, default=0)
    lt.add_argument("--out", default=None, help="writes OUT.json")
    lt.set_defaults(func=_latent)

    tb = rs.add_parser("table", help="merge eval .json results into one Table 2-style md/csv")
    tb.add_argument("results", nargs="+")
    tb.add_argument("--out", required=True)
    tb.add_argument("--title", default=None)
    tb.add_argument("--style", choices=("table2", "table3"), default="table2",
                    help="table2: methods x tasks; table3: teacher/student x ablations, adaptation metrics")
    tb.add_argument("--pool-runs", action="store_true",
                    help="a cell holds all the runs given for it (the seeds of one recipe): their mean SR, each "
                         "run's SR and the spread (without it, two results for one cell are an error)")
    tb.set_defaults(func=_table)

    py = rs.add_parser("play", help="render one rollout of a run's policy to mp4 (where rendering works)",
                       description="Render one rollout of a run's policy to mp4. No --profile: the checkpoint's "
                                   "own config.")
    py.add_argument("run", help="run folder or checkpoint")
    py.add_argument("--out", required=True, help="mp4 path")
    py.add_argument("--seed", type=int, default=0)
    py.add_argument("--steps", type=int, default=None)
    py.set_defaults(func=_play)

    register_joint_limits(rs)


def register_prior(sub) -> None:
    """Add ``fidelity`` to the ``prior`` group's subparsers ``sub`` (dsr.prior.commands.register's)."""
    f = sub.add_parser("fidelity", help="how faithful a prior is to held-out data: reconstruction against PCA, jerk, "
                                        "Table 1 grid, feasibility in the sim, task validity, memorization",
                       description="How faithful a prior is to held-out data (docs/prior_fidelity/). No --profile: "
                                   "the priors run with their checkpoints' configs, the feasibility rollouts with "
                                   "the teachers' checkpoint configs.")
    f.add_argument("checkpoint", help="prior checkpoint (e.g. runs/prior/mmfp/checkpoint.pt)")
    f.add_argument("--data", required=True, help="held-out augmented data (a data root holding augmented/)")
    f.add_argument("--out", required=True, help="output folder: fidelity.json, fidelity.md, the figures")
    f.add_argument("--train-data", default=None, help="the data the checkpoint was trained on (PCA baseline, memorization)")
    f.add_argument("--clean-data", default=None, metavar="FOLDER",
                   help="the held-out data's noise-free twin (the same commands under the noise_free data profile): "
                        "the reconstruction of the signal, without the keypoints' sensor noise")
    f.add_argument("--baselines", nargs="*", default=[], help="further prior checkpoints (TC-VAE, DiT-Full) to measure beside it")
    f.add_argument("--teacher", type=_teachers, default=None,
                   help="TASK=CHECKPOINT[,...] teachers for the feasibility section (default: the shipped teachers)")
    f.add_argument("--num-envs", type=int, default=None, help="environments per task (default: one per held-out trajectory)")
    f.add_argument("--trials", type=int, default=1)
    f.add_argument("--grid-xy-step-cm", type=float, default=5.0, help="Table 1 grid step in x, y [cm] (default 5)")
    f.add_argument("--grid-yaw-step-deg", type=float, default=10.0, help="Table 1 grid step in yaw [deg] (default 10)")
    f.add_argument("--no-feasibility", action="store_true", help="skip the simulated feasibility section")
    f.add_argument("--seed", type=int, default=0)
    f.add_argument("--device", default="cpu")
    f.set_defaults(func=_fidelity)
