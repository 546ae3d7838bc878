"""How much the contact state b flickers from one policy step to the next, read two ways.

MuJoCo's soft contacts under a steady grip come and go from one 1/120 s substep to the next. With
``observation.contact_reading: last`` b is read at the policy step's last substep, so a zone pressed all step
long can read 0 for one step; with ``mean`` it is read from the mean force over the step's substeps
(dsr.sim.backend.SENSOR_READINGS). ``contact_chatter`` rolls a teacher or a student out on a bank and reads
the same substeps both ways: how often each zone's state flips, the one-step gaps (1 between two 1s) and
blips (0 1 0), and, for a student, the F1 of its predicted contacts against either reading. A one-step gap is
noise a 20 Hz policy cannot act on and no proprioception can predict, so it bounds what a student's F1 can
reach.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
import torch

from dsr.sim.backend import SENSOR_READINGS
from dsr.student.distill import f1_from_counts

__all__ = ["ChatterStats", "chatter_stats", "contact_chatter", "write_chatter_table"]


@dataclass
class ChatterStats:
    """The contact state of one reading over (T, N, 11) policy steps x instances x zones."""

    reading: str
    #: share of zone-steps in contact
    contact_share: float
    #: share of zone-steps whose state differs from the step before
    flips: float
    #: per zone-step, a step out of contact between two in contact (1 0 1)
    one_step_gaps: float
    #: per zone-step, a step in contact between two out of contact (0 1 0)
    one_step_blips: float
    #: a student's F1 over all zones against this reading (None for a teacher)
    student_f1: float | None = None
    #: the share of the student's wrong zone-steps within one step of a state change of this reading
    errors_at_flips: float | None = None

    def to_json(self) -> dict:
        return asdict(self)


def chatter_stats(b, reading: str = "", predicted=None) -> ChatterStats:
    """ChatterStats of contact states ``b`` (T, N, Z) bool, and the F1 of ``predicted`` (T, N, Z) bool against
    them if given."""
    b = np.asarray(b, dtype=bool)
    if b.ndim != 3 or b.shape[0] < 3:
        raise ValueError(f"chatter_stats: expected (T >= 3, N, Z) contact states, got {b.shape}")
    inner = b[1:-1]
    gaps = (~inner & b[:-2] & b[2:]).sum() / b.size
    blips = (inner & ~b[:-2] & ~b[2:]).sum() / b.size
    f1 = near = None
    if predicted is not None:
        p = np.asarray(predicted, dtype=bool)
        if p.shape != b.shape:
            raise ValueError(f"chatter_stats: predicted {p.shape} and b {b.shape} differ")
        f1 = f1_from_counts((p & b).sum(), (p & ~b).sum(), (~p & b).sum())
        changed = np.zeros_like(b)  # step t differs from t - 1 or from t + 1
        changed[1:] |= b[1:] != b[:-1]
        changed[:-1] |= b[:-1] != b[1:]
        wrong = p != b
        near = float((wrong & changed).sum() / wrong.sum()) if wrong.any() else float("nan")
    return ChatterStats(reading=reading, contact_share=float(b.mean()), flips=float((b[1:] != b[:-1]).mean()),
                        one_step_gaps=float(gaps), one_step_blips=float(blips), student_f1=f1,
                        errors_at_flips=near)


def contact_chatter(checkpoint, references: dict, randomization: bool = True, num_envs: int = 100,
                    seed: int = 0, threads: int = 1) -> list[ChatterStats]:
    """ChatterStats of each reading (SENSOR_READINGS) over the first episode of ``num_envs`` instances of
    ``checkpoint`` (a teacher or a student) on ``references`` (a references section, e.g. ``{"source": "bank",
    "bank": PATH}``), Table 9 randomization on or off. The policy acts on the reading its run was trained
    with; both readings come from the same substeps."""
    from dsr.evaluation.harness import diagnostic_env, load_policy
    from dsr.rl.train import ACTOR_GROUPS
    from dsr.sim.backend import RolloutBackend
    from dsr.sim.scene import read_contacts

    if int(num_envs) < 1:
        raise ValueError(f"contact_chatter: num_envs must be >= 1, got {num_envs}")
    ck = torch.load(checkpoint, map_location="cpu", weights_only=False)
    if "dsr_config" not in ck:
        raise ValueError(f"{checkpoint}: not a dsr teacher or student checkpoint (no 'dsr_config')")
    is_student = ck.get("dsr_kind") == "student"
    env, vec = diagnostic_env(ck, references, {"randomization": {"enabled": bool(randomization)}}, num_envs, seed,
                              threads, ACTOR_GROUPS + ("priv",) + (("student",) if is_student else ()),
                              "contact_chatter")
    try:
        if not isinstance(env.backend, RolloutBackend):
            raise ValueError(f"contact_chatter: needs the CPU RolloutBackend's substep sensors, got "
                             f"{type(env.backend).__name__}")
        policy = load_policy(checkpoint, vec)
        student = None
        if is_student:
            from dsr.student.distill import load_student

            student = load_student(ck, "cpu")[0]
        oc = env.cfg.observation
        read = lambda s: read_contacts(s, env.index, oc.force_scale, oc.contact_threshold)[0] > 0.5  # noqa: E731
        labels = {r: [] for r in SENSOR_READINGS}
        predicted = []
        obs = vec.get_observations()
        for _ in range(int(env.episode_length().min()) - 1):  # within every instance's first episode
            with torch.inference_mode():
                obs = vec.step(policy(obs))[0]
                if student is not None:
                    out = student.forward_all(obs["student"])
                    predicted.append((out["b_prob"] > student.contact_threshold).numpy())
            window = env.backend.substep_sensordata()  # (N, S, nsensordata)
            labels["last"].append(read(window[:, -1]))
            labels["mean"].append(read(window.mean(axis=1)))
    finally:
        env.close()
    pred = np.stack(predicted) if predicted else None
    return [chatter_stats(np.stack(v), r, pred) for r, v in labels.items()]


def write_chatter_table(stats: list[ChatterStats], out_md=None) -> str:
    """A markdown table, a row per reading; written to ``out_md`` (atomically) if given."""
    rows = ["| reading | in contact | state flips | one-step gaps | one-step blips | student F1 "
            "| student errors at a flip |", "|---|---:|---:|---:|---:|---:|---:|"]
    for s in stats:
        f1 = "-" if s.student_f1 is None else f"{s.student_f1:.3f}"
        near = "-" if s.errors_at_flips is None else f"{100 * s.errors_at_flips:.0f} %"
        rows.append(f"| {s.reading} | {100 * s.contact_share:.1f} % | {100 * s.flips:.2f} % | "
                    f"{100 * s.one_step_gaps:.2f} % | {100 * s.one_step_blips:.2f} % | {f1} | {near} |")
    text = "\n".join(rows) + "\n\nPer zone-step (policy steps x instances x 11 zones).\n"
    if out_md is not None:
        from dsr.io_utils import atomic_write_text

        atomic_write_text(out_md, text)
    return text
