#!/usr/bin/env python3
"""Ship run checkpoints as the package's assets (``python/dsr/assets/``): strip the optimizer and training state,
copy them in, record each in ``manifest.json`` (kind, task, profile, seed, git commit, the exact command that
trained it, sha256, size) and check the total stays under 50 MB.

    python scripts/ship_checkpoints.py \
        --prior runs/prior/mmfp/checkpoint.pt --prior-command "dsr prior train --data data --out runs/prior --methods mmfp" \
        --teacher bowl=runs/rl/bowl --teacher-command bowl="dsr rl train --task bowl --bank runs/banks/bowl.npz ..." \
        --student bowl=runs/student/bowl/model_100.pt --student-command bowl="dsr student train ..." \
        --baseline bowl=runs/rl/bowl_joint_absolute --baseline-command bowl="dsr rl train --action joint_absolute ..." \
        --profile cpu --seed 0

A baseline's action representation is read from its checkpoint's config.

A run folder stands for its last ``model_<it>.pt``. ``--assets DIR`` ships elsewhere (default: the package's own
folder, or $DSR_ASSETS_DIR). Entries already in the manifest for other files are kept (``--replace`` drops them).
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "python"))


def _pair(value, flag):
    task, sep, rest = value.partition("=")
    if not sep:
        raise SystemExit(f"{flag}: expected TASK=VALUE, got {value!r}")
    return task, rest


def _pairs(values, flag):
    return dict(_pair(v, flag) for v in values or [])


def _action_of(checkpoint) -> str:
    """The action representation a policy checkpoint was trained with (its ``dsr_config``)."""
    import torch

    cfg = torch.load(checkpoint, map_location="cpu", weights_only=False).get("dsr_config") or {}
    if "action" not in cfg:
        raise SystemExit(f"{checkpoint}: not a dsr policy checkpoint (its dsr_config names no action)")
    return cfg["action"]


def main(argv=None) -> int:
    from dsr.assets import MAX_TOTAL_BYTES, ship_checkpoints
    from dsr.rl.train import latest_checkpoint

    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--prior", help="prior checkpoint (runs/prior/mmfp/checkpoint.pt)")
    p.add_argument("--prior-method", default="mmfp")
    p.add_argument("--prior-command", default="")
    p.add_argument("--teacher", action="append", help="TASK=RUN_FOLDER_OR_PT (repeatable)")
    p.add_argument("--teacher-command", action="append", help="TASK=COMMAND (repeatable)")
    p.add_argument("--student", action="append", help="TASK=RUN_FOLDER_OR_PT (repeatable)")
    p.add_argument("--student-command", action="append", help="TASK=COMMAND (repeatable)")
    p.add_argument("--baseline", action="append", help="TASK=RUN_FOLDER_OR_PT of another action representation "
                   "(repeatable; several per task: one flag each, matched to --baseline-command in order)")
    p.add_argument("--baseline-command", action="append", help="TASK=COMMAND (repeatable, in --baseline's order)")
    p.add_argument("--profile", default="cpu")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--assets", default=None, help="assets folder (default: the package's dsr/assets)")
    p.add_argument("--max-mb", type=float, default=MAX_TOTAL_BYTES / 2**20)
    p.add_argument("--replace", action="store_true", help="drop the manifest's other entries")
    a = p.parse_args(argv)

    def ckpt(path):
        q = Path(path)
        found = latest_checkpoint(q) if q.is_dir() else q
        if found is None:
            raise SystemExit(f"{path}: no model_*.pt checkpoint in this folder")
        return found

    specs = []
    if a.prior:
        specs.append({"kind": "prior", "source": a.prior, "method": a.prior_method, "profile": a.profile,
                      "seed": a.seed, "command": a.prior_command})
    for kind, runs, cmds in (("teacher", a.teacher, a.teacher_command), ("student", a.student, a.student_command)):
        commands = _pairs(cmds, f"--{kind}-command")
        for task, run in _pairs(runs, f"--{kind}").items():
            specs.append({"kind": kind, "source": ckpt(run), "task": task, "method": "task_residual",
                          "profile": a.profile, "seed": a.seed, "command": commands.get(task, "")})
    baselines, baseline_cmds = a.baseline or [], a.baseline_command or []
    if baseline_cmds and len(baseline_cmds) != len(baselines):
        p.error(f"--baseline-command: expected one per --baseline ({len(baselines)}), got {len(baseline_cmds)}")
    for i, v in enumerate(baselines):
        task, run = _pair(v, "--baseline")
        cmd_task, cmd = _pair(baseline_cmds[i], "--baseline-command") if baseline_cmds else (task, "")
        if cmd_task != task:
            p.error(f"--baseline-command {i + 1}: its task {cmd_task!r} is not its --baseline's {task!r}")
        source = ckpt(run)
        specs.append({"kind": "baseline", "source": source, "task": task, "method": _action_of(source),
                      "profile": a.profile, "seed": a.seed, "command": cmd})
    if not specs:
        p.error("nothing to ship: give --prior, --teacher, --student and/or --baseline")
    ship_checkpoints(specs, a.assets, max_total_bytes=int(a.max_mb * 2**20), replace=a.replace)
    return 0


if __name__ == "__main__":
    sys.exit(main())
