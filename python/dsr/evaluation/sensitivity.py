"""Which domain-randomization term breaks a policy: evaluate it with one group of Table 9 terms randomized and
every other term held at its nominal value (``dsr rl sensitivity``).

Each row is a full evaluation (``dsr.evaluation.harness.evaluate``) on the same references and seeds: ``nominal``
(randomization on, every range pinned to its nominal value: the instance models are rewritten but not
changed), one row per group of ``TERM_GROUPS``, and ``all`` (every term at once, the run's ranges).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from dsr.sim.config import PARAM_NAMES

__all__ = ["TERM_GROUPS", "nominal_parameters", "randomize_only", "term_sensitivity", "write_sensitivity"]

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


def randomize_only(terms, nominal: dict) -> dict:
    """The randomization section (for ``evaluate(sim={"randomization": ...})``) that samples only ``terms``
    (parameter names of PARAM_NAMES) in their configured ranges and pins every other term to ``nominal``."""
    unknown = sorted(set(terms) - set(PARAM_NAMES))
    if unknown:
        raise ValueError(f"randomize_only: unknown Table 9 terms {unknown}; known: {list(PARAM_NAMES)}")
    return {"enabled": True, **{p: [nominal[p], nominal[p]] for p in PARAM_NAMES if p not in terms}}


def term_sensitivity(checkpoint, references: dict | None = None, groups=None, num_envs: int = 100,
                     trials: int = 2, seeds=range(1), sim: dict | None = None, progress: bool = True,
                     table9_ranges: bool = False) -> list:
    """EvalResults labelled ``nominal``, each group of ``groups`` (names of TERM_GROUPS; default all of them),
    and ``all``. ``sim`` is merged into every row's sim section first (e.g. ``{"randomization":
    {"contact_combine": "average"}}``). The run's own ranges are the ones sampled, or with ``table9_ranges``
    those of Table 9 (RandomizationConfig's defaults; e.g. for a run trained on a narrower randomization)."""
    from dsr.evaluation.harness import evaluate

    groups = list(TERM_GROUPS) if groups is None else list(groups)
    unknown = [g for g in groups if g not in TERM_GROUPS]
    if unknown:
        raise ValueError(f"term_sensitivity: unknown term groups {unknown}; known: {list(TERM_GROUPS)}")
    nominal = nominal_parameters(checkpoint)
    extra = dict((sim or {}).get("randomization", {}))
    if table9_ranges:
        from dsr.sim.config import RandomizationConfig

        table9 = RandomizationConfig()
        extra = {**{p: list(getattr(table9, p)) for p in PARAM_NAMES}, **extra}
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
    lines = ([title, ""] if title else []) + ["| randomized terms | SR (%) | change (points) | OTE (m) | OOE (deg) |",
                                              "|---|---:|---:|---:|---:|"]
    for r in results:
        change = "-" if base is None or r.label == "nominal" else f"{100 * (r.sr - base):+.1f}"
        lines.append(f"| {r.label} | {100 * r.sr:.1f} | {change} | {r.ote_m:.3f} | {r.ooe_deg:.1f} |")
    r0 = results[0]
    lines += ["", f"{r0.num_envs} environments x {r0.trials} trials x {len(r0.seeds)} seeds per row "
              f"({r0.episodes} episodes); every term outside a row's group at its nominal value."]
    md = "\n".join(lines) + "\n"
    atomic_write_text(out.with_suffix(".md"), md)
    atomic_write_text(out.with_suffix(".csv"), "label,sr,ote_m,ooe_deg,episodes\n" + "".join(
        f"{r.label},{r.sr:.6g},{r.ote_m:.6g},{r.ooe_deg:.6g},{r.episodes}\n" for r in results))
    import io

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from dsr.io_utils import atomic_write_bytes

    fig, ax = plt.subplots(figsize=(8, 0.35 * len(results) + 1.2))
    ax.barh([r.label for r in results][::-1], [100 * r.sr for r in results][::-1], color="tab:blue")
    if base is not None:
        ax.axvline(100 * base, color="k", lw=0.8, ls="--", label="nominal")
        ax.legend(loc="lower right")
    ax.set_xlabel("success rate (%)")
    ax.set_xlim(0, 100)
    ax.set_title(title or "SR with one group of Table 9 terms randomized")
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    plt.close(fig)
    atomic_write_bytes(out.with_suffix(".png"), buf.getvalue())
    return md
