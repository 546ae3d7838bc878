"""``dsr rl train|plot|bank``: the teacher's commands. The ``rl`` group's other commands are registered into it by
the packages above the teacher: ``rl distill`` by dsr.student.commands, ``rl eval|select|sensitivity|table|play|
joint-limits`` by dsr.evaluation.commands (dsr.cli)."""
from __future__ import annotations

import argparse

from dsr.sim.config import ACTION_REPRESENTATIONS
from dsr.tasks.registry import task_names


class RaisingParser(argparse.ArgumentParser):
    """An ArgumentParser whose errors are ValueErrors (not a usage message and SystemExit): the options of a
    recorded command line (dsr.retrain)."""

    def error(self, message):
        raise ValueError(f"{self.prog}: {message}")


def train_options(argv: list) -> argparse.Namespace:
    """The parsed options of a ``dsr rl train`` command line (``argv`` without ``dsr rl train``), as the command
    line parses them (for ``train_from_args``).

    Raises:
        ValueError: an unknown or malformed option, naming it.
    """
    p = RaisingParser(prog="dsr rl train", add_help=False)
    _add_train_arguments(p)
    return p.parse_args(list(argv))


def train_from_args(args, log=print):
    """dsr.rl.train.train_teacher with the parsed arguments of a ``rl train`` command line."""
    from dsr.rl.train import train_teacher

    return train_teacher(args.task, args.action, args.profile, out=args.out, iterations=args.iterations,
                         num_envs=args.num_envs, seed=args.seed, threads=args.threads, device=args.device,
                         backend=args.backend, device_env=args.device_env, references=args.references,
                         bank=args.bank, data=args.data, prior=args.prior, ablation=args.ablation,
                         init_from=args.init_from, resume=args.resume, progress=not args.no_progress,
                         max_wall_s=args.max_wall_s, log=log)


def _train(args) -> int:
    train_from_args(args)
    return 0


def _plot(args) -> int:
    from dsr.rl.plots import plot_training_curves, plot_training_diagnostics

    plot = plot_training_diagnostics if args.diagnostics else plot_training_curves
    print(plot(args.runs, args.out, labels=args.labels, **({"x": args.x} if args.x else {})))
    return 0


def _bank(args) -> int:
    from dsr.references.banks import write_task_bank

    write_task_bank(args.prior, args.out, args.task, args.num, seed=args.seed, device=args.device)
    return 0


def _add_train_arguments(t) -> None:
    """The options of ``rl train`` (shared with train_options)."""
    t.add_argument("--task", choices=task_names(), default="bowl")
    t.add_argument("--action", choices=ACTION_REPRESENTATIONS, default="task_residual")
    t.add_argument("--profile", default="cpu", metavar="NAME_OR_YAML",
                   help="rl profile: a name of configs/rl/ (tiny: seconds, for tests; cpu: this 2-core CPU; paper: "
                        "App. C on a GPU; recipes such as cpu_nodr) or a YAML path (default cpu)")
    t.add_argument("--out", default=None, help="run folder (default runs/rl/<task>_<action>_<profile>_s<seed>)")
    t.add_argument("--iterations", type=int, default=None)
    t.add_argument("--num-envs", type=int, default=None)
    t.add_argument("--seed", type=int, default=None)
    t.add_argument("--threads", type=int, default=None)
    t.add_argument("--device", default=None, help="torch device of the learner (and of the warp backend)")
    t.add_argument("--backend", choices=("rollout", "warp"), default=None,
                   help="physics: rollout (CPU threads, default) or warp (MuJoCo Warp; pip install '.[warp]')")
    t.add_argument("--device-env", choices=("auto", "on", "off"), default=None,
                   help="the policy step in torch on --device (auto: with --backend warp and task_residual)")
    t.add_argument("--references", choices=("bank", "prior", "data"), default=None)
    t.add_argument("--bank", default=None, help="a reference bank .npz (dsr rl bank)")
    t.add_argument("--data", default=None, metavar="FOLDER",
                   help="train on this folder's demonstrations (dsr data demos/augment output; implies "
                        "--references data)")
    t.add_argument("--prior", default=None, help="a prior checkpoint (to generate the bank or query at reset)")
    t.add_argument("--ablation", choices=("full", "no_contact", "no_dynamics"), default="full")
    t.add_argument("--init-from", default=None, metavar="CKPT_OR_RUN",
                   help="start a new run from this teacher checkpoint's (a run folder: its last checkpoint's) actor "
                        "and critic (fine-tuning; optimizer fresh; the profile's init_critic: false keeps the critic "
                        "fresh)")
    t.add_argument("--resume", action="store_true", help="continue the run in --out from its last checkpoint")
    t.add_argument("--no-progress", action="store_true")
    t.add_argument("--max-wall-s", type=float, default=None, metavar="S",
                   help="also stop after the first iteration that ends S seconds after learning began, with its "
                        "checkpoint (a stop condition of this process; not saved in the run's config)")


def register(sub):
    """Add the ``rl`` command group to ``dsr``'s subparsers with the teacher's commands; returns the group's
    subparsers."""
    rl = sub.add_parser("rl", help="teacher PPO, evaluation harness, tables, rollouts")
    rs = rl.add_subparsers(dest="rl_command", required=True)

    t = rs.add_parser("train", help="train (or --resume) a privileged teacher with PPO")
    _add_train_arguments(t)
    t.set_defaults(func=_train)

    pl = rs.add_parser("plot", help="reward and success curves of training runs (Figure 4 style)")
    pl.add_argument("runs", nargs="+", help="run folders (holding progress.csv) or progress.csv files")
    pl.add_argument("--out", required=True, help="PNG path")
    pl.add_argument("--labels", nargs="*", default=None)
    pl.add_argument("--diagnostics", action="store_true",
                    help="PPO's state instead: return, success, value and surrogate losses, learning rate, action "
                         "std, entropy and the tracking terms against iterations")
    pl.add_argument("--x", choices=("env_steps", "iteration", "wall_s"), default=None,
                    help="x axis: env steps (default of the curves), iterations (default of --diagnostics) or "
                         "wall-clock time in minutes (wall_s: the time-to-success figure)")
    pl.set_defaults(func=_plot)

    b = rs.add_parser("bank", help="prior references for initial poses drawn from the task's initial region",
                      description="Prior references for initial object poses drawn from the task's initial region. "
                                  "No --profile: the prior runs with its checkpoint's config; --num and --seed "
                                  "set the bank.")
    b.add_argument("--prior", required=True, help="prior checkpoint (e.g. runs/prior/mmfp/checkpoint.pt)")
    b.add_argument("--task", choices=task_names(), required=True)
    b.add_argument("--num", type=int, default=1024)
    b.add_argument("--seed", type=int, default=0)
    b.add_argument("--device", default="cpu")
    b.add_argument("--out", required=True)
    b.set_defaults(func=_bank)
    return rs
