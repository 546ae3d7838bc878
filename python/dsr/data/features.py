"""The D = 93 feature vector of a trajectory (Sec. 3.1) and per-feature normalization statistics.

Layout of one frame: wrist position 3 [m, world], wrist rot6d 6, object position 3 [m, world], object rot6d 6,
keypoints 75 (25 x 3 [m, wrist frame], keypoint-major). rot6d follows docs/conventions.md (first two columns).
The round trip is exact for positions and keypoints, and exact up to Gram-Schmidt re-orthonormalization for the
rotations (exact to machine precision for orthonormal input).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dsr import kernels
from dsr.data.schema import FEATURE_DIM, NUM_KEYPOINTS, Trajectory, TrajectoryMeta

__all__ = ["FEATURE_SLICES", "to_features", "from_features", "NormStats", "compute_norm_stats"]

FEATURE_SLICES = {
    "wrist_pos": slice(0, 3),
    "wrist_rot6d": slice(3, 9),
    "object_pos": slice(9, 12),
    "object_rot6d": slice(12, 18),
    "keypoints": slice(18, 93),
}


def to_features(traj: Trajectory) -> np.ndarray:
    """Trajectory -> (T, 93) float64 features."""
    T = traj.num_frames
    x = np.empty((T, FEATURE_DIM))
    x[:, FEATURE_SLICES["wrist_pos"]] = traj.wrist_pos
    x[:, FEATURE_SLICES["wrist_rot6d"]] = kernels.matrix_to_rot6d(np.ascontiguousarray(traj.wrist_rot))
    x[:, FEATURE_SLICES["object_pos"]] = traj.object_pos
    x[:, FEATURE_SLICES["object_rot6d"]] = kernels.matrix_to_rot6d(np.ascontiguousarray(traj.object_rot))
    x[:, FEATURE_SLICES["keypoints"]] = traj.keypoints.reshape(T, 3 * NUM_KEYPOINTS)
    return x


def from_features(x: np.ndarray, meta: TrajectoryMeta) -> Trajectory:
    """(T, 93) features -> Trajectory; the rot6d parts are re-orthonormalized by Gram-Schmidt."""
    x = np.asarray(x, dtype=np.float64)
    if x.ndim != 2 or x.shape[1] != FEATURE_DIM:
        raise ValueError(f"x: expected shape (T, {FEATURE_DIM}), got {x.shape}")
    T = x.shape[0]
    return Trajectory(
        wrist_pos=x[:, FEATURE_SLICES["wrist_pos"]].copy(),
        wrist_rot=kernels.rot6d_to_matrix(np.ascontiguousarray(x[:, FEATURE_SLICES["wrist_rot6d"]])),
        object_pos=x[:, FEATURE_SLICES["object_pos"]].copy(),
        object_rot=kernels.rot6d_to_matrix(np.ascontiguousarray(x[:, FEATURE_SLICES["object_rot6d"]])),
        keypoints=x[:, FEATURE_SLICES["keypoints"]].reshape(T, NUM_KEYPOINTS, 3).copy(),
        meta=meta,
    )


@dataclass
class NormStats:
    """Per-feature mean (93,) and std (93,), computed over every frame of a training set."""

    mean: np.ndarray
    std: np.ndarray

    def normalize(self, x: np.ndarray) -> np.ndarray:
        return (x - self.mean) / self.std

    def denormalize(self, z: np.ndarray) -> np.ndarray:
        return z * self.std + self.mean

    def save(self, path) -> None:
        from dsr.io_utils import atomic_save_npz

        atomic_save_npz(path, mean=self.mean, std=self.std)

    @classmethod
    def load(cls, path) -> "NormStats":
        with np.load(path, allow_pickle=False) as z:
            mean, std = z["mean"], z["std"]
        if mean.shape != (FEATURE_DIM,) or std.shape != (FEATURE_DIM,) or not np.all(np.isfinite(mean)) \
                or not np.all(std > 0):
            raise ValueError(f"{path}: mean/std: expected finite ({FEATURE_DIM},) arrays with std > 0")
        return cls(mean, std)


def compute_norm_stats(features: np.ndarray, min_std: float = 1e-6) -> NormStats:
    """features (N, T, 93) or (M, 93) of the training set -> NormStats; std is floored at ``min_std``."""
    flat = np.asarray(features, dtype=np.float64).reshape(-1, FEATURE_DIM)
    return NormStats(flat.mean(axis=0), np.maximum(flat.std(axis=0), min_std))
