"""References for RL episodes: one (T, 93) trajectory per instance, at the policy rate (20 Hz), fixed for the
episode, its first object pose o0 being where the object is placed (DexEnv places it at exactly o0).

Three sources behind one callable, ``sampler(env_ids (M,), rng) -> list of M (T_i, 93) arrays``, which is what
``DexEnv(reference_sampler=...)`` calls at every automatic reset:

- ``BankSampler``: draws uniformly from a pre-sampled bank (the prior run once, batched, on initial object poses
  drawn from the task's initial region). Cheap at reset; the default for training.
- ``PriorSampler``: samples the task's initial region and queries the prior for exactly those poses, batched
  over the reset instances. Fresh references every episode, one flow-matching solve per reset batch.
- ``DataSampler``: the task's demonstration trajectories (scripted demonstrations or a folder of ``.npz``);
  no prior needed.
Prior outputs and data come at their own frame rate; every reference is resampled to the policy rate on load.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

__all__ = ["to_policy_rate", "ReferenceRefiner", "BankSampler", "PriorSampler", "DataSampler", "make_reference_sampler",
           "generate_task_bank", "write_task_bank", "initial_o0", "anchor_to_rest", "task_object_radius"]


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


def initial_o0(task: str, rng: np.random.Generator, n: int) -> np.ndarray:
    """(n, 9) initial object poses [position, rot6d] uniform in the task's initial region (configs/tasks)."""
    from dsr import kernels
    from dsr.tasks import load_task_config
    from dsr.tasks.initial import sample_initial_poses

    pos, quat = sample_initial_poses(load_task_config(task), rng, n)
    return np.concatenate([pos, kernels.matrix_to_rot6d(kernels.quat_to_matrix(quat))], axis=1)


def generate_task_bank(checkpoint, out, task: str, num: int, seed: int = 0, device: str = "cpu") -> Path:
    """A bank (dsr.prior.bank format) of ``num`` prior references for initial object poses drawn uniformly from
    the task's initial region, the reset distribution of the RL environment."""
    from dsr.prior.bank import generate_bank

    return generate_bank(checkpoint, out, num, task, seed=seed, device=device,
                         o0=initial_o0(task, np.random.default_rng(seed), num))


def write_task_bank(prior, out, task: str, num: int = 1024, seed: int = 0, device: str = "cpu", log=print) -> Path:
    """``dsr rl bank``: ``generate_task_bank`` from the prior checkpoint ``prior`` into ``out``, timed and logged
    in one line. Returns the bank's path."""
    import time

    t0 = time.perf_counter()
    path = generate_task_bank(prior, out, task, num, seed=seed, device=device)
    log(f"wrote {num} {task} references for initial poses in the task's region to {path} "
        f"({time.perf_counter() - t0:.1f} s)")
    return path


def _start_at_o0(features: np.ndarray, o0: np.ndarray) -> np.ndarray:
    """The first frame's object pose set to the pose the prior was conditioned on, o0 (M, 9) [position, rot6d].

    The prior reproduces its condition only approximately (the cpu-profile HOI-MMFP's first bowl frames sit a
    median 6 mm below the table); the environment places the object at the first frame, so without this it would
    start inside the table and pop out. Later frames are the prior's, untouched."""
    from dsr.data.features import FEATURE_SLICES

    out = features.copy()
    out[:, 0, FEATURE_SLICES["object_pos"]] = o0[:, :3]
    out[:, 0, FEATURE_SLICES["object_rot6d"]] = o0[:, 3:9]
    return out


def _min_jerk(s: np.ndarray) -> np.ndarray:
    return s * s * s * (10.0 - 15.0 * s + 6.0 * s * s)


def anchor_to_rest(features: np.ndarray, object_radius: float, margin: float = 0.05) -> np.ndarray:
    """Object-centric re-anchoring of prior references (M, T, 93) whose frame 0 holds the true rest pose o0.

    A prior sample's object drifts before the hand reaches it (the cpu-profile HOI-MMFP: 2.0 cm at t = 10,
    4.3 cm at t = 20), and the hand goes where the sample's drifted object is, not where the real one rests.
    Here the object rests at o0 until the hand arrives (frame t_a: the first frame with a fingertip within
    ``object_radius + margin`` of the object's origin). From t_a on, every frame (wrist, object) is moved by the
    rigid correction C = o0 o(t_a)^-1, which puts the sample's object at t_a onto o0 and keeps the hand-object
    relation of the sample (the part that the grasp depends on); during the reach, C is blended in from the
    identity with a minimum-jerk profile (rotation by a scaled axis-angle). Keypoints are in the wrist frame and
    move with it. A sample whose hand never arrives is returned unchanged.
    """
    from dsr import kernels
    from dsr.data.features import FEATURE_SLICES as FS
    from dsr.sim.reference import FINGERTIP_KEYPOINTS

    x = np.array(features, dtype=np.float64)
    if x.ndim != 3 or x.shape[2] != 93:
        raise ValueError(f"features: expected (M, T, 93), got {x.shape}")
    M, T, _ = x.shape
    flat = lambda k: np.ascontiguousarray(x[:, :, FS[k]].reshape(M * T, -1))  # noqa: E731
    R_w = kernels.rot6d_to_matrix(flat("wrist_rot6d")).reshape(M, T, 3, 3)
    R_o = kernels.rot6d_to_matrix(flat("object_rot6d")).reshape(M, T, 3, 3)
    p_w, p_o = x[:, :, FS["wrist_pos"]], x[:, :, FS["object_pos"]]
    tips_in_wrist = x[:, :, FS["keypoints"]].reshape(M, T, 25, 3)[:, :, FINGERTIP_KEYPOINTS]
    tips = np.einsum("mtij,mtkj->mtki", R_w, tips_in_wrist) + p_w[:, :, None]
    near = np.linalg.norm(tips - p_o[:, :, None], axis=3).min(axis=2) < object_radius + margin  # (M, T)
    arrived = near.any(axis=1)
    t_a = np.where(arrived, near.argmax(axis=1), 0)
    rows = np.arange(M)
    R_c = R_o[:, 0] @ np.swapaxes(R_o[rows, t_a], 1, 2)  # (M, 3, 3)
    p_c = p_o[:, 0] - np.einsum("mij,mj->mi", R_c, p_o[rows, t_a])
    s = _min_jerk(np.clip(np.arange(T)[None] / np.maximum(t_a, 1)[:, None], 0.0, 1.0))  # (M, T)
    s = np.where(arrived[:, None], s, 0.0)
    aa = kernels.matrix_to_axis_angle(np.ascontiguousarray(R_c))  # (M, 3)
    R_s = kernels.axis_angle_to_matrix(np.ascontiguousarray((s[:, :, None] * aa[:, None]).reshape(M * T, 3)))
    R_s = R_s.reshape(M, T, 3, 3)
    p_s = s[:, :, None] * p_c[:, None]
    move = lambda R, p: (R_s @ R, np.einsum("mtij,mtj->mti", R_s, p) + p_s)  # noqa: E731
    R_w, p_w = move(R_w, p_w)
    R_o, p_o = move(R_o, p_o)
    resting = (np.arange(T)[None] <= t_a[:, None]) & arrived[:, None]
    p_o = np.where(resting[:, :, None], p_o[:, :1], p_o)
    R_o = np.where(resting[:, :, None, None], R_o[:, :1], R_o)
    x[:, :, FS["wrist_pos"]] = p_w
    x[:, :, FS["wrist_rot6d"]] = kernels.matrix_to_rot6d(np.ascontiguousarray(R_w.reshape(M * T, 3, 3))).reshape(M, T, 6)
    x[:, :, FS["object_pos"]] = p_o
    x[:, :, FS["object_rot6d"]] = kernels.matrix_to_rot6d(np.ascontiguousarray(R_o.reshape(M * T, 3, 3))).reshape(M, T, 6)
    return x


class ReferenceRefiner:
    """The post-processing of prior references (dsr.rl.reference_filters), in order: the Gaussian low-pass
    (``smooth_s`` [s], 0 = off), the first object pose set to o0, the re-anchoring (``anchor_radius``, None =
    off) and the screen against the task's own success criterion (``screen_task``, None = off)."""

    def __init__(self, policy_dt: float, smooth_s: float = 0.0, anchor_radius: float | None = None,
                 screen_task: str | None = None):
        self.policy_dt, self.smooth_s = policy_dt, smooth_s
        self.anchor_radius, self.screen_task = anchor_radius, screen_task

    def __call__(self, features: np.ndarray, o0: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(M, T, 93) references at the policy rate and their rest poses o0 (M, 9) -> (refined (M, T, 93),
        kept (M,) bool: the ones that pass the screen, all True without one)."""
        from dsr.rl.reference_filters import screen_references, smooth_references

        x = smooth_references(features, self.smooth_s, self.policy_dt) if self.smooth_s > 0 else features
        x = _start_at_o0(x, o0)
        if self.anchor_radius is not None:
            x = anchor_to_rest(x, self.anchor_radius)
        if self.screen_task is None:
            return x, np.ones(x.shape[0], dtype=bool)
        return x, screen_references(x, self.screen_task, self.policy_dt)["ok"]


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

    def __len__(self) -> int:
        return self.features.shape[0]

    def __call__(self, env_ids, rng: np.random.Generator) -> np.ndarray:
        return self.features[rng.integers(len(self), size=np.asarray(env_ids).size)]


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
        o0 = initial_o0(self.task, rng, n)
        self._calls += 1
        x = self.prior.sample(self.text, o0, seed=int(rng.integers(2**31)))
        return self.refiner(to_policy_rate(x, self.prior.fps(self.text), self.policy_dt), o0)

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
    return BankSampler(path, policy_dt, refiner=refiner)


def task_object_radius(task: str) -> float:
    """The task object's bounding-sphere radius about its frame origin [m] (the nominal scene's)."""
    from dsr.sim.scene import build_scene

    return float(build_scene(task)[1].object_bounding_radius)
