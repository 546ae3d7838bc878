"""Which domain-randomization term breaks a policy: evaluate it with one group of Table 9 terms randomized and
every other term held at its nominal value (``dsr rl sensitivity``).

Each row is a full evaluation (``dsr.evaluation.harness.evaluate``) on the same references and seeds: ``nominal``
(randomization on, every range pinned to its nominal value: the instance models are rewritten but not
changed), one row per group of ``TERM_GROUPS``, and ``all`` (every term at once, the run's ranges).

``term_sweep`` (``dsr rl sensitivity --sweep K``) gives the curves behind those rows: SR with one group pinned at
each of K values spread over its range and every other term at its nominal value, for one or more policies and,
as the reference's own baseline, kinematic retargeting on the same references.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from dsr.sim.config import PARAM_NAMES

__all__ = ["TERM_GROUPS", "nominal_parameters", "randomize_only", "term_sensitivity", "write_sensitivity",
           "SweepPoint", "sweep_values", "term_sweep", "write_sweep"]

#: Groups of Table 9 terms evaluated together (a friction's static and dynamic values act as one).
TERM_GROUPS = {
    "object_mass": ("object_mass",),
    "object_friction": ("object_static_friction", "object_dynamic_friction"),
    "object_restitution": ("object_restitution",),
    "object_com_offset": ("object_com_offset",),
    "object_scale": ("object_scale",),
    "robot_mass": ("robot_mass_scale",),
    "robot_friction": ("robot_static_friction", "robot_dynamic_friction"),
    "robot_restitution": ("robot_restitution",),
    "joint_stiffness": ("joint_stiffness_scale",),
    "joint_damping": ("joint_damping_scale",),
    "joint_limit_friction_armature": ("joint_limit_scale", "joint_friction_scale", "armature_scale"),
    "desk": ("desk_static_friction", "desk_dynamic_friction", "desk_restitution"),
    "gravity": ("gravity_z_offset",),
}


def nominal_parameters(checkpoint) -> dict:
    """name -> nominal value (float; the COM offset's per-axis value) of every Table 9 term in the scene of a
    teacher or student checkpoint (its model's own frictions, the object's mass, scales 1, ...)."""
    import torch

    from dsr.rl.config import rl_config_from_dict
    from dsr.rl.train import make_env

    base = torch.load(checkpoint, map_location="cpu", weights_only=False)["dsr_config"]
    env, _ = make_env(rl_config_from_dict({**base, "num_envs": 1}, f"{checkpoint}: dsr_config"))
    try:
        nominal = env.randomizer.nominal
    finally:
        env.close()
    if np.any(np.asarray(nominal["object_com_offset"]) != 0.0):
        raise ValueError("nominal_parameters: expected a zero nominal COM offset (one range for all three axes)")
    return {k: float(np.mean(v)) for k, v in nominal.items()}


def _checked_groups(groups, where: str) -> list:
    """``groups`` (names of TERM_GROUPS; None: all of them) as a list, or a ValueError naming the unknown ones."""
    groups = list(TERM_GROUPS) if groups is None else list(groups)
    unknown = [g for g in groups if g not in TERM_GROUPS]
    if unknown:
        raise ValueError(f"{where}: unknown term groups {unknown}; known: {list(TERM_GROUPS)}")
    return groups


def randomize_only(terms, nominal: dict) -> dict:
    """The randomization section (for ``evaluate(sim={"randomization": ...})``) that samples only ``terms``
    (parameter names of PARAM_NAMES) in their configured ranges and pins every other term to ``nominal``."""
    unknown = sorted(set(terms) - set(PARAM_NAMES))
    if unknown:
        raise ValueError(f"randomize_only: unknown Table 9 terms {unknown}; known: {list(PARAM_NAMES)}")
    return {"enabled": True, **{p: [nominal[p], nominal[p]] for p in PARAM_NAMES if p not in terms}}


def term_sensitivity(checkpoint, references: dict | None = None, groups=None, num_envs: int = 100,
                     trials: int = 2, seeds=range(1), sim: dict | None = None, progress: bool = True,
                     table9_ranges: bool = False, leave_one_out: bool = False) -> list:
    """EvalResults labelled ``nominal``, each group of ``groups`` (names of TERM_GROUPS; default all of them),
    and ``all``. With ``leave_one_out`` a group's row randomizes every term but that group's (labelled ``all
    but GROUP``): which term, held at its nominal value, gives back the most of what ``all`` loses, where terms
    that do little alone compound. ``sim`` is merged into every row's sim section first (e.g.
    ``{"randomization": {"contact_combine": "average"}}``). The run's own ranges are the ones sampled, or with
    ``table9_ranges`` those of Table 9 (RandomizationConfig's defaults; e.g. for a run trained on a narrower
    randomization)."""
    from dsr.evaluation.harness import evaluate

    groups = _checked_groups(groups, "term_sensitivity")
    nominal = nominal_parameters(checkpoint)
    extra = dict((sim or {}).get("randomization", {}))
    if table9_ranges:
        from dsr.sim.config import RandomizationConfig

        table9 = RandomizationConfig()
        extra = {**{p: list(getattr(table9, p)) for p in PARAM_NAMES}, **extra}
    if leave_one_out:
        rows = [("nominal", ()), ("all", PARAM_NAMES)] + [
            (f"all but {g}", tuple(p for p in PARAM_NAMES if p not in TERM_GROUPS[g])) for g in groups]
    else:
        rows = [("nominal", ())] + [(g, TERM_GROUPS[g]) for g in groups] + [("all", PARAM_NAMES)]
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(rows), desc=f"sensitivity {Path(checkpoint).parent.name}", unit="row")
    out = []
    for label, terms in rows:
        rnd = {**extra, **randomize_only(terms, nominal)}
        out.append(evaluate("", "", checkpoint=checkpoint, num_envs=num_envs, trials=trials, seeds=seeds,
                            references=references, progress=False, label=label,
                            sim={**(sim or {}), "randomization": rnd}))
        if bar is not None:
            bar.update(1)
            bar.set_postfix(row=label, sr=f"{out[-1].sr:.3f}")
    if bar is not None:
        bar.close()
    return out


def write_sensitivity(results: list, out, title: str = "") -> str:
    """OUT.md (rows in evaluation order: SR / OTE / OOE and the SR change from ``nominal``), OUT.csv and an
    OUT.png bar chart of SR per row. Returns the markdown."""
    from dsr.io_utils import atomic_write_text

    out = Path(out)
    base = next((r.sr for r in results if r.label == "nominal"), None)
    every = next((r.sr for r in results if r.label == "all"), None)
    lines = ([title, ""] if title else []) + ["| randomized terms | SR (%) | change (points) | OTE (m) | OOE (deg) |",
                                              "|---|---:|---:|---:|---:|"]
    for r in results:
        # a group's row against the nominal one; a leave-one-out row against "all" (what pinning the group gives back)
        ref = every if r.label.startswith("all but ") else base
        change = "-" if ref is None or r.label == "nominal" else f"{100 * (r.sr - ref):+.1f}"
        lines.append(f"| {r.label} | {100 * r.sr:.1f} | {change} | {r.ote_m:.3f} | {r.ooe_deg:.1f} |")
    r0 = results[0]
    loo = any(r.label.startswith("all but ") for r in results)
    lines += ["", f"{r0.num_envs} environments x {r0.trials} trials x {len(r0.seeds)} seeds per row "
              f"({r0.episodes} episodes); " + ("an 'all but' row holds that group at its nominal value and "
                                               "randomizes every other term; its change is from 'all'."
                                               if loo else "every term outside a row's group at its nominal value.")]
    md = "\n".join(lines) + "\n"
    atomic_write_text(out.with_suffix(".md"), md)
    atomic_write_text(out.with_suffix(".csv"), "label,sr,ote_m,ooe_deg,episodes\n" + "".join(
        f"{r.label},{r.sr:.6g},{r.ote_m:.6g},{r.ooe_deg:.6g},{r.episodes}\n" for r in results))
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8, 0.35 * len(results) + 1.2))
    ax.barh([r.label for r in results][::-1], [100 * r.sr for r in results][::-1], color="tab:blue")
    if base is not None:
        ax.axvline(100 * base, color="k", lw=0.8, ls="--", label="nominal")
        ax.legend(loc="lower right")
    ax.set_xlabel("success rate (%)")
    ax.set_xlim(0, 100)
    ax.set_title(title or "SR with one group of Table 9 terms randomized")
    _write_png(fig, out.with_suffix(".png"))
    return md


@dataclass
class SweepPoint:
    """One evaluation of a sweep: ``policy`` (a label) with ``group`` pinned at ``value`` (the group's first
    parameter, ``param``; a group's other parameters sit at the same fraction of their ranges)."""

    policy: str
    group: str
    param: str
    value: float
    result: object  #: dsr.evaluation.harness.EvalResult


def sweep_values(group: str, ranges: dict, points: int) -> list:
    """``points`` evenly spaced settings across ``group``'s ranges (name -> [lo, hi]): a list of dicts param ->
    [v, v] (a zero-width range: the value pinned), the group's parameters at the same fraction of their ranges."""
    if group not in TERM_GROUPS:
        raise ValueError(f"sweep: unknown term group {group!r}; known: {list(TERM_GROUPS)}")
    if not (isinstance(points, int) and points >= 2):
        raise ValueError(f"sweep: expected at least 2 points per term, got {points!r}")
    out = []
    for t in np.linspace(0.0, 1.0, points):
        row = {}
        for p in TERM_GROUPS[group]:
            lo, hi = (float(x) for x in ranges[p])
            v = lo + t * (hi - lo)
            row[p] = [v, v]
        out.append(row)
    return out


def term_sweep(checkpoints, references: dict | None = None, groups=None, points: int = 5, num_envs: int = 100,
               trials: int = 1, seeds=range(1), sim: dict | None = None, kinematic_retargeting: bool = False,
               table9_ranges: bool = False, progress: bool = True) -> list:
    """SweepPoints: for every checkpoint (teachers or students of one task) and, with ``kinematic_retargeting``,
    for the reference alone, each group of ``groups`` (default all) at ``points`` values over its range, every
    other term at the first checkpoint's nominal value. The ranges are the first checkpoint's own or, with
    ``table9_ranges``, Table 9's (RandomizationConfig's defaults). Kinematic retargeting runs the first checkpoint's
    task on ``references`` (default: the first checkpoint's references section) in its scene settings."""
    import torch

    from dsr.evaluation.harness import evaluate
    from dsr.sim.config import RandomizationConfig

    checkpoints = [Path(c) for c in checkpoints]
    if not checkpoints:
        raise ValueError("sweep: give at least one checkpoint (its task, scene and nominal model)")
    groups = _checked_groups(groups, "term_sweep")
    base = torch.load(checkpoints[0], map_location="cpu", weights_only=False)["dsr_config"]
    for c in checkpoints[1:]:
        task = torch.load(c, map_location="cpu", weights_only=False)["dsr_config"]["task"]
        if task != base["task"]:
            raise ValueError(f"sweep: {c} is a {task!r} policy; the sweep's first checkpoint "
                             f"({checkpoints[0]}) is {base['task']!r}: compare policies of one task")
    if table9_ranges:
        rnd_cfg = RandomizationConfig()
    else:
        from dsr.rl.config import make_sim_config, rl_config_from_dict

        rnd_cfg = make_sim_config(rl_config_from_dict(base, f"{checkpoints[0]}: dsr_config")).randomization
    ranges = {p: list(getattr(rnd_cfg, p)) for p in PARAM_NAMES}
    nominal = nominal_parameters(checkpoints[0])
    extra = dict((sim or {}).get("randomization", {}))
    policies = [(f"{c.parent.name}/{c.name}", c) for c in checkpoints]
    if kinematic_retargeting:
        policies.append(("kinematic_retargeting", None))
    kr_refs = references or base["references"]
    jobs = [(g, v) for g in groups for v in sweep_values(g, ranges, points)]
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(jobs) * len(policies), desc="sensitivity sweep", unit="eval")
    out = []
    for label, ck in policies:
        for g, pinned in jobs:
            rnd = {**extra, **randomize_only((), nominal), **pinned}
            sim_row = {**(sim or {}), "randomization": rnd}
            if ck is None:
                r = evaluate(base["task"], "kinematic_retargeting", num_envs=num_envs, trials=trials, seeds=seeds,
                             references=kr_refs, progress=False, label=label, sim=sim_row)
            else:
                r = evaluate("", "", checkpoint=ck, num_envs=num_envs, trials=trials, seeds=seeds,
                             references=references, progress=False, label=label, sim=sim_row)
            param = TERM_GROUPS[g][0]
            out.append(SweepPoint(label, g, param, pinned[param][0], r))
            if bar is not None:
                bar.update(1)
                bar.set_postfix(policy=label[-24:], term=g, sr=f"{r.sr:.3f}")
    if bar is not None:
        bar.close()
    return out


def write_sweep(points: list, out, nominal: dict | None = None, title: str = "") -> str:
    """OUT.md (per group: a row per value, a column per policy, SR %), OUT.csv and OUT.png (SR against each
    group's value, one panel per group, a curve per policy, the nominal value dashed). Returns the markdown."""
    from dsr.io_utils import atomic_write_text

    out = Path(out)
    policies = list(dict.fromkeys(p.policy for p in points))
    groups = list(dict.fromkeys(p.group for p in points))
    lines = ([title, ""] if title else [])
    lines += ["| term | value | " + " | ".join(policies) + " |", "|---|---:|" + "---:|" * len(policies)]
    for g in groups:
        vals = list(dict.fromkeys(p.value for p in points if p.group == g))
        for v in vals:
            cells = []
            for pol in policies:
                hit = [p for p in points if p.group == g and p.value == v and p.policy == pol]
                cells.append(f"{100 * hit[0].result.sr:.1f}" if hit else "-")
            param = next(p.param for p in points if p.group == g)
            mark = " (nominal)" if nominal is not None and np.isclose(v, nominal.get(param, np.nan)) else ""
            lines.append(f"| {g} ({param}) | {v:.4g}{mark} | " + " | ".join(cells) + " |")
    r0 = points[0].result
    lines += ["", f"SR %; {r0.num_envs} environments x {r0.trials} trials x {len(r0.seeds)} seeds per cell "
              f"({r0.episodes} episodes); one term group pinned at the value, every other term at its nominal value."]
    md = "\n".join(lines) + "\n"
    atomic_write_text(out.with_suffix(".md"), md)
    atomic_write_text(out.with_suffix(".csv"), "policy,group,param,value,sr,ote_m,ooe_deg,episodes\n" + "".join(
        f"{p.policy},{p.group},{p.param},{p.value:.6g},{p.result.sr:.6g},{p.result.ote_m:.6g},"
        f"{p.result.ooe_deg:.6g},{p.result.episodes}\n" for p in points))
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cols = min(4, len(groups))
    rows = -(-len(groups) // cols)
    fig, axs = plt.subplots(rows, cols, figsize=(3.4 * cols, 2.6 * rows), squeeze=False)
    for ax, g in zip(axs.ravel(), groups):
        for pol in policies:
            pts = [p for p in points if p.group == g and p.policy == pol]
            ax.plot([p.value for p in pts], [100 * p.result.sr for p in pts], marker="o", ms=3, label=pol)
        param = next(p.param for p in points if p.group == g)
        if nominal is not None and param in nominal:
            ax.axvline(nominal[param], color="k", lw=0.8, ls="--")
        ax.set_title(g, fontsize=9)
        ax.set_xlabel(param, fontsize=8)
        ax.set_ylim(-3, 103)
        ax.tick_params(labelsize=7)
    for ax in axs.ravel()[len(groups):]:
        ax.axis("off")
    axs[0, 0].set_ylabel("SR (%)")
    axs[0, 0].legend(fontsize=6, loc="lower left")
    fig.suptitle(title or "SR against each Table 9 term (the rest nominal; dashed: nominal)", fontsize=10)
    _write_png(fig, out.with_suffix(".png"))
    return md


def _write_png(fig, path: Path) -> None:
    """Writes a matplotlib figure to ``path`` as a PNG (temporary file, then rename) and closes it."""
    import io

    import matplotlib.pyplot as plt

    from dsr.io_utils import atomic_write_bytes

    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    plt.close(fig)
    atomic_write_bytes(path, buf.getvalue())
