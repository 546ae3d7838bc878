"""``dsr demo --retrain``: reproduce the shipped checkpoints by running the project's own stages in order (the
commands below, as calls of the functions behind them), then ship them (``dsr.assets.ship_checkpoints``).

The commands, for a profile (``cpu``: the shipped checkpoints; ``tiny``: tests and smoke runs; ``paper``: the
paper's sizes, whose teacher needs a CUDA device), a seed and a run folder ``R``::

    dsr data demos   --out R/data --seed S --profile P
    dsr data augment --out R/data --seed S --profile P
    dsr prior train  --data R/data --out R/prior --config P --methods mmfp --seed S
    dsr rl bank      --prior R/prior/mmfp/checkpoint.pt --task T --num M --seed S --out R/banks/T.npz     (per task)
    dsr rl train     --task T --action task_residual --profile P' --seed S --references bank
                     --bank R/banks/T.npz --out R/rl/T                                                  (per task)
    <the student command of the manifest>                                                        (per task, if any)

P is the profile's name in configs/data/ and configs/prior/, P' its teacher profile (``PROFILES``: cpu ->
cpu_nodr_prior, the watering can's cpu_nodr_prior_can; ``teacher_profile``).

The student's distillation is not part of this code base's fixed pipeline; its command string is taken from the
existing manifest's student entries, with ``{teacher}`` (the new teacher run folder), ``{bank}``, ``{task}``,
``{seed}``, ``{profile}``, ``{out}`` (R/student/T) and ``{root}`` (R) substituted; it must be a ``dsr rl distill``
command (its options are parsed as the command line parses them).

Every step runs in this process by calling the stage's Python function (``RetrainStep.target``: the function
the command's handler calls, with the same arguments), and records the equivalent command line, built from those
arguments, in the manifest. A failing step raises its own exception, with a note naming the step's command.
"""
from __future__ import annotations

import importlib
import shlex
import time
from dataclasses import dataclass, field
from pathlib import Path

__all__ = ["RetrainStep", "retrain_steps", "retrain", "PROFILES", "teacher_profile", "split_chain", "chain_command",
           "demos_step", "augment_step", "prior_step",
           "bank_step", "teacher_step", "check_teacher_device"]

#: per profile: the data profile (configs/data/), the prior profile, the bank size and the teacher's RL profile
#: (cpu: ``cpu_nodr_prior``, the shipped teachers' recipe, randomization off: from scratch with Table 9
#: randomization on, the cpu budget does not learn the bowl; docs/experiments.md, "Randomization and sensitivity
#: (Table 9)")
#: ``teacher_per_task``: the few tasks whose teacher takes another profile, each with its reason in that profile's
#: header (the watering can explores at std 0.1, at 0.25 its training episodes rarely succeed, and trains 800
#: iterations, since at the actor's fixed rate it is still gaining at 200; the bowl trains under Table 9
#: randomization, where the teachers trained without it keep about half their SR)
PROFILES = {"cpu": {"data": "cpu", "prior": "cpu", "bank": 1024, "teacher": "cpu_nodr_prior",
                    "teacher_per_task": {"watering_can": "cpu_nodr_prior_can", "bowl": "cpu_dr_prior_bowl"}},
            "paper": {"data": "paper", "prior": "paper", "bank": 1024, "teacher": "paper"},
            "tiny": {"data": "tiny", "prior": "tiny", "bank": 16, "teacher": "tiny"}}


@dataclass
class RetrainStep:
    stage: str
    argv: list  #: the equivalent arguments of ``dsr`` (without the program name), built from ``kwargs``
    task: str | None = None
    produces: dict = field(default_factory=dict)  #: {"kind": ..., "path": ...} for the checkpoints to ship
    target: str = ""  #: the stage function, ``module:name``; it takes ``kwargs`` and ``log``
    kwargs: dict = field(default_factory=dict)

    @property
    def command(self) -> str:
        return chain_command(split_chain(self.argv))

    def run(self, log=print):
        """Calls the stage function with the step's arguments; returns what it returns."""
        module, _, name = self.target.partition(":")
        return getattr(importlib.import_module(module), name)(**self.kwargs, log=log)


def _options(kwargs: dict) -> list:
    """The command line options of a stage function's keyword arguments (the CLI's option names, with dashes):
    ``--name value``; a list as one comma-separated value; ``--name`` for True; None and False left out;
    ``progress=False`` as ``--no-progress``."""
    argv = []
    for k, v in kwargs.items():
        flag = "--" + k.replace("_", "-")
        if k == "progress":
            argv += [] if v else ["--no-progress"]
        elif v is None or v is False:
            continue
        elif v is True:
            argv.append(flag)
        elif isinstance(v, (list, tuple)):
            argv += [flag, ",".join(map(str, v))]
        else:
            argv += [flag, str(v)]
    return argv


def _step(stage: str, words: list, target: str, kwargs: dict, task=None, produces=None) -> RetrainStep:
    return RetrainStep(stage, list(words) + _options(kwargs), task, produces or {}, target, kwargs)


def demos_step(out, seed: int, profile: str = "cpu") -> RetrainStep:
    """``dsr data demos``: dsr.data.generate.write_demos."""
    return _step("data", ["data", "demos"], "dsr.data.generate:write_demos",
                 {"out": str(out), "seed": seed, "profile": profile})


def augment_step(out, seed: int, profile: str = "cpu", num_per_task: int | None = None) -> RetrainStep:
    """``dsr data augment``: dsr.data.generate.write_augmented."""
    return _step("data", ["data", "augment"], "dsr.data.generate:write_augmented",
                 {"out": str(out), "seed": seed, "profile": profile, "num_per_task": num_per_task})


def prior_step(data, out, config: str, method: str, seed: int, progress: bool = True) -> RetrainStep:
    """``dsr prior train`` of one method: dsr.prior.training.train_priors."""
    return _step("prior", ["prior", "train"], "dsr.prior.training:train_priors",
                 {"data": str(data), "out": str(out), "config": config, "methods": [method], "seed": seed,
                  "progress": progress},
                 produces={"kind": "prior", "path": str(Path(out) / method / "checkpoint.pt"), "method": method})


def bank_step(prior, task: str, num: int, seed: int, out) -> RetrainStep:
    """``dsr rl bank``: dsr.references.banks.write_task_bank."""
    return _step("bank", ["rl", "bank"], "dsr.references.banks:write_task_bank",
                 {"prior": str(prior), "task": task, "num": num, "seed": seed, "out": str(out)}, task)


def teacher_step(task: str, action: str, profile: str, seed: int, bank, out, ablation: str = "full",
                 progress: bool = True) -> RetrainStep:
    """``dsr rl train`` on a bank's references: dsr.rl.train.train_teacher."""
    kwargs = {"task": task, "action": action, "profile": profile, "seed": seed, "references": "bank",
              "bank": str(bank), "out": str(out)}
    if ablation != "full":
        kwargs["ablation"] = ablation
    kwargs["progress"] = progress
    return _step("teacher", ["rl", "train"], "dsr.rl.train:train_teacher", kwargs, task,
                 produces={"kind": "teacher", "path": str(out), "method": action})


def chain_command(parts: list) -> str:
    """The command line of a chain's parts (each argv without ``dsr``), joined by ``&&``."""
    return " && ".join("dsr " + shlex.join(part) for part in parts)


def split_chain(argv: list) -> list:
    """``argv`` split at its ``&&`` tokens into the command lines of a chain (each without ``dsr``)."""
    parts, part = [], []
    for a in argv:
        if a == "&&":
            parts.append(part)
            part = []
        else:
            part.append(a)
    parts.append(part)
    return [p[1:] if p and p[0] == "dsr" else p for p in parts]


def run_student_command(argv: list, log=print):
    """Runs a student step's command (``argv`` without ``dsr``): a ``rl distill`` command line, through
    dsr.student.distill.distill_student with its options, or a chain (``&&``) of ``rl train`` command lines (a
    fine-tune of the teacher, dsr.rl.train.train_teacher) ending in that ``rl distill``. Every part is parsed
    before the first runs; returns what the distillation returns."""
    from dsr.rl.commands import train_from_args, train_options
    from dsr.student.commands import distill_options
    from dsr.student.distill import distill_student

    parts = split_chain(argv)
    runs = []
    for i, part in enumerate(parts):
        last = i == len(parts) - 1
        if last and list(part[:2]) == ["rl", "distill"]:
            runs.append(lambda o=distill_options(part[2:]): distill_student(**o, log=log))
        elif not last and list(part[:2]) == ["rl", "train"]:
            runs.append(lambda o=train_options(part[2:]): train_from_args(o, log=log))
        else:
            raise ValueError(f"retrain: the student command `{chain_command(parts)}` "
                             "is not a `dsr rl distill` command, or a chain of `dsr rl train` commands ending in "
                             "one (the student stage of this code base)")
    out = None
    for run in runs:
        out = run()
    return out




def check_teacher_device(rl_profile: str, profile: str) -> None:
    """Raises ValueError when the teacher profile ``rl_profile`` (of the pipeline profile ``profile``) trains on a
    CUDA device and this machine has none (``paper``: 8192 environments on cuda), before any stage has run."""
    from dsr.config_loader import read_yaml_profile

    d, path = read_yaml_profile("rl", rl_profile)
    device = str(d.get("device", "cpu"))
    if device.startswith("cuda"):
        import torch

        if not torch.cuda.is_available():
            raise ValueError(f"--profile {profile}: its teacher profile {path} trains on {device} "
                             f"({d.get('num_envs', '?')} environments) and this machine has no CUDA device; run it "
                             "on a GPU machine, or use --profile cpu (the shipped checkpoints' profile)")


def teacher_profile(profile: str, task: str) -> str:
    """The RL profile of ``task``'s teacher under the pipeline profile ``profile`` (``PROFILES``)."""
    p = PROFILES[profile]
    return p.get("teacher_per_task", {}).get(task, p["teacher"])


def _student_template(assets_root, task):
    from dsr.assets import AssetError, load_manifest

    try:
        entries = load_manifest(assets_root).entries("student", task)
    except AssetError:
        return None
    return entries[0].command if entries and entries[0].command else None


def retrain_steps(root, tasks, profile: str = "cpu", seed: int = 0, assets_root=None, progress: bool = True,
                  students: dict | None = None) -> list:
    """The ordered steps (see the module docstring). ``students``: task -> command template (None: from the
    manifest in ``assets_root``)."""
    if profile not in PROFILES:
        raise ValueError(f"profile: expected one of {list(PROFILES)}, got {profile!r}")
    p, R = PROFILES[profile], Path(root)
    data = R / "data"
    prior = prior_step(data, R / "prior", p["prior"], "mmfp", seed, progress)
    steps = [demos_step(data, seed, p["data"]), augment_step(data, seed, p["data"]), prior]
    for task in tasks:
        steps.append(bank_step(prior.produces["path"], task, p["bank"], seed, R / "banks" / f"{task}.npz"))
    for task in tasks:
        steps.append(teacher_step(task, "task_residual", teacher_profile(profile, task), seed, R / "banks" / f"{task}.npz",
                                  R / "rl" / task, progress=progress))
    for task in tasks:
        tmpl = (students or {}).get(task) if students is not None else _student_template(assets_root, task)
        if not tmpl:
            continue
        fill = {"teacher": str(R / "rl" / task), "bank": str(R / "banks" / f"{task}.npz"), "task": task,
                "seed": str(seed), "profile": profile, "out": str(R / "student" / task), "root": str(R)}
        argv = shlex.split(tmpl.format_map(fill))
        if argv and argv[0] == "dsr":
            argv = argv[1:]
        steps.append(RetrainStep("student", argv, task,
                                 produces={"kind": "student", "path": str(R / "student" / task),
                                           "method": "task_residual"},
                                 target="dsr.retrain:run_student_command", kwargs={"argv": argv}))
    return steps


def retrain(root="runs/retrain", tasks=None, profile: str = "cpu", seed: int = 0, assets_root=None,
            progress: bool = True, log=print, ship: bool = True, students: dict | None = None) -> dict:
    """Runs ``retrain_steps`` in order (stopping at the first failure: its exception, with a note naming the
    command), then ships the prior, the teachers and the students it produced into ``assets_root`` (the
    package's assets by default)."""
    from dsr.assets import ship_checkpoints
    from dsr.data.demos import TASK_NAMES
    from dsr.io_utils import atomic_write_json
    from dsr.rl.train import latest_checkpoint

    tasks = list(tasks or TASK_NAMES)
    steps = retrain_steps(root, tasks, profile, seed, assets_root, progress, students)
    for rl_profile in sorted({teacher_profile(profile, t) for t in tasks}):
        check_teacher_device(rl_profile, profile)
    Path(root).mkdir(parents=True, exist_ok=True)
    times = []
    for i, st in enumerate(steps, 1):
        log(f"[retrain {i}/{len(steps)}] {st.command}")
        t0 = time.perf_counter()
        try:
            st.run(log)
        except Exception as e:
            times.append({"command": st.command, "wall_s": time.perf_counter() - t0,
                          "error": f"{type(e).__name__}: {e}"})
            atomic_write_json(Path(root) / "retrain_log.json", {"profile": profile, "seed": seed, "steps": times})
            e.add_note(f"retrain step {i}/{len(steps)}: {st.command}")
            raise
        dt = time.perf_counter() - t0
        times.append({"command": st.command, "wall_s": dt})
        atomic_write_json(Path(root) / "retrain_log.json", {"profile": profile, "seed": seed, "steps": times})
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
