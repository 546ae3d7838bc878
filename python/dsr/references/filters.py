"""Post-processing of prior references before they reach the environment (docs/rl.md, "Reference filters").

The cpu-profile HOI-MMFP's samples carry frame-to-frame noise that the demonstrations do not: at the 20 Hz
policy rate the bowl bank's object moves with a mean |acceleration| of 6.7 m/s^2 (median over samples) against
0.33 m/s^2 in the demonstrations, which is about 7 mm of jitter per frame. And a quarter of its bowl samples end
outside the task's target region, so no policy that tracks them can succeed. Two filters, both vectorized over
M references (M, T, 93) at the policy rate:

- :func:`smooth_references`: a Gaussian low-pass along time of every feature (rotations through their 6-d
  representation, re-orthonormalized), with the edge frames repeated so the endpoints are kept.
- :func:`screen_references`: which references meet their own task's success criterion (the reference's object
  trajectory, scored by :class:`dsr.tasks.success.SuccessTracker` against its own final pose): the target
  region, uprightness, the pour or the strike, and coming to rest.

:class:`ReferenceRefiner` applies them, with the first object pose set to o0 and the re-anchoring
(:mod:`dsr.references.anchoring`), as an RL config's ``references`` section asks.
"""
from __future__ import annotations

import numpy as np

from dsr.references.anchoring import anchor_to_rest

__all__ = ["smooth_references", "screen_references", "ReferenceRefiner"]


def _check(features) -> np.ndarray:
    x = np.asarray(features, dtype=np.float64)
    if x.ndim != 3 or x.shape[2] != 93:
        raise ValueError(f"features: expected (M, T, 93), got {x.shape}")
    if not np.all(np.isfinite(x)):
        raise ValueError("features: contains non-finite values")
    return x


def smooth_references(features, sigma_s: float, dt: float) -> np.ndarray:
    """(M, T, 93) references low-passed along time with a Gaussian of standard deviation ``sigma_s`` [s].

    ``dt`` [s] is the frame period. The kernel is truncated at 3 sigma and the sequence padded by repeating its
    first and last frames, so a constant trajectory is unchanged. sigma_s = 0 returns a copy."""
    from dsr import kernels
    from dsr.data.features import FEATURE_SLICES as FS

    x = _check(features)
    if not (np.isfinite(sigma_s) and sigma_s >= 0):
        raise ValueError(f"sigma_s: expected a finite value >= 0 [s], got {sigma_s}")
    if not (np.isfinite(dt) and dt > 0):
        raise ValueError(f"dt: expected a finite value > 0 [s], got {dt}")
    sigma = sigma_s / dt
    if sigma == 0:
        return x.copy()
    M, T, _ = x.shape
    half = int(np.ceil(3 * sigma))
    offsets = np.arange(-half, half + 1)
    taps = np.exp(-0.5 * (offsets / sigma) ** 2)
    taps /= taps.sum()
    src = np.clip(np.arange(T)[:, None] + offsets[None], 0, T - 1)  # (T, K) edge-repeated source frames
    W = np.zeros((T, T))
    np.add.at(W, (np.repeat(np.arange(T), offsets.size), src.ravel()), np.tile(taps, T))
    y = np.einsum("ts,msd->mtd", W, x)
    for key in ("wrist_rot6d", "object_rot6d"):
        r6 = np.ascontiguousarray(y[:, :, FS[key]].reshape(M * T, 6))
        y[:, :, FS[key]] = kernels.matrix_to_rot6d(kernels.rot6d_to_matrix(r6)).reshape(M, T, 6)
    return y


def screen_references(features, task: str, dt: float) -> dict:
    """Whether each of M references (M, T, 93) meets its task's success criterion on its own.

    The reference's object trajectory is fed to a :class:`~dsr.tasks.success.SuccessTracker` step by step, with
    finite-difference velocities (``dt`` [s] the frame period); at the last frame the criterion is checked
    against the reference's own final pose, so ``pos`` and ``angle`` hold by construction and the conditions
    that can fail are the target region, uprightness, the pour or strike event, and being at rest.

    Returns:
        dict of (M,) bool: each condition by name, and ``ok``, all of them.
    """
    from dsr import kernels
    from dsr.data.features import FEATURE_SLICES as FS
    from dsr.tasks.config import load_task_config
    from dsr.tasks.success import SuccessTracker

    x = _check(features)
    if not (np.isfinite(dt) and dt > 0):
        raise ValueError(f"dt: expected a finite value > 0 [s], got {dt}")
    M, T, _ = x.shape
    if T < 2:
        raise ValueError(f"features: expected at least 2 frames, got {T}")
    p = x[:, :, FS["object_pos"]]
    R = kernels.rot6d_to_matrix(np.ascontiguousarray(x[:, :, FS["object_rot6d"]].reshape(M * T, 6)))
    R = R.reshape(M, T, 3, 3)
    quat = kernels.matrix_to_quat(np.ascontiguousarray(R.reshape(M * T, 3, 3))).reshape(M, T, 4)
    v = np.diff(p, axis=1) / dt  # (M, T-1, 3) world
    dR = np.swapaxes(R[:, :-1], 2, 3) @ R[:, 1:]  # R_{t-1}^T R_t: the step in the object frame
    w = kernels.matrix_to_axis_angle(np.ascontiguousarray(dR.reshape(M * (T - 1), 3, 3))).reshape(M, T - 1, 3) / dt
    tracker = SuccessTracker(load_task_config(task), M)
    tracker.reset(rest_z=p[:, 0, 2])
    for t in range(1, T):
        tracker.update(p[:, t], quat[:, t], v[:, t - 1], w[:, t - 1])
    out = tracker.conditions(p[:, -1], quat[:, -1], v[:, -1], p[:, -1], quat[:, -1])
    out["ok"] = np.logical_and.reduce(list(out.values()))
    return out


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


class ReferenceRefiner:
    """The post-processing of prior references, in order: the Gaussian low-pass
    (``smooth_s`` [s], 0 = off), the first object pose set to o0, the re-anchoring (``anchor_radius``, None =
    off) and the screen against the task's own success criterion (``screen_task``, None = off)."""

    def __init__(self, policy_dt: float, smooth_s: float = 0.0, anchor_radius: float | None = None,
                 screen_task: str | None = None):
        self.policy_dt, self.smooth_s = policy_dt, smooth_s
        self.anchor_radius, self.screen_task = anchor_radius, screen_task

    def __call__(self, features: np.ndarray, o0: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(M, T, 93) references at the policy rate and their rest poses o0 (M, 9) -> (refined (M, T, 93),
        kept (M,) bool: the ones that pass the screen, all True without one)."""
        x = smooth_references(features, self.smooth_s, self.policy_dt) if self.smooth_s > 0 else features
        x = _start_at_o0(x, o0)
        if self.anchor_radius is not None:
            x = anchor_to_rest(x, self.anchor_radius)
        if self.screen_task is None:
            return x, np.ones(x.shape[0], dtype=bool)
        return x, screen_references(x, self.screen_task, self.policy_dt)["ok"]
