"""How much of the object's intrinsics e, and of the teacher's latent z_dyna = mu(norm(e)), the student's 30-step
proprioceptive window can tell at all.

A student's dynamics error (z_rel, dsr.evaluation.adaptation) mixes two causes: what its GRU failed to learn and
what its window does not contain. ``identifiability`` separates them. It rolls a Full student out under
randomization, records its normalized window H_full (30 x 67, the GRU's own input), e and z_dyna every
``stride``-th step of each instance's first episode, then trains a probe network (a GRU, wider than the
student's, or an MLP on the flattened window) on the windows of 70 % of the instances and scores it on the
others: R^2 per component of e, and z's MSE over its variance (the probe's z_rel) over all rows and over the
rows with a hand zone in contact. Instances, not rows, are split, so that a probe cannot score by remembering an
episode's e. The student's own z_rel on the same rows is reported beside it.

The probe's z_rel is an estimate of what the window holds, not a proof: a bigger probe or more instances may
read more. A student scoring well above it has something left to learn; one at it is limited by its input.
``randomize="object"`` draws only the object's terms (the robot's, the desk's and gravity at their nominal
values), which says how much the robot's own randomized dynamics hide the object's in proprioception.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass, field

import numpy as np
import torch

__all__ = ["OBJECT_TERM_GROUPS", "ProbeResult", "collect_windows", "probe_windows", "identifiability",
           "write_identifiability_table"]

#: the Table 9 groups (dsr.evaluation.sensitivity.TERM_GROUPS) of the object's own intrinsics, e's terms
OBJECT_TERM_GROUPS = ("object_mass", "object_friction", "object_restitution", "object_com_offset", "object_scale")
_ROW_KEYS = ("window", "e", "z", "z_hat", "touch")


@dataclass
class ProbeResult:
    """A probe's scores on the held-out instances' rows (see the module docstring)."""

    model: str
    randomize: str
    #: instances rolled out, and those held out of the probe's training
    instances: int
    held_out_instances: int
    #: INTRINSIC_NAMES -> R^2 of the probe's estimate, over all held-out rows and over those in contact
    r2: dict = field(default_factory=dict)
    r2_contact: dict = field(default_factory=dict)
    #: the probe's z MSE over z's variance (1: no better than the mean), all rows and rows in contact
    probe_z_rel: float = float("nan")
    probe_z_rel_contact: float = float("nan")
    #: the student's own z_rel on the same rows
    student_z_rel: float = float("nan")
    student_z_rel_contact: float = float("nan")

    def to_json(self) -> dict:
        return asdict(self)


def collect_windows(checkpoint, references: dict, randomize: str = "all", num_envs: int = 1000, stride: int = 5,
                    seed: int = 0, threads: int = 1) -> dict:
    """Rows of a Full student's first episode on each of ``num_envs`` instances, every ``stride``-th step:
    window (R, 30, 67) float16 (the student's normalized H_full), e (R, 8), z (R, L) the teacher's z_dyna, z_hat
    (R, L) the student's, touch (R,) bool (a hand zone in contact), instance (R,) int. ``randomize``: "all" (the
    run's Table 9 ranges) or "object" (OBJECT_TERM_GROUPS only, every other term at its nominal value)."""
    from dsr.evaluation.harness import diagnostic_env, load_policy
    from dsr.evaluation.sensitivity import TERM_GROUPS, nominal_parameters, randomize_only
    from dsr.rl.train import ACTOR_GROUPS
    from dsr.student.distill import load_student
    from dsr.student.models import split_student_obs

    if randomize not in ("all", "object"):
        raise ValueError(f"identifiability: randomize must be 'all' or 'object', got {randomize!r}")
    if int(num_envs) < 2 or int(stride) < 1:
        raise ValueError(f"identifiability: expected num_envs >= 2 and stride >= 1, got {num_envs} and {stride}")
    ck = torch.load(checkpoint, map_location="cpu", weights_only=False)
    if ck.get("dsr_kind") != "student" or ck.get("dsr_ablation", "full") != "full":
        raise ValueError(f"{checkpoint}: expected a Full student checkpoint (dsr rl distill of a Full teacher)")
    rnd = {"enabled": True}
    if randomize == "object":
        rnd = randomize_only([p for g in OBJECT_TERM_GROUPS for p in TERM_GROUPS[g]], nominal_parameters(checkpoint))
    env, vec = diagnostic_env(ck, references, {"randomization": rnd}, num_envs, seed, threads,
                              ACTOR_GROUPS + ("priv", "student"), "identifiability")
    rows = {k: [] for k in _ROW_KEYS}
    try:
        policy = load_policy(checkpoint, vec)
        student, info = load_student(ck, "cpu")
        teacher = info["teacher"]
        obs = vec.get_observations()
        for t in range(int(env.episode_length().min()) - 1):  # within every instance's first episode
            if t % int(stride) == 0:
                with torch.inference_mode():
                    window = split_student_obs(obs["student"])["H_full"]
                    rows["window"].append(((window - student.mean_history) / student.den_history).half().numpy())
                    rows["z_hat"].append(student.forward_all(obs["student"])["z_hat"].numpy())
                    rows["z"].append(teacher.z_dyna(obs).numpy())
                rows["e"].append(obs["e"].numpy().copy())
                rows["touch"].append((obs["b"] > 0.5).any(dim=-1).numpy())
            with torch.inference_mode():
                obs = vec.step(policy(obs))[0]
    finally:
        env.close()
    out = {k: np.concatenate(v) for k, v in rows.items()}
    out["instance"] = np.tile(np.arange(int(num_envs)), len(rows["e"]))
    return out


class _WindowGRU(torch.nn.Module):
    def __init__(self, input_dim: int, output_dim: int, hidden_dim: int):
        super().__init__()
        self.gru = torch.nn.GRU(input_dim, hidden_dim, 2, batch_first=True)
        self.head = torch.nn.Linear(hidden_dim, output_dim)

    def forward(self, x):
        return self.head(self.gru(x)[0][:, -1])


def _probe_network(model: str, steps: int, width: int, outputs: int, hidden: int) -> torch.nn.Module:
    if model == "gru":
        return _WindowGRU(width, outputs, hidden)
    if model == "mlp":
        return torch.nn.Sequential(torch.nn.Flatten(), torch.nn.Linear(steps * width, 4 * hidden), torch.nn.ELU(),
                                   torch.nn.Linear(4 * hidden, 2 * hidden), torch.nn.ELU(),
                                   torch.nn.Linear(2 * hidden, outputs))
    raise ValueError(f"identifiability: model must be 'gru' or 'mlp', got {model!r}")


def _rel_mse(pred: np.ndarray, target: np.ndarray) -> float:
    """MSE of pred against target (R, L) over target's mean per-column variance (NaN if target is constant)."""
    var = float(target.var(axis=0).mean()) if len(target) else 0.0
    return float(((pred - target) ** 2).mean() / var) if var > 1e-12 else float("nan")


def probe_windows(rows: dict, model: str = "gru", hidden: int = 128, epochs: int = 8, held_out: float = 0.3,
                  seed: int = 0, randomize: str = "") -> ProbeResult:
    """Trains a probe from ``rows["window"]`` (R, K, D) to the standardized [e, z] on the instances outside the
    last ``held_out`` share of instance ids and scores it on those (the epoch with the lowest held-out error).
    ``rows``: collect_windows' keys; e (R, E), z and z_hat (R, L), touch (R,), instance (R,)."""
    from dsr.sim.randomization import INTRINSIC_NAMES

    missing = [k for k in (*_ROW_KEYS, "instance") if k not in rows]
    if missing:
        raise ValueError(f"probe_windows: rows lack {missing}")
    window = np.asarray(rows["window"], dtype=np.float32)
    e, z, z_hat = (np.asarray(rows[k], dtype=np.float64) for k in ("e", "z", "z_hat"))
    touch, inst = np.asarray(rows["touch"], dtype=bool), np.asarray(rows["instance"])
    n = len(window)
    if window.ndim != 3 or any(len(a) != n for a in (e, z, z_hat, touch, inst)) or z.shape != z_hat.shape:
        raise ValueError(f"probe_windows: expected window (R, K, D) and R rows of e, z, z_hat (same shape), touch, "
                         f"instance; got {window.shape}, {e.shape}, {z.shape}, {z_hat.shape}, {touch.shape}, "
                         f"{inst.shape}")
    if not 0.0 < held_out < 1.0:
        raise ValueError(f"probe_windows: held_out must be in (0, 1), got {held_out}")
    if int(epochs) < 1 or int(hidden) < 1:
        raise ValueError(f"probe_windows: expected epochs >= 1 and hidden >= 1, got {epochs} and {hidden}")
    ids = np.unique(inst)
    test_ids = ids[int(round((1.0 - held_out) * len(ids))):]
    test = np.isin(inst, test_ids)
    if test.all() or not test.any():
        raise ValueError(f"probe_windows: {len(ids)} instances leave no training or no held-out instance")
    target = np.concatenate([e, z], axis=1)
    mean, std = target[~test].mean(0), target[~test].std(0) + 1e-8
    y = torch.as_tensor((target - mean) / std, dtype=torch.float32)
    x = torch.as_tensor(window)
    gen = torch.Generator().manual_seed(int(seed))
    torch.manual_seed(int(seed))
    net = _probe_network(model, window.shape[1], window.shape[2], target.shape[1], int(hidden))
    opt = torch.optim.AdamW(net.parameters(), lr=1e-3, weight_decay=1e-4)
    train_rows, test_rows = torch.as_tensor(np.flatnonzero(~test)), torch.as_tensor(np.flatnonzero(test))
    best, best_pred = np.inf, None
    for _ in range(int(epochs)):
        net.train()
        order = train_rows[torch.randperm(len(train_rows), generator=gen)]
        for i in range(0, len(order), 256):
            b = order[i:i + 256]
            loss = ((net(x[b]) - y[b]) ** 2).mean()
            opt.zero_grad()
            loss.backward()
            opt.step()
        net.eval()
        with torch.inference_mode():
            pred = torch.cat([net(x[test_rows[i:i + 2048]]) for i in range(0, len(test_rows), 2048)]).numpy()
        err = float(((pred - y[test_rows].numpy()) ** 2).mean())
        if err < best:
            best, best_pred = err, pred
    pred = best_pred.astype(np.float64) * std + mean
    truth, contact = target[test], touch[test]
    ne = e.shape[1]
    names = INTRINSIC_NAMES if ne == len(INTRINSIC_NAMES) else tuple(f"e{k}" for k in range(ne))

    def r2(mask):
        t, p = truth[mask, :ne], pred[mask, :ne]
        var = ((t - t.mean(0)) ** 2).sum(0)
        return {k: (float(1.0 - ((p[:, j] - t[:, j]) ** 2).sum() / var[j]) if var[j] > 1e-12 else float("nan"))
                for j, k in enumerate(names)}

    zt, zs = truth[:, ne:], z_hat[test]
    return ProbeResult(model=model, randomize=randomize, instances=len(ids), held_out_instances=len(test_ids),
                       r2=r2(np.ones(len(truth), bool)), r2_contact=r2(contact),
                       probe_z_rel=_rel_mse(pred[:, ne:], zt),
                       probe_z_rel_contact=_rel_mse(pred[contact, ne:], zt[contact]),
                       student_z_rel=_rel_mse(zs, zt), student_z_rel_contact=_rel_mse(zs[contact], zt[contact]))


def identifiability(checkpoint, references: dict, randomize: str = "all", num_envs: int = 1000, stride: int = 5,
                    model: str = "gru", hidden: int = 128, epochs: int = 8, seed: int = 0,
                    threads: int = 1) -> ProbeResult:
    """collect_windows then probe_windows (see both)."""
    rows = collect_windows(checkpoint, references, randomize, num_envs, stride, seed, threads)
    return probe_windows(rows, model, hidden, epochs, seed=seed, randomize=randomize)


def write_identifiability_table(results: list[ProbeResult], out_md=None) -> str:
    """A markdown table, a row per result: R^2 per component of e (in contact), and the probe's and the student's
    z_rel over all rows / in contact; written to ``out_md`` (atomically) if given."""
    if not results:
        raise ValueError("write_identifiability_table: no results")
    names = list(results[0].r2)
    short = [n.removeprefix("object_") for n in names]
    rows = ["R^2 of the probe's estimate of each component of e over the held-out instances' steps in contact; "
            "z_rel: z_dyna's MSE over its variance over all of their steps / those in contact.", "",
            "| randomized | probe | " + " | ".join(short) + " | probe z_rel | student z_rel |",
            "|---|---|" + "---:|" * (len(names) + 2)]
    for r in results:
        rows.append(f"| {r.randomize} | {r.model} | " + " | ".join(f"{r.r2_contact[n]:.2f}" for n in names)
                    + f" | {r.probe_z_rel:.3f} / {r.probe_z_rel_contact:.3f}"
                    + f" | {r.student_z_rel:.3f} / {r.student_z_rel_contact:.3f} |")
    text = "\n".join(rows) + "\n"
    if out_md is not None:
        from dsr.io_utils import atomic_write_text

        atomic_write_text(out_md, text)
    return text
