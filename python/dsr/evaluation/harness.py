"""The evaluation harness: success rate, object translation and orientation errors, over N environments x trials
x seeds (the paper: 100 x 10 x 10), for a trained policy or for kinematic retargeting (no policy).

Metrics (per episode, then averaged over all episodes of all seeds):
- SR: the task's success criterion (dsr.tasks.success) at termination (time-out or object drop);
- OTE (m): |p_obj(t) - p_ref(t)| averaged over the episode's steps;
- OOE (deg): the orientation error to the reference's object orientation at the same step, averaged over the
  episode (symmetric objects, bottle and bowl: the angle between the symmetry axes).
Each seed seeds the domain randomization, the references drawn and the initial poses; the policy acts with its
mean action (deterministic).

A student checkpoint (``dsr rl distill``, dsr.student) is evaluated the same way, on the teacher's environment; it
also reports its adaptation metrics (contact F1 per zone group, dynamics latent error: dsr.evaluation.adaptation).
``write_table3`` gives the Table 3 layout (teacher / student x Full / w/o Contact / w/o Dynamics).
"""
from __future__ import annotations

import contextlib
import io
import json
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import torch

from dsr.sim.config import ACTION_NAMES, TABLE2_ORDER

__all__ = ["EvalResult", "evaluate", "load_policy", "write_tables", "write_table3", "load_results", "run_episodes",
           "diagnostic_env"]


@dataclass
class EvalResult:
    task: str
    method: str  #: the action representation, or "kinematic_retargeting"
    sr: float
    ote_m: float
    ooe_deg: float
    episodes: int
    num_envs: int
    trials: int
    seeds: list
    sr_per_seed: list = field(default_factory=list)
    checkpoint: str = ""
    diverged: int = 0
    wall_s: float = 0.0
    env_steps: int = 0
    label: str = ""
    stage: str = ""  #: "teacher", "student", or "" (no policy)
    ablation: str = ""  #: "full", "no_contact", "no_dynamics" (policies)
    adaptation: dict = field(default_factory=dict)  #: a student's dsr.evaluation.adaptation summary
    #: the fraction of episodes that met each condition of the task's criterion (dsr.tasks.success) at their end
    conditions: dict = field(default_factory=dict)
    #: how many distinct references (initial object pose and trajectory) the scored episodes ran: without
    #: randomization an episode is a deterministic function of its reference, so this, not ``episodes``, is the
    #: evaluation's sample size
    distinct_references: int = 0
    #: the fraction of scored episodes whose object was pushed (``sim.push``) and their mean number of
    #: re-queries (``sim.requery``)
    pushed: float = 0.0
    requeries_per_episode: float = 0.0
    #: the Full teacher acted with e held at its training mean (load_policy's ``blind_intrinsics``)
    blind_intrinsics: bool = False

    def to_json(self) -> dict:
        return asdict(self)


def load_policy(checkpoint, vec_env, device: str = "cpu", blind_intrinsics: bool = False):
    """The deterministic actor of a teacher checkpoint, for an environment built from the same config.

    ``blind_intrinsics``: a Full teacher acts as if every object had the mean e of its training (its observation
    normalizer's mean; dsr.rl.models.blind_intrinsics), whatever e the environment draws. Its SR under
    randomization against the SR with e observed is what reading e is worth to it. A Full teacher trained on one
    e only (dsr.rl.models.intrinsics_never_varied) is held at it in a randomized environment whatever
    ``blind_intrinsics`` says (holds_intrinsics_fixed)."""
    from dsr.rl.config import rl_config_from_dict
    from dsr.rl.train import ppo_train_cfg

    from rsl_rl.runners import OnPolicyRunner

    ck = torch.load(checkpoint, map_location=device, weights_only=False)
    stage, ablation = ("student" if ck.get("dsr_kind") == "student" else "teacher"), ck.get("dsr_ablation", "full")
    if blind_intrinsics and (stage, ablation) != ("teacher", "full"):
        raise ValueError(f"blind_intrinsics: {checkpoint} is a {ablation!r} {stage}; expected a 'full' teacher "
                         "(only it reads the intrinsics e)")
    if stage == "student":
        from dsr.student.distill import load_student

        return load_student(ck, device)[0].act
    if "dsr_config" not in ck:
        raise ValueError(f"{checkpoint}: not a dsr teacher checkpoint (no 'dsr_config')")
    cfg = rl_config_from_dict(ck["dsr_config"], f"{checkpoint}: dsr_config")
    with contextlib.redirect_stdout(io.StringIO()):
        runner = OnPolicyRunner(vec_env, ppo_train_cfg(cfg, ablation), log_dir=None, device=device)
    actor = ck["actor_state_dict"]
    if blind_intrinsics or holds_intrinsics_fixed(ck, vec_env.env.cfg.randomization.enabled):
        from dsr.rl.models import blind_intrinsics as blind
        from dsr.rl.train import intrinsics_columns

        lo, hi = intrinsics_columns()
        actor = blind(actor, actor["obs_normalizer._mean"][0, lo:hi], (lo, hi), "intrinsic_encoder.")
    runner.alg.actor.load_state_dict(actor)
    return runner.get_inference_policy(device)


def holds_intrinsics_fixed(ck: dict, randomized: bool) -> bool:
    """Whether load_policy holds a checkpoint's e at its training value on its own: a Full teacher trained on one
    e only (dsr.rl.models.intrinsics_never_varied), in an environment that randomizes it."""
    from dsr.rl.models import intrinsics_never_varied
    from dsr.rl.train import intrinsics_columns

    if not randomized or ck.get("dsr_kind") == "student" or ck.get("dsr_ablation", "full") != "full":
        return False
    return intrinsics_never_varied(ck["actor_state_dict"], intrinsics_columns())


def run_episodes(env, vec_env, policy, trials: int, max_steps: int | None = None, monitor=None) -> dict:
    """Runs every instance for ``trials`` episodes (extra episodes are discarded); returns per-episode arrays
    success (E,), ote (E,) m, ooe (E,) rad, conditions ({name: (E,) bool}, each condition of the task's criterion at
    the episode's end, where the env reports them), pushed (E,) bool and requeries (E,) int (``sim.push`` /
    ``sim.requery``; False / 0 without), and the env steps taken. ``monitor(obs)``, if given, sees every
    step's observation before the policy acts (e.g. dsr.evaluation.adaptation.AdaptationMonitor). ``references``: the
    set of distinct references (_reference_key) of the scored episodes."""
    n = env.num_envs
    keys = [_reference_key(env, i) for i in range(n)]
    seen_refs = set()
    count = np.zeros(n, dtype=np.int64)
    pos_sum, rot_sum, steps = np.zeros(n), np.zeros(n), np.zeros(n)
    success, ote, ooe, pushed, requeries = [], [], [], [], []
    was_pushed = np.zeros(n, dtype=bool)
    conditions: dict[str, list] = {}
    diverged = 0
    obs = vec_env.get_observations()
    limit = max_steps or trials * int(env.episode_length().max()) * 3
    taken = 0
    while (count < trials).any():
        if taken >= limit:
            raise RuntimeError(f"evaluate: {int((count < trials).sum())} instances did not finish {trials} episodes "
                               f"in {limit} steps")
        if monitor is not None:
            monitor(obs)
        with torch.inference_mode():
            actions = policy(obs) if policy is not None else torch.zeros(n, vec_env.num_actions)
        obs, _, dones, extras = vec_env.step(actions)
        info = vec_env.last_info
        taken += 1
        ok = np.isfinite(info["object_pos_err"])
        pos_sum += np.where(ok, info["object_pos_err"], 0.0)
        rot_sum += np.where(ok, info["object_rot_err"], 0.0)
        steps += ok
        was_pushed |= np.asarray(info.get("pushed", False), dtype=bool)
        done = dones.numpy().astype(bool)
        diverged += int(info["num_diverged"])
        for i in np.flatnonzero(done & (count < trials)):
            if info["diverged"][i]:
                continue  # a diverged episode is not scored (counted in ``diverged``), the instance runs another
            success.append(bool(info["success"][i]))
            for name, held in info.get("conditions", {}).items():
                conditions.setdefault(name, []).append(bool(held[i]))
            ote.append(pos_sum[i] / max(steps[i], 1))
            ooe.append(rot_sum[i] / max(steps[i], 1))
            pushed.append(bool(was_pushed[i]))
            requeries.append(int(np.asarray(info.get("requeries", np.zeros(n)))[i]))
            seen_refs.add(keys[i])
            count[i] += 1
        for i in np.flatnonzero(done):  # the reset drew the next episode's reference
            keys[i] = _reference_key(env, i)
        pos_sum[done], rot_sum[done], steps[done], was_pushed[done] = 0.0, 0.0, 0.0, False
    return {"success": np.array(success), "ote": np.array(ote), "ooe": np.array(ooe), "steps": taken * n,
            "pushed": np.array(pushed, dtype=bool), "requeries": np.array(requeries, dtype=np.int64),
            "diverged": diverged, "conditions": {k: np.array(v) for k, v in conditions.items()},
            "references": seen_refs}


def _reference_key(env, i: int) -> bytes:
    """A hashable identity of instance i's current reference: its object and wrist paths over its own length
    (the buffers are padded to the longest reference in the batch), rounded to 1 um."""
    r = env.refs
    length = int(r.length[i])
    path = np.concatenate([x[i, :length].ravel() for x in (r.object_pos, r.wrist_pos, r.object_quat)])
    return np.round(path, 6).tobytes()


def evaluate(task: str, method: str, checkpoint=None, num_envs: int = 100, trials: int = 10, seeds=range(10),
             references: dict | None = None, profile: str = "cpu", progress: bool = True, label: str = "",
             sim: dict | None = None, ensemble=(), blind_intrinsics: bool = False) -> EvalResult:
    """Evaluates a checkpoint (its config gives the task, action representation and references) or, with
    ``ensemble`` (further teacher checkpoints of the same task, action and ablation), the mean action of all of
    them (dsr.rl.models.MeanActionEnsemble; the environment is the first one's), or, with
    ``checkpoint=None``, the action representation ``method`` with zero actions (``kinematic_retargeting``:
    the reference through IK). ``references`` overrides the config's references section (e.g. the bank the
    teacher was trained on, so that every method sees the same references). ``blind_intrinsics``: Full teachers
    act with e held at its training mean (load_policy); so does a Full teacher trained on one e only, wherever
    the evaluation randomizes (holds_intrinsics_fixed)."""
    import time

    from dsr.rl.config import load_rl_config, rl_config_from_dict, rl_config_to_dict
    from dsr.rl.train import ACTOR_GROUPS, make_env

    stage, ablation, monitor, groups, one_e_teacher = "", "", None, ACTOR_GROUPS + ("priv",), False
    ensemble = [Path(c) for c in ensemble]
    if ensemble and checkpoint is None:
        raise ValueError("evaluate: an ensemble needs a first checkpoint (checkpoint=...)")
    if blind_intrinsics and checkpoint is None:
        raise ValueError("evaluate: blind_intrinsics needs a Full teacher checkpoint (checkpoint=...)")
    if checkpoint is not None:
        ck = torch.load(checkpoint, map_location="cpu", weights_only=False)
        base = ck["dsr_config"]  # a student's is its environment: the teacher's
        _, stage, ablation = _role(ck)
        one_e_teacher = holds_intrinsics_fixed(ck, randomized=True)
        if stage == "student":
            from dsr.evaluation.adaptation import AdaptationMonitor

            monitor, groups = AdaptationMonitor.from_checkpoint(ck), groups + ("student",)
        del ck
        if ensemble:
            from dsr.rl.models import check_ensemble_members

            check_ensemble_members([(str(c), torch.load(c, map_location="cpu", weights_only=False))
                                    for c in [Path(checkpoint)] + ensemble])
    else:
        base = rl_config_to_dict(load_rl_config(profile, task=task, action=method, references=references))
    seeds = list(seeds)
    res = {"success": [], "ote": [], "ooe": [], "pushed": [], "requeries": []}
    conditions: dict[str, list] = {}
    per_seed, diverged, steps, scored_refs = [], 0, 0, set()
    t0 = time.perf_counter()
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(seeds), desc=f"eval {task}/{label or method}", unit="seed")
    for s in seeds:
        d = dict(base)
        d.update(num_envs=num_envs, seed=int(s))
        if references:
            d["references"] = {**d["references"], **references}
        d["sim"] = _eval_sim_overrides(d.get("sim", {}), sim)
        cfg = rl_config_from_dict(d, "eval")
        env, vec = make_env(cfg, run_dir=Path(checkpoint).parent if checkpoint else None, groups=groups)
        e_held = blind_intrinsics or (one_e_teacher and env.cfg.randomization.enabled)
        torch.manual_seed(int(s))
        policy = load_policy(checkpoint, vec, blind_intrinsics=blind_intrinsics) if checkpoint is not None else None
        if ensemble:
            from dsr.rl.models import MeanActionEnsemble

            policy = MeanActionEnsemble([policy] + [load_policy(c, vec, blind_intrinsics=blind_intrinsics)
                                                    for c in ensemble])
        out = run_episodes(env, vec, policy, trials, monitor=monitor)
        env.close()
        for k in res:
            res[k].append(out[k])
        for name, held in out["conditions"].items():
            conditions.setdefault(name, []).append(held)
        per_seed.append(float(out["success"].mean()))
        diverged += out["diverged"]
        steps += out["steps"]
        scored_refs |= out["references"]
        if bar is not None:
            bar.update(1)
            bar.set_postfix(sr=f"{np.mean(per_seed):.3f}")
    if bar is not None:
        bar.close()
    sr = np.concatenate(res["success"])
    return EvalResult(task=cfg.task, method=cfg.action, sr=float(sr.mean()), ote_m=float(np.concatenate(res["ote"]).mean()),
                      ooe_deg=float(np.rad2deg(np.concatenate(res["ooe"]).mean())), episodes=int(sr.size),
                      num_envs=num_envs, trials=trials, seeds=[int(s) for s in seeds], sr_per_seed=per_seed,
                      checkpoint=" + ".join(str(c) for c in [checkpoint, *ensemble]) if checkpoint else "",
                      diverged=diverged, wall_s=time.perf_counter() - t0, env_steps=steps,
                      label=label or _default_label(cfg.action, stage, ablation)
                      + (f" (mean of {1 + len(ensemble)} teachers)" if ensemble else "")
                      + (" (e at its mean)" if e_held else ""),
                      stage=stage, ablation=ablation, adaptation=monitor.summary() if monitor is not None else {},
                      conditions={k: float(np.concatenate(v).mean()) for k, v in conditions.items()},
                      distinct_references=len(scored_refs), pushed=float(np.concatenate(res["pushed"]).mean()),
                      requeries_per_episode=float(np.concatenate(res["requeries"]).mean()),
                      blind_intrinsics=bool(e_held))


def select_checkpoint(run_dir, references: dict, num_envs: int = 100, trials: int = 1, seeds=range(1),
                      sim: dict | None = None, progress: bool = True) -> tuple[Path, list[EvalResult]]:
    """Scores every checkpoint of a run on validation references and returns (the best, the scores in
    iteration order). Best: the highest SR, then the lower OTE, then the earlier iteration. The references
    must be a set the run neither trained nor is tested on; picking on a test set would report that set's
    best case (docs/rl.md)."""
    from dsr.rl.train import run_checkpoints

    found = run_checkpoints(run_dir)
    if not found:
        raise FileNotFoundError(f"select: {run_dir}: no model_*.pt checkpoints")
    scores = [evaluate(None, None, checkpoint=p, num_envs=num_envs, trials=trials, seeds=seeds,
                       references=references, progress=progress, sim=sim, label=p.stem) for _, p in found]
    best = min(range(len(found)), key=lambda i: (-scores[i].sr, scores[i].ote_m, found[i][0]))
    return found[best][1], scores


def diagnostic_env(ck: dict, references: dict, sim: dict | None, num_envs: int, seed: int, threads: int, groups,
                   label: str):
    """(env, vec_env) of a loaded teacher or student checkpoint ``ck`` for a rollout diagnostic: its run's
    config with ``num_envs``, ``seed``, ``threads``, ``references`` merged into its references section and
    ``sim`` into its sim section as in an evaluation (_eval_sim_overrides), the observation ``groups`` given."""
    from dsr.rl.config import rl_config_from_dict
    from dsr.rl.train import make_env

    d = dict(ck["dsr_config"])
    d.update(num_envs=int(num_envs), seed=int(seed), threads=int(threads))
    d["references"] = {**d["references"], **references}
    d["sim"] = _eval_sim_overrides(d.get("sim", {}), sim)
    return make_env(rl_config_from_dict(d, label), groups=groups)


def _eval_sim_overrides(base: dict, sim: dict | None) -> dict:
    """The sim section of an evaluation: the run's, with ``sim`` merged in per section, and the tracking-failure
    termination (``physics.object_deviation_limit``, a training device) always off, so that every method is
    scored on whole episodes: SR at the episode's end, OTE/OOE over all of its steps."""
    from dsr.config_loader import deep_merge

    return deep_merge(deep_merge(base or {}, sim or {}), {"physics": {"object_deviation_limit": 0.0}})


def _default_label(action: str, stage: str, ablation: str) -> str:
    """The action representation for a full teacher or a baseline; the ablation and the stage otherwise, so that
    the Table 2 writer keeps them apart."""
    if stage == "student":
        return f"student_{ablation}"
    return action if ablation in ("", "full") else f"{action}_{ablation}"


def _role(ck: dict) -> tuple[str, str, str]:
    stage = "student" if ck.get("dsr_kind") == "student" else "teacher"
    return ck["dsr_config"]["task"], stage, ck.get("dsr_ablation", "full")


def checkpoint_role(checkpoint) -> tuple[str, str, str]:
    """(task, stage, ablation) of a teacher or student checkpoint, as ``evaluate`` labels its result."""
    return _role(torch.load(checkpoint, map_location="cpu", weights_only=False))


def _one_per(results: list[EvalResult], key, what: str) -> dict:
    """{key(r): r}, or ValueError naming the results that share a key (a table cell holds one result)."""
    by: dict = {}
    for r in results:
        k = key(r)
        if k in by:
            raise ValueError(f"{what} {k}: two results ({by[k].checkpoint or by[k].method!r} and "
                             f"{r.checkpoint or r.method!r}); expected one per cell: give them distinct labels or "
                             "tabulate them in separate calls")
        by[k] = r
    return by


def distinct_labels(results: list[EvalResult]) -> list[EvalResult]:
    """The results with the labels that two of them share on one task extended by their run folder's name (so
    that two teachers of one representation keep separate rows)."""
    from collections import Counter

    counts = Counter((r.label, r.task) for r in results)
    for r in results:
        if counts[(r.label, r.task)] > 1 and r.checkpoint:
            ck = Path(r.checkpoint)
            r.label = f"{r.label} ({ck.parent.name}/{ck.stem})"
    return results


def load_results(paths) -> list[EvalResult]:
    out = []
    for p in paths:
        d = json.loads(Path(p).read_text())
        for r in (d if isinstance(d, list) else [d]):
            out.append(EvalResult(**r))
    return out


def _table_tasks(results) -> list[str]:
    """The tasks of the results, as table columns: the benchmark's five in their order, then any other (a task
    of the registry without a benchmark index, e.g. the example mug) by name."""
    five = ("bottle", "hammer", "watering_can", "book", "bowl")
    present = {r.task for r in results}
    return [t for t in five if t in present] + sorted(t for t in present - set(five) if t)


def _cells(results: list[EvalResult], cell_of, pool_runs: bool, what: str) -> dict:
    """{cell: [results]}: with ``pool_runs`` every result of a cell (the seeds of one recipe), else one result per
    cell (two for one cell are a ValueError naming them)."""
    if not pool_runs:
        return {k: [r] for k, r in _one_per(results, cell_of, what).items()}
    by: dict = {}
    for r in results:
        by.setdefault(cell_of(r), []).append(r)
    return by


def _pooled_cells(group: list[EvalResult]) -> list[str]:
    """A cell's SR / OTE / OOE: one result as it is; several as their mean SR, then each run's SR and their spread
    (max - min), and the runs' mean OTE and OOE."""
    sr = [100 * r.sr for r in group]
    runs = f" ({' / '.join(f'{v:.1f}' for v in sr)}; spread {max(sr) - min(sr):.1f})" if len(sr) > 1 else ""
    return [f"{np.mean(sr):.1f}{runs}", f"{np.mean([r.ote_m for r in group]):.3f}",
            f"{np.mean([r.ooe_deg for r in group]):.1f}"]


def _sample_footnote(by: dict, results: list[EvalResult]) -> str:
    """The table's sample size (that of its first cell's first run): per cell, or per run where a cell pools
    several; ``results``: every result given, for the distinct references' span."""
    a, pooled = next(iter(by.values()))[0], max(len(g) for g in by.values())
    return (f"{a.num_envs} environments x {a.trials} trials x {len(a.seeds)} seeds per "
            f"{'run' if pooled > 1 else 'cell'} ({a.episodes} episodes{_distinct(results)}); OTE/OOE averaged over "
            "each episode, then over episodes."
            + (f" Up to {pooled} runs per cell: the mean SR, each run's SR and their spread (max - min); OTE and OOE "
               "are the runs' means." if pooled > 1 else ""))


def write_tables(results: list[EvalResult], out_md, out_csv=None, title: str = "", pool_runs: bool = False) -> str:
    """A Table 2-style markdown (rows: methods, columns: per task SR / OTE / OOE) and a long-format CSV.

    ``pool_runs``: a cell holds every run given for it (the seeds of one recipe; ``_pooled_cells``); without it, two
    results for one cell are a ValueError."""
    from dsr.io_utils import atomic_write_text

    tasks = _table_tasks(results)
    labels = sorted({r.label for r in results},
                    key=lambda m: (TABLE2_ORDER.index(m) if m in TABLE2_ORDER else len(TABLE2_ORDER), m))
    by = _cells(results, lambda r: (r.label, r.task), pool_runs, "write_tables: method and task")
    head = "| method | " + " | ".join(f"{t} SR (%) | {t} OTE (m) | {t} OOE (deg)" for t in tasks) + " |"
    lines = ([f"{title}", ""] if title else []) + [head, "|---|" + "---:|" * (3 * len(tasks))]
    for m in labels:
        cells = []
        for t in tasks:
            group = by.get((m, t))
            cells += _pooled_cells(group) if group else ["-", "-", "-"]
        lines.append(f"| {ACTION_NAMES.get(m, m)} | " + " | ".join(cells) + " |")
    lines += ["", _sample_footnote(by, results)]
    lines += _conditions_tables(by, tasks, labels)
    md = "\n".join(lines) + "\n"
    atomic_write_text(out_md, md)
    if out_csv is not None:
        cols = ["task", "method", "label", "sr", "ote_m", "ooe_deg", "episodes", "distinct_references", "num_envs",
                "trials", "seeds", "diverged", "env_steps", "wall_s", "checkpoint"]
        rows = [",".join(cols)]
        for r in results:
            d = r.to_json()
            d["seeds"] = len(r.seeds)
            rows.append(",".join(f"{d[c]:.6g}" if isinstance(d[c], float) else str(d[c]) for c in cols))
        atomic_write_text(out_csv, "\n".join(rows) + "\n")
    return md


def _distinct(results: list[EvalResult]) -> str:
    """The footnote's sample size: without randomization an episode is a function of its reference."""
    counts = sorted({r.distinct_references for r in results if r.distinct_references})
    if not counts:
        return ""
    span = str(counts[0]) if len(counts) == 1 else f"{counts[0]}-{counts[-1]}"
    return f" on {span} distinct references"


def _conditions_tables(by: dict, tasks: list, labels: list) -> list[str]:
    """Markdown lines: per task, the % of episodes that met each condition of its criterion, by method (what
    a zero SR is made of); a cell of several runs gives their mean. ``by``: {(label, task): [results]}."""
    lines = []
    for t in tasks:
        rows = [(m, g) for m in labels if (g := [r for r in by.get((m, t), []) if r.conditions])]
        if not rows:
            continue
        names = list(rows[0][1][0].conditions)
        lines += ["", f"Success conditions met at the episode's end, {t} (% of episodes; docs/tasks.md):", "",
                  "| method | " + " | ".join(names) + " |", "|---|" + "---:|" * len(names)]
        for m, g in rows:
            lines.append(f"| {ACTION_NAMES.get(m, m)} | " + " | ".join(
                f"{100 * np.mean([r.conditions.get(k, float('nan')) for r in g]):.1f}" for k in names) + " |")
    return lines


ABLATION_ORDER = ("full", "no_contact", "no_dynamics")
ABLATION_NAMES = {"full": "Full (Ours)", "no_contact": "w/o Contact", "no_dynamics": "w/o Dynamics"}


def write_table3(results: list[EvalResult], out_md, out_csv=None, title: str = "", pool_runs: bool = False) -> str:
    """The Table 3 layout (rows: teacher / student x Full, w/o Contact, w/o Dynamics, and Full with e held at its
    mean where evaluated so (``blind_intrinsics``); columns: per task SR / OTE / OOE), then the students'
    adaptation metrics (contact F1 per zone group, dynamics latent error), and a long-format CSV. Results without
    a stage (no policy) are left out.

    ``pool_runs``: a cell holds every run given for it (the seeds of one recipe): its SR is their mean, then each
    run's SR and their spread (max - min); OTE, OOE and the adaptation metrics are means over the runs. Without
    it, two results for one cell are a ValueError."""
    from dsr.io_utils import atomic_write_text

    rs = [r for r in results if r.stage in ("teacher", "student")]
    if not rs:
        raise ValueError("write_table3: no teacher or student results")
    tasks = _table_tasks(rs)
    cell_of = lambda r: (r.stage, r.ablation, r.blind_intrinsics, r.task)  # noqa: E731
    by = _cells(rs, cell_of, pool_runs, "write_table3: stage, adaptation and task")
    head = "| stage | adaptation | " + " | ".join(f"{t} SR (%) | {t} OTE (m) | {t} OOE (deg)" for t in tasks) + " |"
    lines = ([title, ""] if title else []) + [head, "|---|---|" + "---:|" * (3 * len(tasks))]
    rows = [(stage, ab, blind) for stage in ("teacher", "student") for ab in ABLATION_ORDER for blind in (False, True)
            if any((stage, ab, blind, t) in by for t in tasks)]

    def name(ab, blind):
        return ABLATION_NAMES[ab] + (", e at its mean" if blind else "")

    for stage, ab, blind in rows:
        cells = []
        for t in tasks:
            group = by.get((stage, ab, blind, t))
            cells += _pooled_cells(group) if group else ["-", "-", "-"]
        lines.append(f"| {stage.capitalize()} | {name(ab, blind)} | " + " | ".join(cells) + " |")
    keys = ("f1_distal", "f1_medial", "f1_proximal", "f1_all", "b_accuracy", "z_mse", "z_rel")
    fmt = lambda v: "-" if v is None or not np.isfinite(v) else f"{v:.3f}"  # noqa: E731
    students = sorted((k for k in by if k[0] == "student"),
                      key=lambda k: (tasks.index(k[3]), ABLATION_ORDER.index(k[1]), k[2]))
    if students:
        lines += ["", "Student adaptation (over all evaluation steps): binary contact F1 per zone group "
                  "(threshold 0.5), contact accuracy, dynamics latent MSE to the teacher's z_dyna and that MSE "
                  "relative to z_dyna's variance (1 = predicting the mean)"
                  + (", each the mean over the cell's runs." if pool_runs else "."), "",
                  "| task | adaptation | F1 distal | F1 medial | F1 proximal | F1 all | contact acc. | z MSE | z rel. |",
                  "|---|---|---:|---:|---:|---:|---:|---:|---:|"]
        for k in students:
            means = [np.mean([r.adaptation.get(m, np.nan) for r in by[k]]) for m in keys]
            lines.append(f"| {k[3]} | {name(k[1], k[2])} | " + " | ".join(fmt(v) for v in means) + " |")
    lines += ["", _sample_footnote(by, results)]
    md = "\n".join(lines) + "\n"
    atomic_write_text(out_md, md)
    if out_csv is not None:
        cols = ["task", "stage", "ablation", "blind_intrinsics", "sr", "ote_m", "ooe_deg", *keys, "episodes",
                "diverged", "checkpoint"]
        out_rows = [",".join(cols)]
        for r in rs:
            d = {**r.to_json(), **{k: r.adaptation.get(k, float("nan")) for k in keys}}
            out_rows.append(",".join(f"{d[c]:.6g}" if isinstance(d[c], float) else str(d[c]) for c in cols))
        atomic_write_text(out_csv, "\n".join(out_rows) + "\n")
    return md
