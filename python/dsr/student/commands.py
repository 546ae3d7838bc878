"""``dsr rl distill``: the student's command, registered into the ``rl`` group (dsr.cli), and ``distill_options``,
the same options parsed from a recorded command line (dsr.retrain)."""
from __future__ import annotations

__all__ = ["distill_options", "register"]


def _distill_options(args) -> dict:
    """The keyword arguments of dsr.student.distill.distill_student from ``rl distill``'s options."""
    return {"teacher": list(args.teacher), "profile": args.profile, "out": args.out, "iterations": args.iterations,
            "num_envs": args.num_envs, "seed": args.seed, "threads": args.threads, "device": args.device,
            "ablation": args.ablation, "bank": args.bank, "resume": args.resume, "progress": not args.no_progress}


def _distill(args) -> int:
    from dsr.student.distill import distill_student

    distill_student(**_distill_options(args))
    return 0


def distill_options(argv: list) -> dict:
    """The keyword arguments of dsr.student.distill.distill_student for the options of a ``dsr rl distill``
    command line (``argv`` without ``dsr rl distill``), parsed as the command line parses them.

    Raises:
        ValueError: an unknown or malformed option, naming it.
    """
    from dsr.rl.commands import RaisingParser

    p = RaisingParser(prog="dsr rl distill", add_help=False)
    _add_distill_arguments(p)
    return _distill_options(p.parse_args(list(argv)))


def _add_distill_arguments(d) -> None:
    """The options of ``rl distill`` (shared with distill_options)."""
    d.add_argument("--teacher", required=True, nargs="+",
                   help="teacher run folder (its last model_*.pt) or checkpoint; several: the student imitates "
                        "their mean action (same task, action and ablation; the first initializes the actor)")
    d.add_argument("--profile", default="cpu", metavar="NAME_OR_YAML",
                   help="student profile: a name of configs/student/ (tiny: seconds, for tests; cpu: this 2-core "
                        "CPU; paper: App. C on a GPU) or a YAML path (default cpu)")
    d.add_argument("--out", default=None, help="run folder (default runs/student/<task>_<ablation>_<profile>_s<seed>)")
    d.add_argument("--iterations", type=int, default=None)
    d.add_argument("--num-envs", type=int, default=None)
    d.add_argument("--seed", type=int, default=None)
    d.add_argument("--threads", type=int, default=None)
    d.add_argument("--device", default=None)
    d.add_argument("--ablation", choices=("full", "no_contact", "no_dynamics"), default=None,
                   help="a check: the student's ablation is its teacher's")
    d.add_argument("--bank", default=None,
                   help="reference bank (dsr rl bank) to distill on in place of the teacher's; needed for a "
                        "shipped teacher, whose bank was on the machine that trained it")
    d.add_argument("--resume", action="store_true", help="continue the run in --out from its last checkpoint")
    d.add_argument("--no-progress", action="store_true")


def register(rs) -> None:
    """Add ``distill`` to the ``rl`` group's subparsers ``rs`` (dsr.rl.commands.register's)."""
    d = rs.add_parser("distill", help="distill a teacher into the deployable student (DAgger, or --resume)")
    _add_distill_arguments(d)
    d.set_defaults(func=_distill)
