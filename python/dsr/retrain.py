"""``dsr demo --retrain``: reproduce the shipped checkpoints by running the project's own commands in order, then
ship them (``dsr.assets.ship_checkpoints``).

The commands, for a profile (``cpu``: the shipped checkpoints; ``tiny``: tests and smoke runs), a seed and a run
folder ``R``::

    dsr data demos   --out R/data --seed S
    dsr data augment --out R/data --seed S [--num-per-task K]
    dsr prior train  --data R/data --out R/prior --config P --methods mmfp --seed S
    dsr rl bank      --prior R/prior/mmfp/checkpoint.pt --task T --num M --seed S --out R/banks/T.npz     (per task)
    dsr rl train     --task T --action task_residual --profile P' --seed S --references bank
                     --bank R/banks/T.npz --out R/rl/T                                                  (per task)
    <the student command of the manifest>                                                        (per task, if any)

P' is the profile's teacher profile (``PROFILES``: cpu -> cpu_nodr).

The student's distillation is not part of this code base's fixed pipeline; its command string is taken from the
existing manifest's student entries, with ``{teacher}`` (the new teacher run folder), ``{bank}``, ``{task}``,
``{seed}``, ``{profile}``, ``{out}`` (R/student/T) and ``{root}`` (R) substituted.
Every command runs in this process through ``dsr.cli.main`` and is recorded verbatim in the manifest.
"""
from __future__ import annotations

import shlex
import time
from dataclasses import dataclass, field
from pathlib import Path

__all__ = ["RetrainStep", "retrain_steps", "retrain", "PROFILES"]

#: per profile: the prior config, the augmented trajectories per task (None: the data config's), the bank size and
#: the teacher's RL profile (cpu: ``cpu_nodr``, randomization off, as the shipped teachers: from scratch with Table 9
#: randomization on, the cpu budget does not learn the bowl; docs/experiments.md, "Randomization and sensitivity
#: (Table 9)")
PROFILES = {"cpu": {"prior": "cpu", "augment": None, "bank": 1024, "teacher": "cpu_nodr"},
            "paper": {"prior": "paper", "augment": None, "bank": 1024, "teacher": "paper"},
            "tiny": {"prior": "tiny", "augment": 4, "bank": 16, "teacher": "tiny"}}


@dataclass
class RetrainStep:
    stage: str
    argv: list  #: arguments of ``dsr`` (without the program name)
    task: str | None = None
    produces: dict = field(default_factory=dict)  #: {"kind": ..., "path": ...} for the checkpoints to ship

    @property
    def command(self) -> str:
        return "dsr " + shlex.join(self.argv)


def _student_template(assets_root, task):
    from dsr.assets import AssetError, load_manifest

    try:
        entries = load_manifest(assets_root).entries("student", task)
    except AssetError:
        return None
    return entries[0].command if entries and entries[0].command else None


def retrain_steps(root, tasks, profile: str = "cpu", seed: int = 0, assets_root=None, progress: bool = True,
                  students: dict | None = None) -> list:
    """The ordered commands (see the module docstring). ``students``: task -> command template (None: from the
    manifest in ``assets_root``)."""
    if profile not in PROFILES:
        raise ValueError(f"profile: expected one of {list(PROFILES)}, got {profile!r}")
    p, R, s = PROFILES[profile], Path(root), str(seed)
    quiet = [] if progress else ["--no-progress"]
    data, prior = R / "data", R / "prior" / "mmfp" / "checkpoint.pt"
    steps = [RetrainStep("data", ["data", "demos", "--out", str(data), "--seed", s]),
             RetrainStep("data", ["data", "augment", "--out", str(data), "--seed", s]
                         + (["--num-per-task", str(p["augment"])] if p["augment"] else [])),
             RetrainStep("prior", ["prior", "train", "--data", str(data), "--out", str(R / "prior"), "--config",
                                   p["prior"], "--methods", "mmfp", "--seed", s] + quiet,
                         produces={"kind": "prior", "path": str(prior), "method": "mmfp"})]
    for task in tasks:
        steps.append(RetrainStep("bank", ["rl", "bank", "--prior", str(prior), "--task", task, "--num", str(p["bank"]),
                                          "--seed", s, "--out", str(R / "banks" / f"{task}.npz")], task))
    for task in tasks:
        run = R / "rl" / task
        steps.append(RetrainStep("teacher", ["rl", "train", "--task", task, "--action", "task_residual", "--profile",
                                             p["teacher"], "--seed", s, "--references", "bank", "--bank",
                                             str(R / "banks" / f"{task}.npz"), "--out", str(run)] + quiet, task,
                                 produces={"kind": "teacher", "path": str(run), "method": "task_residual"}))
    for task in tasks:
        tmpl = (students or {}).get(task) if students is not None else _student_template(assets_root, task)
        if not tmpl:
            continue
        fill = {"teacher": str(R / "rl" / task), "bank": str(R / "banks" / f"{task}.npz"), "task": task, "seed": s,
                "profile": profile, "out": str(R / "student" / task), "root": str(R)}
        cmd = tmpl.format_map(fill)
        argv = shlex.split(cmd)
        if argv and argv[0] == "dsr":
            argv = argv[1:]
        steps.append(RetrainStep("student", argv, task,
                                 produces={"kind": "student", "path": str(R / "student" / task),
                                           "method": "task_residual"}))
    return steps


def retrain(root="runs/retrain", tasks=None, profile: str = "cpu", seed: int = 0, assets_root=None,
            progress: bool = True, log=print, ship: bool = True, students: dict | None = None) -> dict:
    """Runs ``retrain_steps`` in order (stopping at the first failure, naming the command), then ships the
    prior, the teachers and the students it produced into ``assets_root`` (the package's assets by default)."""
    from dsr.assets import ship_checkpoints
    from dsr.cli import main
    from dsr.data.demos import TASK_NAMES
    from dsr.io_utils import atomic_write_json
    from dsr.rl.train import latest_checkpoint

    tasks = list(tasks or TASK_NAMES)
    steps = retrain_steps(root, tasks, profile, seed, assets_root, progress, students)
    Path(root).mkdir(parents=True, exist_ok=True)
    times = []
    for i, st in enumerate(steps, 1):
        log(f"[retrain {i}/{len(steps)}] {st.command}")
        t0 = time.perf_counter()
        try:
            rc = main(st.argv)
        except SystemExit as e:  # argparse: an unknown command (e.g. the student's, where it is not installed)
            rc = e.code if isinstance(e.code, int) else 2
        dt = time.perf_counter() - t0
        times.append({"command": st.command, "wall_s": dt, "rc": rc})
        atomic_write_json(Path(root) / "retrain_log.json", {"profile": profile, "seed": seed, "steps": times})
        if rc != 0:
            raise RuntimeError(f"retrain: `{st.command}` failed with exit status {rc}")
        log(f"[retrain {i}/{len(steps)}] done in {dt:.1f} s")
    specs = []
    for st in steps:
        if not st.produces:
            continue
        path = Path(st.produces["path"])
        src = latest_checkpoint(path) if path.is_dir() else path
        if src is None or not Path(src).is_file():
            raise FileNotFoundError(f"retrain: `{st.command}` left no checkpoint in {path}")
        specs.append({"kind": st.produces["kind"], "source": str(src), "task": st.task,
                      "method": st.produces["method"], "profile": profile, "seed": seed, "command": st.command})
    manifest = ship_checkpoints(specs, assets_root, log=log) if ship else None
    return {"steps": times, "specs": specs, "manifest": manifest}
