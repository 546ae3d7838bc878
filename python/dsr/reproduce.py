"""``dsr reproduce``: the paper's simulation tables regenerated in our simulator, written to ``docs/results.md``
beside the paper's numbers (``configs/paper/results.yaml``), with a summary table, the plots and the commands.
Two sources:

- run folders under a runs root (the default; ``--train`` trains what is missing);
- ``--assets [DIR]``: the shipped checkpoints (``dsr.assets``: the package's folder, ``$DSR_ASSETS_DIR`` or DIR).
  Per task, the shipped prior samples a fresh bank of held-out references (``dsr rl bank``, seed ``--seed`` + 1,
  the training banks' being 0; one reference per episode of a cell; cached under ``<runs>/reproduce/banks/``,
  named by the prior's sha256, seed and size), and kinematic retargeting, the task's shipped teacher and its
  shipped student are evaluated on those same references with randomization off (kinematic retargeting in the
  simulator settings the task's policy was trained with, as ``dsr demo`` does). Table 1 (left) and the jerk come
  from the shipped prior; a task without a shipped teacher or student shows '-' there, said in the notes.

``--readme PATH`` also writes the summary table, with one line naming the command and the commit, between the
lines ``<!-- results:begin -->`` and ``<!-- results:end -->`` of PATH (README.md), atomically; a file without
them is an error before anything is evaluated.

Runs root layout (what ``--train`` writes, and what the project's commands write with these ``--out``)::

    <runs>/data/                         dsr data demos|augment
    <runs>/prior/<method>/checkpoint.pt  dsr prior train --out <runs>/prior            (mmfp, tcvae, ditfull)
    <runs>/banks/<task>[_<method>].npz   dsr rl bank                                   (the mmfp bank: no suffix)
    <runs>/rl/<name>/model_*.pt          dsr rl train --out <runs>/rl/<name>           (any name: the run's config
                                         gives task and action, its checkpoint the ablation, its bank the prior)
    <runs>/student/<name>/*.pt           student runs (evaluated through dsr.evaluation.harness.evaluate(checkpoint=))

Tables: the summary (per task: kinematic retargeting, the teacher and the student SR beside the paper's
task-space residual and kinematic retargeting SR, and the episodes per cell); Table 1 left
(``dsr.prior.report.run_evaluation``: first-frame wrist error under the pose sweep) and the jerk comparison;
Table 1 right (task-space residual teachers on hammer trained on HOI-MMFP vs DiT-Full references); Table 2 (every
action representation on every task, all on the same references, plus kinematic retargeting); Table 3 (teacher
and student, full / no_contact / no_dynamics). A cell without a run is '-' and said so. Every number goes to
``<out>.json`` first; the markdown and the README block are rendered from that json only.

Plots: per task, the teacher runs' training curves against env steps (``training_<task>.png``) and their training
success against wall-clock minutes (``time_to_success_<task>.png``, the paper's Figure 4), from their
``progress.csv``; with ``--assets``, from ``progress/teacher_<task>.csv`` beside ``--out`` or else the shipped
teacher's run folder (the manifest's ``source``) where it exists on this machine.

Budgets (``BUDGETS``): ``small`` (16 environments x 1 trial x 2 seeds, a coarse prior sweep), ``readme`` (100 x 2
x 1: 200 episodes per cell, the project's held-out evaluations, and the paper's sweep), ``full`` (the paper's
100 x 10 x 10); the ``tiny`` profile shrinks any budget to seconds (tests).
"""
from __future__ import annotations

import dataclasses
import json
import shlex
import time
from dataclasses import dataclass, field
from pathlib import Path

from dsr.sim.config import ACTION_NAMES, TABLE2_ORDER

__all__ = ["ReproduceConfig", "reproduce", "render_markdown", "render_summary", "readme_block", "read_readme_block",
           "write_readme_block", "discover_runs", "BUDGETS", "fmt", "README_MARKERS"]

BUDGETS = {"small": {"num_envs": 16, "trials": 1, "seeds": 2, "xy_step_cm": 5.0, "yaw_step_deg": 15.0,
                     "max_episode_steps": 0},
           # the project's held-out evaluations: 200 episodes per cell, the paper's prior sweep
           "readme": {"num_envs": 100, "trials": 2, "seeds": 1, "xy_step_cm": 1.0, "yaw_step_deg": 5.0,
                      "max_episode_steps": 0},
           "full": {"num_envs": 100, "trials": 10, "seeds": 10, "xy_step_cm": 1.0, "yaw_step_deg": 5.0,
                    "max_episode_steps": 0},
           # the tiny profile (tests): 2 environments, 8-step episodes, a 3 x 3-pose sweep
           "tiny": {"num_envs": 2, "trials": 1, "seeds": 1, "xy_step_cm": 20.0, "yaw_step_deg": 30.0,
                    "max_episode_steps": 8}}
TASK_ORDER = ("bottle", "watering_can", "bowl", "hammer", "book")  # the paper's column order
ABLATIONS = ("full", "no_contact", "no_dynamics")
ABLATION_TASKS = ("hammer", "watering_can")
PRIOR_NAMES = {"mmfp": "HOI-MMFP", "tcvae": "TC-VAE", "ditfull": "DiT-Full"}
#: the lines of README.md between which ``--readme`` writes the summary table
README_MARKERS = ("<!-- results:begin -->", "<!-- results:end -->")


@dataclass
class ReproduceConfig:
    profile: str = "cpu"
    budget: str = "small"
    out: str = "docs/results.md"
    runs: str = "runs"
    prior_runs: str = ""
    rl_runs: list = field(default_factory=list)
    student_runs: list = field(default_factory=list)
    tasks: tuple = ()
    train: bool = False
    seed: int = 0
    images: str = ""
    progress: bool = True
    #: evaluate the shipped checkpoints (dsr.assets) instead of run folders; ``assets_dir`` '' : the package's
    #: assets folder or $DSR_ASSETS_DIR
    assets: bool = False
    assets_dir: str = ""
    readme: str = ""  #: a file whose results block (README_MARKERS) gets the summary table

    def command(self) -> str:
        a = ["dsr", "reproduce", "--profile", self.profile, "--budget", self.budget, "--out", self.out, "--runs",
             self.runs, "--seed", str(self.seed)]
        a += ["--assets"] + ([self.assets_dir] if self.assets_dir else []) if self.assets else []
        a += ["--readme", self.readme] if self.readme else []
        a += ["--prior-runs", self.prior_runs] if self.prior_runs else []
        a += ["--rl-runs", *self.rl_runs] if self.rl_runs else []
        a += ["--student-runs", *self.student_runs] if self.student_runs else []
        a += ["--tasks", *self.tasks] if self.tasks else []
        a += ["--images", self.images] if self.images else []
        a += ["--train"] if self.train else []
        return shlex.join(a)


def fmt(kind: str, v) -> str:
    """The one formatting of every number in results.md (the test parses these back)."""
    if v is None:
        return "-"
    return {"sr": "{:.1f}", "ote": "{:.3f}", "ooe": "{:.1f}", "pos": "{:.4f}", "rot": "{:.2f}",
            "jerk": "{:.1f}"}[kind].format(v)


# -- discovery ---------------------------------------------------------------------------------------------------
def _policy_checkpoint(folder: Path):
    from dsr.rl.train import latest_checkpoint

    if folder.is_file():
        return folder
    ck = latest_checkpoint(folder)
    if ck is None:
        pts = sorted(folder.glob("*.pt"), key=lambda p: p.stat().st_mtime)
        ck = pts[-1] if pts else None
    return ck


def _prior_method_of(cfg_dict: dict) -> str:
    """The prior behind a run's references: the bank's recorded method, else the prior checkpoint's folder name."""
    import numpy as np

    r = cfg_dict.get("references", {})
    if r.get("source") == "data":
        return "data"
    if r.get("bank") and Path(r["bank"]).is_file():
        with np.load(r["bank"], allow_pickle=False) as z:
            if "method" in z.files:
                return str(z["method"])
    if r.get("prior_checkpoint"):
        return Path(r["prior_checkpoint"]).parent.name
    return "unknown"


def discover_runs(folders, kind: str) -> list:
    """Policy run descriptions {path, checkpoint, task, action, ablation, prior, kind} of run folders (or .pt)."""
    import torch

    out = []
    for f in folders:
        f = Path(f)
        ck_path = _policy_checkpoint(f)
        if ck_path is None:
            continue
        ck = torch.load(ck_path, map_location="cpu", weights_only=False)
        if not isinstance(ck, dict) or "dsr_config" not in ck:
            continue
        d = ck["dsr_config"]
        abl = ck.get("dsr_ablation") or next((a for a in ABLATIONS if f.name.endswith(a)), "full")
        out.append({"path": str(f), "checkpoint": str(ck_path), "task": d["task"], "action": d["action"],
                    "ablation": abl, "prior": _prior_method_of(d), "kind": kind})
    return out


def _subfolders(root: Path) -> list:
    return sorted(p for p in root.iterdir() if p.is_dir()) if root.is_dir() else []


# -- training plan -----------------------------------------------------------------------------------------------
def training_plan(cfg: ReproduceConfig, tasks) -> list:
    """(step, produces) of the runs ``--train`` makes when missing, in order: each step a
    ``dsr.retrain.RetrainStep`` (the stage function, its arguments and the equivalent command line)."""
    from dsr.retrain import PROFILES, augment_step, bank_step, demos_step, prior_step, teacher_step

    R, s, prof = Path(cfg.runs), cfg.seed, cfg.profile
    p = PROFILES[prof]
    data, prior = R / "data", R / "prior"
    plan = [(demos_step(data, s, p["data"]), data / "demos"),
            (augment_step(data, s, p["data"]), data / "augmented" / "dataset.json")]
    for m in ("mmfp", "tcvae", "ditfull"):
        plan.append((prior_step(data, prior, p["prior"], m, s, cfg.progress), prior / m / "checkpoint.pt"))

    def bank(task, method):
        path = R / "banks" / (f"{task}.npz" if method == "mmfp" else f"{task}_{method}.npz")
        return bank_step(prior / method / "checkpoint.pt", task, p["bank"], s, path), path

    def teacher(task, action, bank_path, name, ablation="full"):
        return (teacher_step(task, action, prof, s, bank_path, R / "rl" / name, ablation, cfg.progress),
                R / "rl" / name)

    for task in tasks:
        step, path = bank(task, "mmfp")
        plan.append((step, path))
        for action in TABLE2_ORDER[1:]:
            plan.append(teacher(task, action, path, f"{task}_{action}"))
        if task == "hammer":
            b2 = bank(task, "ditfull")
            plan.append(b2)
            plan.append(teacher(task, "task_residual", b2[1], f"{task}_task_residual_ditfull"))
        if task in ABLATION_TASKS:
            for abl in ABLATIONS[1:]:
                plan.append(teacher(task, "task_residual", path, f"{task}_task_residual_{abl}", abl))
    return plan


def _run_missing(plan, log, profile: str = "cpu") -> list:
    """Runs the plan's steps whose output is missing (a teacher run without checkpoints, an incomplete prior);
    a failing step raises its own exception, with a note naming its command. A missing teacher whose profile needs
    a CUDA device this machine lacks is an error before any step runs (dsr.retrain.check_teacher_device)."""
    from dsr.retrain import check_teacher_device
    from dsr.rl.train import latest_checkpoint

    missing = []
    for step, produces in plan:
        p = Path(produces)
        done = (latest_checkpoint(p) is not None) if step.stage == "teacher" else p.exists()
        if step.stage == "prior" and p.is_file():
            from dsr.prior.checkpoint import load_checkpoint

            done = bool(load_checkpoint(p).get("complete"))
        if not done:
            missing.append(step)
    for rl_profile in dict.fromkeys(st.kwargs["profile"] for st in missing if st.stage == "teacher"):
        check_teacher_device(rl_profile, profile)
    ran = []
    for step in missing:
        log(f"[train] {step.command}")
        t0 = time.perf_counter()
        try:
            step.run(log)
        except Exception as e:
            e.add_note(f"reproduce --train: {step.command}")
            raise
        ran.append({"command": step.command, "wall_s": time.perf_counter() - t0})
    return ran


# -- evaluation --------------------------------------------------------------------------------------------------
def reproduce(cfg: ReproduceConfig | None = None, log=print, **overrides) -> dict:
    """Evaluates what the runs root holds (training what is missing with ``train``), or with ``assets`` the
    shipped checkpoints, writes ``<out>.json``, the plots and ``<out>`` (markdown, rendered from the json), and
    with ``readme`` the summary table into that file's results block. Returns the json dict."""
    import yaml

    from dsr.io_utils import atomic_write_json, atomic_write_text
    from dsr.paths import config_dir

    cfg = dataclasses.replace(cfg or ReproduceConfig(), **overrides)
    budgets = [b for b in BUDGETS if b != "tiny"]
    if cfg.budget not in budgets:
        raise ValueError(f"budget: expected one of {budgets}, got {cfg.budget!r}")
    if cfg.profile not in ("cpu", "paper", "tiny"):
        raise ValueError(f"profile: expected cpu, paper or tiny, got {cfg.profile!r}")
    if cfg.assets:
        clash = [flag for flag, on in (("--train", cfg.train), ("--prior-runs", cfg.prior_runs),
                                       ("--rl-runs", cfg.rl_runs), ("--student-runs", cfg.student_runs)) if on]
        if clash:
            raise ValueError(f"--assets evaluates the shipped checkpoints; {', '.join(clash)} name run folders: "
                             "give one or the other")
        if cfg.seed + 1 == 0:
            raise ValueError("--seed: --assets draws its fresh references with --seed + 1, which must not be the "
                             "training banks' seed 0")
    if cfg.readme:
        read_readme_block(cfg.readme)  # a missing block is an error before the (long) evaluation
    budget = dict(BUDGETS["tiny" if cfg.profile == "tiny" else cfg.budget])
    tasks = [t for t in TASK_ORDER if not cfg.tasks or t in cfg.tasks]
    out_md = Path(cfg.out)
    out_json = out_md.with_suffix(".json")
    images = Path(cfg.images) if cfg.images else out_md.parent / "images" / "results"
    images.mkdir(parents=True, exist_ok=True)
    t_all = time.perf_counter()
    from dsr.assets import git_commit

    commit = git_commit()  # of the code that runs: before this run rewrites its own outputs in the tree

    tables = (_from_assets if cfg.assets else _from_runs)(cfg, tasks, budget, images, out_json, log)
    extra_meta = tables.pop("meta", {})
    left_out = [t for t in TASK_ORDER if t not in tasks]
    if left_out:
        tables["notes"].append(f"Summary: {', '.join(left_out)} not evaluated in this run (--tasks).")

    paper = yaml.safe_load(config_dir("paper", "results.yaml").read_text())
    res = {"meta": {"command": cfg.command(), "mode": "assets" if cfg.assets else "runs", "profile": cfg.profile,
                    "budget": cfg.budget, "budget_values": budget, "runs": str(cfg.runs), "out": str(cfg.out),
                    "readme": str(cfg.readme), "git_commit": commit,
                    "date": time.strftime("%Y-%m-%d %H:%M:%S"), "wall_s": None, "tasks": tasks, **extra_meta},
           **tables}
    res["meta"]["wall_s"] = time.perf_counter() - t_all
    atomic_write_json(out_json, res)
    saved = json.loads(out_json.read_text())
    md = render_markdown(saved, paper, out_md.parent)
    atomic_write_text(out_md, md)
    log(md)
    log(f"wrote {out_md} and {out_json} ({res['meta']['wall_s']:.0f} s)")
    if cfg.readme:
        write_readme_block(cfg.readme, readme_block(saved, paper))
        log(f"wrote the results block of {cfg.readme}")
    return res


def _eval_kw(cfg, budget) -> tuple[dict, dict | None]:
    ev_kw = {"num_envs": budget["num_envs"], "trials": budget["trials"], "seeds": range(budget["seeds"]),
             "progress": cfg.progress}
    sim = {"max_episode_steps": budget["max_episode_steps"]} if budget["max_episode_steps"] else None
    return ev_kw, sim


def _eval_cmd(cfg, budget, target, refs, task=None, randomization=None) -> str:
    """The ``dsr rl eval`` command of one evaluation: ``target`` a checkpoint, or None for kinematic retargeting."""
    ref = f"--bank {refs['bank']}" if refs.get("source") == "bank" else f"--references {refs['source']}"
    base = f"--task {task} --baseline kinematic_retargeting --profile {cfg.profile}" if target is None else target
    return (f"dsr rl eval {base} {ref} --num-envs {budget['num_envs']} --trials {budget['trials']} "
            f"--seeds {budget['seeds']}" + (f" --randomization {randomization}" if randomization else ""))


def _summary_cell(r) -> dict | None:
    """A summary cell: the success rate and sample size of an evaluation's json (None: no evaluation)."""
    if not r:
        return None
    return {"sr": r["sr"], "episodes": r["episodes"], "distinct_references": r.get("distinct_references", 0),
            "checkpoint": r.get("checkpoint", "")}


def _time_to_success(runs, labels, task, images, what) -> str:
    """The time-to-success plot of a task's teacher runs (run folders or progress.csv files): training success
    against wall-clock minutes (the paper's Figure 4)."""
    from dsr.rl.plots import plot_training_curves

    return str(plot_training_curves(runs, images / f"time_to_success_{task}.png", labels=labels, x="wall_s",
                                    title=f"{task}: {what} against wall-clock time"))


def _from_runs(cfg, tasks, budget, images, out_json, log) -> dict:
    """The tables of the run folders under ``cfg.runs`` (training what is missing with ``cfg.train``)."""
    from dsr.evaluation.harness import evaluate

    R = Path(cfg.runs)
    notes, commands = [], [cfg.command()]

    trained = _run_missing(training_plan(cfg, tasks), log, cfg.profile) if cfg.train else []

    # Table 1 (left) and the jerk comparison
    prior_root = Path(cfg.prior_runs) if cfg.prior_runs else R / "prior"
    methods = [m for m in ("mmfp", "tcvae", "ditfull") if (prior_root / m / "checkpoint.pt").is_file()]
    table1, jerk = {}, {}
    if methods:
        table1, jerk = _prior_tables(prior_root, methods, budget, cfg.seed, images, out_json, commands)
        missing = [m for m in PRIOR_NAMES if m not in methods]
        if missing:
            notes.append(f"Table 1: no trained prior for {', '.join(PRIOR_NAMES[m] for m in missing)} in {prior_root}.")
    else:
        notes.append(f"Table 1 and jerk: no prior checkpoints in {prior_root} (<method>/checkpoint.pt).")

    # policy runs
    teachers = discover_runs(cfg.rl_runs or _subfolders(R / "rl"), "teacher")
    students = discover_runs(cfg.student_runs or _subfolders(R / "student"), "student")
    teachers = [r for r in teachers if r["task"] in tasks]
    students = [r for r in students if r["task"] in tasks]
    ev_kw, sim = _eval_kw(cfg, budget)

    def eval_refs(task):
        b = R / "banks" / f"{task}.npz"
        if b.is_file():
            return {"source": "bank", "bank": str(b)}
        own = next((r for r in teachers if r["task"] == task and r["prior"] in ("mmfp", "data")
                    and r["action"] == "task_residual" and r["ablation"] == "full"), None)
        if own is not None:
            import torch

            return dict(torch.load(own["checkpoint"], map_location="cpu", weights_only=False)["dsr_config"]["references"])
        return {"source": "data"}

    def ev_cmd(target, refs, task=None):
        return _eval_cmd(cfg, budget, target, refs, task)

    table2 = []
    for task in tasks:
        refs = eval_refs(task)
        runs = [r for r in teachers if r["task"] == task and r["ablation"] == "full" and r["prior"] in ("mmfp", "data")]
        if not runs:
            continue
        log(f"Table 2, {task}: kinematic retargeting + {len(runs)} teacher run(s)")
        table2.append(evaluate(task, "kinematic_retargeting", references=refs, profile=cfg.profile, sim=sim,
                               **ev_kw).to_json())
        commands.append(ev_cmd(None, refs, task))
        for r in runs:
            res = evaluate(None, None, checkpoint=r["checkpoint"], references=refs, sim=sim, label=r["action"], **ev_kw)
            table2.append({**res.to_json(), "run": r["path"]})
            commands.append(ev_cmd(r["checkpoint"], refs))
    if not table2:
        notes.append("Table 2: no teacher runs found.")
    missing_t2 = [f"{t}/{a}" for t in tasks for a in TABLE2_ORDER[1:]
                  if not any(x["task"] == t and x["method"] == a for x in table2)]
    if table2 and missing_t2:
        notes.append(f"Table 2: no run for {', '.join(missing_t2)}.")

    # Table 1 (right): task-space residual teachers on hammer by prior
    table1_right = {}
    for r in teachers:
        if r["task"] == "hammer" and r["action"] == "task_residual" and r["ablation"] == "full":
            method = "mmfp" if r["prior"] == "data" else r["prior"]
            hit = next((x for x in table2 if x.get("run") == r["path"]), None)
            if hit is None:
                hit = evaluate(None, None, checkpoint=r["checkpoint"], sim=sim, label=method, **ev_kw).to_json()
                commands.append(ev_cmd(r["checkpoint"], {"source": "its own references"}))
            table1_right[method] = hit
    if not table1_right:
        notes.append("Table 1 (right): no task-space residual teacher on hammer.")

    # Table 3: teacher and student under the ablations
    table3 = {"teacher": {}, "student": {}}
    for kind, runs in (("teacher", teachers), ("student", students)):
        for r in runs:
            if r["action"] != "task_residual" or r["prior"] not in ("mmfp", "data"):
                continue
            hit = next((x for x in table2 if x.get("run") == r["path"]), None) if kind == "teacher" else None
            if hit is None:
                refs = eval_refs(r["task"])
                hit = {**evaluate(None, None, checkpoint=r["checkpoint"], references=refs, sim=sim,
                                  label=f"{kind} {r['ablation']}", **ev_kw).to_json(), "run": r["path"]}
                commands.append(ev_cmd(r["checkpoint"], refs))
            table3[kind].setdefault(r["ablation"], {})[r["task"]] = hit
    if not students:
        notes.append("Table 3: no student runs (the student rows are skipped; give --student-runs or put them in "
                     f"{R / 'student'}).")
    if not any(a != "full" for a in table3["teacher"]):
        notes.append("Table 3: no teacher ablation runs (no_contact / no_dynamics).")

    # the summary: kinematic retargeting, the task-space residual teacher and its student per task
    t2 = {(r["method"], r["task"]): r for r in table2}
    summary = {t: {"kinematic_retargeting": _summary_cell(t2.get(("kinematic_retargeting", t))),
                   "teacher": _summary_cell(table3["teacher"].get("full", {}).get(t)),
                   "student": _summary_cell(table3["student"].get("full", {}).get(t))} for t in tasks}

    # plots: Figure 4-style training curves per task, against env steps and against wall-clock time
    plots = sorted(str(p) for p in images.glob("prior_fig*.png"))
    from dsr.rl.plots import plot_training_curves

    for task in tasks:
        runs = [r for r in teachers if r["task"] == task and r["ablation"] == "full" and Path(r["path"]).is_dir()
                and (Path(r["path"]) / "progress.csv").is_file()]
        if runs:
            labels = [r["action"] + ("" if r["prior"] in ("mmfp", "data") else f" ({r['prior']})") for r in runs]
            plots.append(str(plot_training_curves([r["path"] for r in runs], images / f"training_{task}.png",
                                                  labels=labels)))
            plots.append(_time_to_success([r["path"] for r in runs], labels, task, images, "teacher training success"))
    return {"summary": {"source": "runs", "tasks": summary}, "table1_left": table1, "jerk": jerk,
            "table1_right": table1_right, "table2": table2, "table3": table3, "notes": notes, "commands": commands,
            "trained": trained, "plots": plots}


def _prior_tables(prior, methods, budget, seed, images, out_json, commands) -> tuple[dict, dict]:
    """Table 1 (left) and the jerk rows of ``prior`` (a ``dsr prior train`` folder, or one checkpoint file)."""
    from dsr.prior.report import run_evaluation

    ev_out = out_json.parent / (out_json.stem + "_prior_eval")
    ev = run_evaluation(prior, ev_out, methods=methods, xy_step_cm=budget["xy_step_cm"],
                        yaw_step_deg=budget["yaw_step_deg"], seed=seed, images=images, log=lambda *_: None)
    table1, jerk = {}, {}
    for m, r in ev["results"].items():
        table1[m] = {k: r[k] for k in ("pos_mean", "pos_std", "rot_mean", "rot_std", "n")}
        jerk[m] = {k: r["jerk"][k] for k in ("trans_rms", "trans_rms_std", "rot_rms", "rot_rms_std")}
    file_ = Path(prior).is_file()
    commands.append(f"dsr prior eval {prior}" + (f" --out {ev_out}" if file_ else f" --methods {','.join(methods)}")
                    + f" --xy-step-cm {budget['xy_step_cm']:g} --yaw-step-deg {budget['yaw_step_deg']:g} --seed {seed}")
    return table1, jerk


def _kr_sim(checkpoint, sim: dict) -> dict:
    """The sim overrides a shipped policy was trained with under ``sim`` (whose randomization switch wins), so that
    kinematic retargeting is scored in the simulator settings of the task's policy (as ``dsr demo`` does)."""
    import torch

    from dsr.config_loader import deep_merge

    trained = torch.load(checkpoint, map_location="cpu", weights_only=False)["dsr_config"].get("sim", {}) or {}
    return deep_merge(trained, sim)


def _from_assets(cfg, tasks, budget, images, out_json, log) -> dict:
    """The tables of the shipped checkpoints: per task, a fresh bank of held-out references from the shipped
    prior (seed ``cfg.seed + 1``, one reference per episode of a cell, cached under ``<runs>/reproduce/banks``),
    on which kinematic retargeting, the shipped teacher, the shipped student and the shipped baselines (Table 2's
    other representations) are evaluated with randomization off; Table 1 (left) and the jerk of the shipped
    prior."""
    from dsr.assets import AssetError, load_manifest, verify
    from dsr.evaluation.harness import evaluate
    from dsr.prior.api import Prior
    from dsr.retrain import bank_step

    notes, commands = [], [cfg.command()]
    manifest = load_manifest(cfg.assets_dir or None)
    priors = manifest.entries("prior")
    if not priors:
        raise AssetError(f"{manifest.root / 'manifest.json'} lists no prior checkpoint; create it with "
                         "`dsr demo --retrain`")
    prior_entry = priors[0]
    prior_path = verify(prior_entry, manifest.root)
    prior = Prior.load(prior_path)
    method = prior.method
    known = set(prior.task_names.values())

    table1, jerk = _prior_tables(prior_path, [method], budget, cfg.seed, images, out_json, commands)
    others = [PRIOR_NAMES[m] for m in PRIOR_NAMES if m != method]
    notes.append(f"Table 1: the shipped prior is {PRIOR_NAMES.get(method, method)}; {' and '.join(others)} are not "
                 "shipped (their rows need run folders: `dsr reproduce --runs`).")

    skipped = [t for t in tasks if t not in known]
    if skipped:
        notes.append(f"Not evaluated: {', '.join(skipped)} (not tasks of the shipped prior {prior_entry.file}).")
    tasks = [t for t in tasks if t in known]
    ev_kw, sim = _eval_kw(cfg, budget)
    sim = {**(sim or {}), "randomization": {"enabled": False}}
    n = budget["num_envs"] * budget["trials"] * budget["seeds"]  # one reference per episode of a cell
    bank_seed = cfg.seed + 1  # the training banks' seed is 0: these references are held out
    bank_dir = Path(cfg.runs) / "reproduce" / "banks"

    table2, table3, table1_right, summary, banks, shipped = [], {"teacher": {}, "student": {}}, {}, {}, {}, {}
    plots = sorted(str(p) for p in images.glob("prior_fig*.png"))
    for task in tasks:
        entries = {k: (manifest.entries(k, task) or [None])[0] for k in ("teacher", "student")}
        paths = {k: verify(e, manifest.root) for k, e in entries.items() if e is not None}
        shipped[task] = {k: e.file for k, e in entries.items() if e is not None}
        bank = bank_dir / f"{task}_{prior_entry.sha256[:12]}_s{bank_seed}_n{n}.npz"
        step = bank_step(prior_path, task, n, bank_seed, bank)
        commands.append(step.command)
        if bank.is_file():
            log(f"{task}: the cached references {bank}")
        else:
            step.run(log)
        banks[task] = str(bank)
        refs = {"source": "bank", "bank": str(bank)}
        first = paths.get("teacher") or paths.get("student")
        kr_sim = _kr_sim(first, sim) if first is not None else sim
        log(f"{task}: kinematic retargeting, " + (", ".join(f"the shipped {k}" for k in paths) or "no shipped policy")
            + f" on {n} references")
        kr = evaluate(task, "kinematic_retargeting", references=refs, profile=cfg.profile, sim=kr_sim,
                      **ev_kw).to_json()
        commands.append(_eval_cmd(cfg, budget, None, refs, task, "off"))
        table2.append(kr)
        row = {"kinematic_retargeting": _summary_cell(kr), "teacher": None, "student": None}
        for kind, path in paths.items():
            r = {**evaluate(None, None, checkpoint=path, references=refs, sim=sim, label=f"shipped {kind}",
                            **ev_kw).to_json(), "run": str(path), "profile": entries[kind].profile}
            commands.append(_eval_cmd(cfg, budget, str(path), refs, randomization="off"))
            row[kind] = _summary_cell(r)
            table3[kind].setdefault(r["ablation"] or "full", {})[task] = r
            if kind == "teacher":
                table2.append(r)
                if task == "hammer" and r["method"] == "task_residual" and r["ablation"] in ("", "full"):
                    table1_right[method] = r
        summary[task] = row
        for entry in manifest.entries("baseline", task):  # Table 2's other action representations
            path = verify(entry, manifest.root)
            shipped[task].setdefault("baselines", []).append(entry.file)
            table2.append({**evaluate(None, None, checkpoint=path, references=refs, sim=sim,
                                      label=f"shipped baseline ({entry.method})", **ev_kw).to_json(), "run": str(path),
                           "profile": entry.profile})
            commands.append(_eval_cmd(cfg, budget, str(path), refs, randomization="off"))
        # the teacher's training log: docs' copy beside --out, else its run folder where it was trained here
        source = entries["teacher"].source if entries["teacher"] else ""
        progress = [p for p in (Path(cfg.out).parent / "progress" / f"teacher_{task}.csv",
                                Path(source).parent / "progress.csv" if source else None)
                    if p is not None and p.is_file()] if entries["teacher"] else []
        if progress:
            plots.append(_time_to_success(progress[:1], [f"shipped teacher ({entries['teacher'].method})"], task,
                                          images, "the shipped teacher's training success"))
    no_teacher = [t for t in tasks if "teacher" not in shipped[t]]
    no_student = [t for t in tasks if "student" not in shipped[t]]
    if no_teacher:
        notes.append(f"Summary, Tables 2 and 3: no shipped teacher for {', '.join(no_teacher)} (its cells are '-').")
    if no_student:
        notes.append(f"Summary and Table 3: no shipped student for {', '.join(no_student)} (its cells are '-').")
    missing = [f"{a} on {t}" for t in tasks for a in TABLE2_ORDER
               if not any(r["task"] == t and r["method"] == a for r in table2)]
    if missing:
        notes.append("Table 2: no shipped policy for " + ", ".join(missing)
                     + " (ship baselines, or give run folders: `dsr reproduce --runs`).")
    if "hammer" in tasks and not table1_right:
        notes.append("Table 1 (right): no shipped task-space residual teacher on hammer.")
    if not any(a not in ("", "full") for k in table3.values() for a in k):
        notes.append("Table 3: no shipped ablation policies (no_contact / no_dynamics; they need run folders).")
    meta = {"assets": {"root": str(manifest.root), "prior": prior_entry.file, "prior_sha256": prior_entry.sha256,
                       "shipped": shipped, "banks": banks, "bank_seed": bank_seed, "bank_size": n,
                       "randomization": "off"}}
    return {"meta": meta, "summary": {"source": "assets", "tasks": summary}, "table1_left": table1, "jerk": jerk,
            "table1_right": table1_right, "table2": table2, "table3": table3, "notes": notes,
            "commands": commands, "trained": [], "plots": plots}


# -- markdown ----------------------------------------------------------------------------------------------------
def _pm(kind, mean, std):
    return f"{fmt(kind, mean)} +/- {fmt(kind, std)}"


def _cells(r):
    return [fmt("sr", 100 * r["sr"]), fmt("ote", r["ote_m"]), fmt("ooe", r["ooe_deg"])] if r else ["-", "-", "-"]


def _paper_cells(v):
    return [fmt("sr", v[0]), fmt("ote", v[1]), fmt("ooe", v[2])] if v else ["-", "-", "-"]


def _summary_about(res: dict) -> str:
    """What the summary's cells are, in one sentence (the results page and the README block)."""
    m = res["meta"]
    if (res.get("summary") or {}).get("source") == "assets":
        a = m["assets"]
        return (f"kinematic retargeting, the shipped teacher and the shipped student of each task on the same "
                f"{a['bank_size']} fresh references from the shipped prior (seed {a['bank_seed']}; the training "
                f"banks' seed is 0), randomization off; '-': no shipped checkpoint for that task")
    return ("kinematic retargeting, the task-space residual teacher run and its full student of each task on the "
            "task's HOI-MMFP bank (Tables 2 and 3); '-': no run")


def render_summary(res: dict, paper: dict) -> list:
    """The summary table's markdown lines: one row per task (the paper's order) of our kinematic retargeting,
    teacher and student success rates beside the paper's task-space residual and kinematic retargeting ones
    (its Table 2), and the episodes behind each of our cells. From the json of ``reproduce`` only."""
    summary = res.get("summary") or {}
    who = "shipped " if summary.get("source") == "assets" else ""
    rows = summary.get("tasks") or {}
    p2 = paper["table2"]
    L = [f"| task | ours: kinematic retargeting SR (%) | ours: {who}teacher SR (%) | ours: {who}student SR (%) | "
         "paper: task-space residual SR (%) | paper: kinematic retargeting SR (%) | episodes per cell |",
         "|---|---:|---:|---:|---:|---:|---:|"]
    for t in TASK_ORDER:
        row = rows.get(t) or {}
        cells = [row.get(k) for k in ("kinematic_retargeting", "teacher", "student")]
        ours = [fmt("sr", 100 * c["sr"]) if c else "-" for c in cells]
        ps = [fmt("sr", (p2.get(a, {}).get(t) or [None])[0]) for a in ("task_residual", "kinematic_retargeting")]
        episodes = " / ".join(str(e) for e in sorted({c["episodes"] for c in cells if c})) or "-"
        L.append(f"| {t} | " + " | ".join(ours + ps) + f" | {episodes} |")
    return L


def readme_block(res: dict, paper: dict) -> str:
    """The README's results block: one line naming the command and the commit, then the summary table. From the
    json of ``reproduce`` only (``meta.out`` and ``meta.readme`` give the link to the results page)."""
    import os

    m = res["meta"]
    page = os.path.relpath(m["out"], os.path.dirname(m.get("readme") or "") or ".")
    line = (f"Success rate per task from `{m['command']}` at commit `{m['git_commit'] or 'unknown'}` (generated; do "
            f"not edit by hand): {_summary_about(res)}. Every table, with the notes and commands: [{page}]({page}).")
    return "\n".join([line, ""] + render_summary(res, paper)) + "\n"


def _block_span(text: str, path) -> tuple[int, int]:
    begin, end = README_MARKERS
    b, e = text.find(begin), text.find(end)
    if b < 0 or e < b or text.count(begin) != 1 or text.count(end) != 1:
        raise ValueError(f"{path}: no results block: expected the marker lines {begin} and {end}, once each and in "
                         "this order, around the text that `dsr reproduce --readme` replaces")
    return b + len(begin), e


def read_readme_block(path) -> str:
    """The text between the results markers of ``path`` (without the surrounding newlines); ValueError naming the
    file and the markers when they are missing."""
    text = Path(path).read_text()
    b, e = _block_span(text, path)
    return text[b:e].strip("\n")


def write_readme_block(path, block: str) -> Path:
    """Replaces the text between the results markers of ``path`` by ``block``, atomically."""
    from dsr.io_utils import atomic_write_text

    text = Path(path).read_text()
    b, e = _block_span(text, path)
    return atomic_write_text(path, text[:b] + "\n" + block.strip("\n") + "\n" + text[e:])


def render_markdown(res: dict, paper: dict, md_dir: Path) -> str:
    """The results page, from the json of ``reproduce`` and the paper's numbers only."""
    import os

    m = res["meta"]
    b = m["budget_values"]
    rel = lambda p: os.path.relpath(p, md_dir)  # noqa: E731
    L = ["# Results: the paper's simulation tables in our simulator", "",
         "Generated by `dsr reproduce`; do not edit by hand (rerun the command). Our numbers are those of the "
         "json written next to this file by:", "",
         f"    {m['command']}", "",
         f"Profile `{m['profile']}`, budget `{m['budget']}` ({b['num_envs']} environments x {b['trials']} trial(s) x "
         f"{b['seeds']} seed(s) per policy cell; prior sweep x, y +/-20 cm in {b['xy_step_cm']:g} cm steps, yaw "
         f"+/-30 deg in {b['yaw_step_deg']:g} deg steps"
         + (f"; episodes cut to {b['max_episode_steps']} steps" if b.get("max_episode_steps") else "")
         + f"), git commit `{m['git_commit'] or 'unknown'}`, {m['date']}, {m['wall_s']:.0f} s. "
         "The paper's numbers are those of its Isaac-based setup and real HOI data; ours come from this project's "
         "MuJoCo scenes and SYNTHETIC scripted demonstrations, so only the trends are comparable.", ""]
    a = m.get("assets")
    if a:
        L += [f"Checkpoints: the shipped ones in `{rel(a['root'])}` (its manifest.json records how each was made; "
              f"prior `{a['prior']}`). References: per task, a fresh bank of {a['bank_size']} held-out references "
              f"sampled from the shipped prior (`dsr rl bank`, seed {a['bank_seed']}), the same for every method of "
              "the task; randomization off.", ""]
    if res["notes"]:
        L += ["Missing runs:", ""] + [f"- {n}" for n in res["notes"]] + [""]
    if res.get("summary"):
        L += ["## Summary: success rate per task", "", f"Ours: {_summary_about(res)}. Paper: "
              f"{paper['table2']['source']} (Pringles is our `bottle`).", ""] + render_summary(res, paper) + [""]

    p1 = paper["table1_left"]
    L += ["## Table 1 (left): prior quality", "", f"Paper: {p1['source']}.", "",
          "| prior | ours: wrist pos. error [m] | ours: rot. error [deg] | paper: pos. [m] | paper: rot. [deg] | samples |",
          "|---|---:|---:|---:|---:|---:|"]
    for key in ("mmfp", "ditfull", "tcvae"):
        r, p = res["table1_left"].get(key), p1.get(key)
        ours = [_pm("pos", r["pos_mean"], r["pos_std"]), _pm("rot", r["rot_mean"], r["rot_std"]), str(r["n"])] if r \
            else ["-", "-", "-"]
        L.append(f"| {PRIOR_NAMES[key]} | {ours[0]} | {ours[1]} | {_pm('pos', *p['pos'])} | {_pm('rot', *p['rot'])} "
                 f"| {ours[2]} |")
    pj = paper["jerk"]
    L += ["", "## Wrist jerk", "", f"Paper: {pj['source']}. Ours: the RMS over frames of each sampled trajectory's "
          "third finite difference, averaged over the sweep's samples (+/- std over samples).", "",
          "| prior | ours: trans. [m/s^3] | ours: rot. [rad/s^3] | paper: trans. | paper: rot. |", "|---|---:|---:|---:|---:|"]
    for key in ("mmfp", "ditfull", "tcvae"):
        r, p = res["jerk"].get(key), pj[key]
        ours = [_pm("jerk", r["trans_rms"], r["trans_rms_std"]), _pm("jerk", r["rot_rms"], r["rot_rms_std"])] if r \
            else ["-", "-"]
        L.append(f"| {PRIOR_NAMES[key]} | {ours[0]} | {ours[1]} | {_pm('jerk', *p['trans'])} | {_pm('jerk', *p['rot'])} |")

    pr = paper["table1_right"]
    L += ["", "## Table 1 (right): downstream residual RL on hammer", "", f"Paper: {pr['source']}.", "",
          "| references from | ours: SR (%) | OTE (m) | OOE (deg) | paper: SR (%) | OTE (m) | OOE (deg) |",
          "|---|---:|---:|---:|---:|---:|---:|"]
    for key in ("mmfp", "ditfull"):
        p = pr[key]
        L.append(f"| {PRIOR_NAMES[key]} | " + " | ".join(_cells(res["table1_right"].get(key)))
                 + f" | {fmt('sr', p['sr'][0])} | {fmt('ote', p['ote'][0])} | {fmt('ooe', p['ooe'][0])} |")

    p2 = paper["table2"]
    t2 = {(r["method"], r["task"]): r for r in res["table2"]}
    tasks = [t for t in TASK_ORDER if any(r["task"] == t for r in res["table2"])]
    same = "the fresh bank of the shipped prior above" if m.get("assets") else "the task's HOI-MMFP bank"
    L += ["", "## Table 2: action representations", "", f"Paper: {p2['source']}; Pringles is our `bottle`. Each "
          f"cell: ours / paper. Every method of a task is evaluated on the same references ({same}).", ""]
    if tasks:
        L += ["| action | " + " | ".join(f"{t} SR (%) | {t} OTE (m) | {t} OOE (deg)" for t in tasks) + " |",
              "|---|" + "---:|" * (3 * len(tasks))]
        for a in TABLE2_ORDER:
            cells = []
            for t in tasks:
                ours, pap = _cells(t2.get((a, t))), _paper_cells(p2.get(a, {}).get(t))
                cells += [f"{o} / {q}" for o, q in zip(ours, pap)]
            L.append(f"| {ACTION_NAMES[a]} | " + " | ".join(cells) + " |")
        profiles = {}  # the shipped policies' training profiles (the manifest's), per task: {profile: [methods]}
        for r in res["table2"]:
            if r.get("profile"):
                profiles.setdefault(r["task"], {}).setdefault(r["profile"], []).append(ACTION_NAMES[r["method"]])
        if profiles:
            L += ["", "Training profiles (configs/rl/; the manifest's): " + "; ".join(
                f"{t}: " + (f"every representation `{next(iter(g))}`" if len(g) == 1 else ", ".join(
                    f"{', '.join(ms)} `{p}`" for p, ms in g.items())) for t, g in
                ((t, profiles[t]) for t in tasks if t in profiles)) + "."]
    else:
        L.append("No teacher runs: nothing to show.")

    p3 = paper["table3"]
    L += ["", "## Table 3: adaptation ablation", "", f"Paper: {p3['source']}. Each cell: ours / paper.", "",
          "| stage | adaptation | " + " | ".join(f"{t} SR (%) | {t} OTE (m) | {t} OOE (deg)" for t in ABLATION_TASKS)
          + " |", "|---|---|" + "---:|" * (3 * len(ABLATION_TASKS))]
    for kind in ("teacher", "student"):
        for abl in ABLATIONS:
            cells = []
            for t in ABLATION_TASKS:
                ours = _cells(res["table3"].get(kind, {}).get(abl, {}).get(t))
                cells += [f"{o} / {q}" for o, q in zip(ours, _paper_cells(p3[kind][abl].get(t)))]
            L.append(f"| {kind} | {abl} | " + " | ".join(cells) + " |")
    extra = sorted({t for k in res["table3"].values() for a in k.values() for t in a} - set(ABLATION_TASKS))
    if extra:
        L += ["", "Other tasks with ablation runs (ours only):", "", "| stage | adaptation | task | SR (%) | OTE (m) | OOE (deg) |",
              "|---|---|---|---:|---:|---:|"]
        for kind, by in res["table3"].items():
            for abl, per in by.items():
                for t in extra:
                    if t in per:
                        L.append(f"| {kind} | {abl} | {t} | " + " | ".join(_cells(per[t])) + " |")

    if res["plots"]:
        L += ["", "## Plots", ""] + [f"![{Path(p).stem}]({rel(p)})" for p in res["plots"]]
    L += ["", "## Commands", "", "The evaluations above, as the equivalent single commands:", "", "```"] \
        + res["commands"] + ["```"]
    if res["trained"]:
        L += ["", "Trained by this run (`--train`):", "", "```"] + [t["command"] for t in res["trained"]] + ["```"]
    return "\n".join(L) + "\n"
