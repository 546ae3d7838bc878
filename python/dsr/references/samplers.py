"""The reference samplers of RL episodes: one (T, 93) trajectory per instance, at the policy rate (20 Hz), fixed
for the episode, its first object pose o0 being where the object is placed (DexEnv places it at exactly o0).

Three sources behind one callable, ``sampler(env_ids (M,), rng) -> list of M (T_i, 93) arrays``, which is what
``DexEnv(reference_sampler=...)`` calls at every automatic reset:

- ``BankSampler``: draws uniformly from a pre-sampled bank (the prior run once, batched, on initial object poses
  drawn from the task's initial region: :mod:`dsr.references.banks`). Cheap at reset; the default for training.
- ``PriorSampler``: samples the task's initial region and queries the prior for exactly those poses, batched
  over the reset instances. Fresh references every episode, one flow-matching solve per reset batch.
- ``DataSampler``: the task's demonstration trajectories (scripted demonstrations or a folder of ``.npz``);
  no prior needed.
Prior outputs and data come at their own frame rate; every reference is resampled to the policy rate on load.
Prior references are then refined (:class:`dsr.references.filters.ReferenceRefiner`).

``BankSampler`` and ``PriorSampler`` also sample for given object poses, ``sampler.sample_at(o0 (M, 9), rng) ->
(M, T, 93)``, which the environment's mid-episode re-query calls (``sim.requery``, dsr.sim.requery): the
bank's nearest entry moved rigidly onto the pose, or a prior sample conditioned on it.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from dsr.references.anchoring import task_object_radius
from dsr.references.banks import check_bank_task, generate_task_bank, initial_o0
from dsr.references.filters import ReferenceRefiner

__all__ = ["to_policy_rate", "BankSampler", "PriorSampler", "DataSampler", "make_reference_sampler"]


def to_policy_rate(features: np.ndarray, fps: float, policy_dt: float) -> np.ndarray:
    """(M, T, 93) features at ``fps`` -> (M, T', 93) at 1 / policy_dt over the same duration (lerp + slerp)."""
    from dsr.data.features import from_features, to_features
    from dsr.data.poses import resample_trajectory
    from dsr.data.schema import TrajectoryMeta

    features = np.asarray(features, dtype=np.float64)
    if features.ndim != 3 or features.shape[2] != 93:
        raise ValueError(f"features: expected (M, T, 93), got {features.shape}")
    rate = 1.0 / policy_dt
    if abs(fps - rate) < 1e-9:
        return features
    meta = TrajectoryMeta(task_text="", object_name="", fps=float(fps))
    return np.stack([to_features(resample_trajectory(from_features(x, meta), fps=rate)) for x in features])


class BankSampler:
    """Uniform draws from a bank file (``dsr.prior.bank.load_bank``), resampled to the policy rate and refined
    (:class:`ReferenceRefiner`) once; a screened bank keeps only the references that pass."""

    def __init__(self, bank_path, policy_dt: float, anchor_radius: float | None = None,
                 refiner: ReferenceRefiner | None = None):
        from dsr.prior.bank import load_bank

        bank = load_bank(bank_path)
        self.path = str(bank_path)
        refiner = refiner or ReferenceRefiner(policy_dt, anchor_radius=anchor_radius)
        x, kept = refiner(to_policy_rate(bank["features"], float(bank["fps"]), policy_dt), bank["o0"])
        if not kept.any():
            raise ValueError(f"references.screen: none of the {kept.size} references of {bank_path} meets the "
                             f"{refiner.screen_task} success criterion on its own")
        self.kept_fraction = float(kept.mean())
        self.o0, self.features = bank["o0"][kept], x[kept]
        self.angle_radius_m = 0.1  #: m per rad: how ``sample_at`` weighs the rotation against the position
        self._R_o0 = None

    def __len__(self) -> int:
        return self.features.shape[0]

    def __call__(self, env_ids, rng: np.random.Generator) -> np.ndarray:
        return self.features[rng.integers(len(self), size=np.asarray(env_ids).size)]

    def sample_at(self, o0: np.ndarray, rng: np.random.Generator | None = None) -> np.ndarray:
        """References (M, T, 93) for the object poses o0 (M, 9) [position m world, rot6d]: each the bank entry
        nearest to its pose (position distance plus the rotation angle times ``angle_radius_m`` = 0.1 m), moved by
        the rigid transform T_req T_entry^-1 that puts the entry's first object pose exactly onto the requested
        one (wrist and object of every frame; dsr.sim.requery.rigid_transform)."""
        from dsr import kernels
        from dsr.sim.requery import rigid_transform, rotation_angle

        o0 = np.asarray(o0, dtype=np.float64).reshape(-1, 9)
        R_req = kernels.rot6d_to_matrix(np.ascontiguousarray(o0[:, 3:]))  # (M, 3, 3) object to world
        if self._R_o0 is None:
            self._R_o0 = kernels.rot6d_to_matrix(np.ascontiguousarray(self.o0[:, 3:9]))  # (K, 3, 3)
        dist = np.linalg.norm(o0[:, None, :3] - self.o0[None, :, :3], axis=2) \
            + self.angle_radius_m * rotation_angle(R_req[:, None], self._R_o0[None])  # (M, K)
        k = dist.argmin(axis=1)
        R_c = R_req @ np.swapaxes(self._R_o0[k], 1, 2)
        p_c = o0[:, :3] - np.einsum("mij,mj->mi", R_c, self.o0[k, :3])
        return rigid_transform(self.features[k], R_c, p_c)


class PriorSampler:
    """Batched prior queries for fresh initial poses of the reset instances. With a screening refiner, the
    instances whose sample fails are queried again (fresh poses), up to ``max_rounds`` times; any still failing
    then take a passing sample of the same batch, or, when none passed, keep their own (counted in
    ``unscreened``)."""

    def __init__(self, checkpoint, task: str, policy_dt: float, device: str = "cpu",
                 anchor_radius: float | None = None, refiner: ReferenceRefiner | None = None,
                 max_rounds: int = 4):
        from dsr.prior.api import Prior

        self.prior = Prior.load(checkpoint, device=device)
        names = self.prior.task_names
        self.text = next((t for t, n in names.items() if n == task), None)
        if self.text is None:
            raise ValueError(f"task: {task!r} is not a training task of {checkpoint} ({sorted(names.values())})")
        self.task, self.policy_dt, self.max_rounds = task, policy_dt, max_rounds
        self.refiner = refiner or ReferenceRefiner(policy_dt, anchor_radius=anchor_radius)
        self._calls = 0
        self.unscreened = 0

    def _draw(self, n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        return self._draw_at(initial_o0(self.task, rng, n), rng)

    def _draw_at(self, o0: np.ndarray, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        self._calls += 1
        x = self.prior.sample(self.text, o0, seed=int(rng.integers(2**31)))
        return self.refiner(to_policy_rate(x, self.prior.fps(self.text), self.policy_dt), o0)

    def sample_at(self, o0: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """References (M, T, 93) for the object poses o0 (M, 9) [position m world, rot6d]: one batched prior query
        conditioned on them, refined; with a screening refiner the failing ones are queried again (new seeds,
        the same poses) up to ``max_rounds`` times, and any still failing are kept (counted in ``unscreened``)."""
        o0 = np.asarray(o0, dtype=np.float64).reshape(-1, 9)
        x, kept = self._draw_at(o0, rng)
        for _ in range(self.max_rounds):
            if kept.all():
                break
            redo = np.flatnonzero(~kept)
            x_new, kept_new = self._draw_at(o0[redo], rng)
            if x_new.shape[1] != x.shape[1]:
                break
            x[redo], kept[redo] = x_new, kept_new
        self.unscreened += int((~kept).sum())
        return x

    def __call__(self, env_ids, rng: np.random.Generator) -> np.ndarray:
        x, kept = self._draw(np.asarray(env_ids).size, rng)
        for _ in range(self.max_rounds):
            if kept.all():
                break
            redo = np.flatnonzero(~kept)
            x_new, kept_new = self._draw(redo.size, rng)
            if x_new.shape[1] != x.shape[1]:
                break
            x[redo], kept[redo] = x_new, kept_new
        if not kept.all():
            bad = np.flatnonzero(~kept)
            if kept.any():
                x[bad] = x[rng.choice(np.flatnonzero(kept), size=bad.size)]
            else:
                self.unscreened += bad.size
        return x


class DataSampler:
    """Uniform draws from a task's demonstration trajectories: ``folder`` of ``.npz`` trajectory files or shards
    whose names start with the task (``dsr data demos``/``augment`` outputs; also ``folder/<task>/*.npz``), or None
    for the scripted demonstrations generated in memory from ``demo_seed``."""

    def __init__(self, task: str, policy_dt: float, folder: str | Path | None = None, demo_seed: int = 0):
        from dsr.data.features import to_features
        from dsr.data.poses import resample_trajectory

        if folder:
            root = Path(folder)
            files = sorted(root.glob(f"{task}_*.npz")) + sorted((root / task).glob("*.npz"))
            if not files:
                raise FileNotFoundError(f"references.data: no {task}_*.npz or {task}/*.npz trajectories in {root}")
            trajs = [t for f in files for t in _load_trajectories(f)]
        else:
            from dsr.data.demos import make_task_demos

            trajs = make_task_demos(task, seed=demo_seed)
        self.features = [to_features(resample_trajectory(t, fps=1.0 / policy_dt)) for t in trajs]

    def __len__(self) -> int:
        return len(self.features)

    def __call__(self, env_ids, rng: np.random.Generator) -> list:
        return [self.features[i] for i in rng.integers(len(self), size=np.asarray(env_ids).size)]


def _load_trajectories(path: Path) -> list:
    """The trajectories of one ``.npz``: a single trajectory file or a shard (``dsr data augment``)."""
    from dsr.data.io import _open_npz, load_shard, load_trajectory

    with _open_npz(path) as z:  # a corrupt file raises DataValidationError naming it
        shard = "dataset_json" in z.files
    return load_shard(path)[0] if shard else [load_trajectory(path)]


def make_reference_sampler(cfg, run_dir: Path | None = None, policy_dt: float = 0.05):
    """The sampler of an RlConfig's ``references`` section (``bank`` without a file generates one from the prior
    checkpoint into ``run_dir/bank_<task>.npz`` and reuses it when it exists)."""
    r = cfg.references
    if r.source == "data":
        return DataSampler(cfg.task, policy_dt, r.data or None, demo_seed=r.demo_seed)
    refiner = ReferenceRefiner(policy_dt, smooth_s=r.smooth_s,
                               anchor_radius=task_object_radius(cfg.task) if r.anchor else None,
                               screen_task=cfg.task if r.screen else None)
    if r.source == "prior":
        return PriorSampler(r.prior_checkpoint, cfg.task, policy_dt, device=cfg.device, refiner=refiner)
    path = Path(r.bank) if r.bank else Path(run_dir or ".") / f"bank_{cfg.task}.npz"
    if not path.is_file():
        if r.bank:
            raise FileNotFoundError(f"references.bank: no such file {path}")
        generate_task_bank(r.prior_checkpoint, path, cfg.task, r.bank_size, seed=cfg.seed, device=cfg.device)
    return BankSampler(check_bank_task(path, cfg.task), policy_dt, refiner=refiner)
