"""The training set of the priors: features tau (N, T, 93), conditioning o0 (N, 9) and task texts, the 95/5 split
and the normalization statistics (per feature, from the training split only).

o0 = the object's pose at frame 0 as [position (3) [m, world], rot6d (6)] = features[:, 0, 9:18].
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from dsr.data.features import FEATURE_SLICES
from dsr.data.schema import FEATURE_DIM

__all__ = ["O0_SLICE", "POSITION_FEATURES", "PriorData", "Normalizer", "load_augmented", "o0_from_features",
           "split_indices", "o0_range", "o0_outside_range"]

O0_SLICE = slice(FEATURE_SLICES["object_pos"].start, FEATURE_SLICES["object_rot6d"].stop)  # 9:18
#: the features that are positions [m]: the wrist's, the object's (world) and the hand keypoints' (wrist frame)
POSITION_FEATURES = np.r_[FEATURE_SLICES["wrist_pos"], FEATURE_SLICES["object_pos"], FEATURE_SLICES["keypoints"]]


def o0_from_features(x: np.ndarray) -> np.ndarray:
    """(N, T, 93) -> (N, 9) initial object pose (position, rot6d)."""
    return np.ascontiguousarray(x[:, 0, O0_SLICE])


@dataclass
class Normalizer:
    """Per-feature statistics of the training split: feat_mean/feat_std (93,), o0_mean/o0_std (9,)."""
    feat_mean: np.ndarray
    feat_std: np.ndarray
    o0_mean: np.ndarray
    o0_std: np.ndarray

    @classmethod
    def fit(cls, x: np.ndarray, o0: np.ndarray, min_std: float = 1e-6,
            position_std_floor_m: float = 0.0) -> "Normalizer":
        """Statistics of x (N, T, 93) and o0 (N, 9). ``position_std_floor_m``: the least std [m] of a position
        feature (wrist, object, keypoints): a feature that moves less than the floor, such as a keypoint rigid in
        the wrist frame whose spread is its sensor noise, is scaled as if it spread that much instead of having its
        noise magnified to unit variance."""
        if not (np.isfinite(position_std_floor_m) and position_std_floor_m >= 0):
            raise ValueError(f"position_std_floor_m: expected a finite std >= 0 [m], got {position_std_floor_m!r}")
        flat = x.reshape(-1, x.shape[-1])
        floor = np.full(flat.shape[-1], min_std)
        floor[POSITION_FEATURES] = max(position_std_floor_m, min_std)
        return cls(flat.mean(0), np.maximum(flat.std(0), floor), o0.mean(0), np.maximum(o0.std(0), min_std))

    def norm_x(self, x):
        return (x - self.feat_mean) / self.feat_std

    def denorm_x(self, x):
        return x * self.feat_std + self.feat_mean

    def norm_o0(self, o0):
        return (o0 - self.o0_mean) / self.o0_std

    def to_dict(self) -> dict:
        return {k: np.asarray(getattr(self, k), np.float64).tolist() for k in ("feat_mean", "feat_std", "o0_mean", "o0_std")}

    @classmethod
    def from_dict(cls, d: dict, where: str = "normalizer") -> "Normalizer":
        want = {"feat_mean": FEATURE_DIM, "feat_std": FEATURE_DIM, "o0_mean": 9, "o0_std": 9}
        arrs = {}
        for k, n in want.items():
            if k not in d:
                raise ValueError(f"{where}: missing '{k}'")
            a = np.asarray(d[k], np.float64)
            if a.shape != (n,) or not np.all(np.isfinite(a)):
                raise ValueError(f"{where}.{k}: expected {n} finite values, got shape {a.shape}")
            arrs[k] = a
        if np.any(arrs["feat_std"] <= 0) or np.any(arrs["o0_std"] <= 0):
            raise ValueError(f"{where}: std must be > 0")
        return cls(**arrs)


@dataclass
class PriorData:
    x: np.ndarray          #: (N, T, 93) float64 features
    o0: np.ndarray         #: (N, 9)
    texts: list            #: N task strings
    tasks: list            #: N task names
    fps: np.ndarray        #: (N,) frame rates [Hz]

    def __len__(self):
        return self.x.shape[0]

    def subset(self, idx) -> "PriorData":
        idx = np.asarray(idx)
        return PriorData(self.x[idx], self.o0[idx], [self.texts[i] for i in idx], [self.tasks[i] for i in idx],
                         self.fps[idx])


def load_augmented(path: str | Path, max_per_task: int | None = None) -> PriorData:
    """Read every shard under ``path`` (a data root with augmented/, or the augmented/ folder itself)."""
    from dsr.data.features import to_features
    from dsr.data.io import load_shard

    p = Path(path)
    if (p / "augmented").is_dir():
        p = p / "augmented"
    files = sorted(f for f in p.glob("*.npz") if f.name != "norm_stats.npz")
    if not files:
        raise FileNotFoundError(f"no augmented shards in {p}: run `dsr data demos` and `dsr data augment` first")
    xs, texts, tasks, fps, count = [], [], [], [], {}
    for f in files:
        trajs, meta = load_shard(f)
        task = meta.get("task", trajs[0].meta.object_name)
        for tr in trajs:
            if max_per_task is not None and count.get(task, 0) >= max_per_task:
                break
            count[task] = count.get(task, 0) + 1
            xs.append(to_features(tr))
            texts.append(tr.meta.task_text)
            tasks.append(task)
            fps.append(tr.meta.fps)
    x = np.stack(xs)
    return PriorData(x, o0_from_features(x), texts, tasks, np.asarray(fps))


def split_indices(n: int, val_fraction: float, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Seeded permutation -> (train, val) indices, val = the first ceil(val_fraction n) (at least 1 when n > 1)."""
    perm = np.random.default_rng(seed).permutation(n)
    n_val = min(max(int(np.ceil(val_fraction * n)), 1 if n > 1 else 0), n - 1)
    return np.sort(perm[n_val:]), np.sort(perm[:n_val])


def o0_range(data: PriorData) -> dict:
    """{task text: {"xy_min": [x, y], "xy_max": [x, y]}}: the box of the initial object positions [m, world] of
    ``data`` per task (stored in every prior checkpoint; sampling outside it is extrapolation)."""
    out = {}
    for text in sorted(set(data.texts)):
        xy = data.o0[[i for i, t in enumerate(data.texts) if t == text], :2]
        out[text] = {"xy_min": xy.min(0).tolist(), "xy_max": xy.max(0).tolist()}
    return out


def o0_outside_range(o0: np.ndarray, box: dict, margin_m: float = 0.01) -> np.ndarray:
    """(N,) bool: initial object positions (N, 9) outside ``box`` (one task's ``o0_range``) by more than margin."""
    lo, hi = np.asarray(box["xy_min"]) - margin_m, np.asarray(box["xy_max"]) + margin_m
    xy = np.asarray(o0)[:, :2]
    return np.any((xy < lo) | (xy > hi), axis=1)
