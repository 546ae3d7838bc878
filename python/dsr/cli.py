"""The ``dsr`` command line."""
from __future__ import annotations

import argparse
import sys

__all__ = ["main", "run"]


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="dsr", description="DexSynRefine: HOI demonstrations to dexterous robot actions.")
    sub = parser.add_subparsers(dest="command", required=True)
    from dsr import demo_commands

    demo_commands.register(sub)

    from dsr.data import calibrate_commands, commands

    data = sub.add_parser("data", help="HOI data: demonstrations, augmentation, validation, plots, calibration")
    data_sub = data.add_subparsers(dest="data_command", required=True)
    commands.register(data_sub)
    calibrate_commands.register(data_sub)

    from dsr.evaluation import commands as evaluation_commands
    from dsr.prior import commands as prior_commands
    from dsr.rl import commands as rl_commands
    from dsr.student import commands as student_commands

    # a group's commands come from the packages they belong to: `rl distill` from the student, `rl eval` and
    # `prior fidelity` from the evaluation, so that no package imports one above it (tests/test_package_layers.py)
    prior_sub = prior_commands.register(sub)
    evaluation_commands.register_prior(prior_sub)
    rl_sub = rl_commands.register(sub)
    student_commands.register(rl_sub)
    evaluation_commands.register_rl(rl_sub)
    from dsr.deploy import commands as deploy_commands
    deploy_commands.register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if getattr(args, "num_envs", 1) is not None and getattr(args, "num_envs", 1) < 1:
        parser.error(f"--num-envs must be >= 1, got {args.num_envs}")
    return args.func(args)


def run() -> int:
    """The console entry point: ``main`` with bad input (a bad file, config or value) reported as one line
    ``dsr: error: ...`` and exit status 2 instead of a traceback. ``main`` itself raises, for programmatic use."""
    try:
        return main()
    except (ValueError, FileNotFoundError, NotADirectoryError, IsADirectoryError, PermissionError) as e:
        print(f"dsr: error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(run())
