"""Reference bank for the RL stage: M references of one task with their initial object poses.

Output .npz (atomic): ``o0 (M, 9)`` [position m world, rot6d], ``offsets (M, 3)`` [dx m, dy m, yaw rad] from the
task's nominal object pose, ``features (M, T, 93)``, the decoded ``wrist_pos (M, T, 3)``, ``wrist_rot (M, T, 3, 3)``
R_wrist_to_world, ``object_pos``, ``object_rot``, ``keypoints (M, T, 25, 3)`` (wrist frame), ``fps ()``,
``task_text ()``, ``method ()``, ``checkpoint ()``, ``seed ()``.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

__all__ = ["generate_bank", "load_bank"]


def generate_bank(checkpoint, out, num: int, task: str, seed: int = 0, device: str = "cpu", d_range_m: float = 0.20,
                  yaw_range_deg: float = 30.0, batch_size: int = 4096, o0: np.ndarray | None = None) -> Path:
    """``num`` prior samples for initial object poses ``o0`` (num, 9), or, when None, offsets uniform within
    +/- d_range_m and +/- yaw_range_deg of the task's nominal pose."""
    from dsr.io_utils import atomic_save_npz
    from dsr.prior.api import Prior
    from dsr.prior.metrics import apply_offsets, nominal_o0, offsets_from_o0

    if num < 1:
        raise ValueError(f"num: expected >= 1, got {num}")
    prior = Prior.load(checkpoint, device=device)
    text = next((t for t, n in prior.task_names.items() if n == task), task)
    name = prior.task_names.get(text)
    if name is None:
        raise ValueError(f"task: {task!r} is not a training task of {checkpoint} ({sorted(prior.task_names.values())})")
    nominal = nominal_o0(name)
    if o0 is None:
        rng = np.random.default_rng(seed)
        off = np.stack([rng.uniform(-d_range_m, d_range_m, num), rng.uniform(-d_range_m, d_range_m, num),
                        np.deg2rad(rng.uniform(-yaw_range_deg, yaw_range_deg, num))], 1)
        o0 = apply_offsets(nominal, off)
    else:
        o0 = np.asarray(o0, dtype=np.float64)
        if o0.shape != (num, 9):
            raise ValueError(f"o0: expected ({num}, 9) [position, rot6d], got {o0.shape}")
        off = offsets_from_o0(nominal, o0)
    x = prior.sample(text, o0, seed=seed, batch_size=batch_size)
    trajs = prior.to_trajectories(x, text)
    stack = lambda k: np.stack([getattr(t, k) for t in trajs])  # noqa: E731
    return atomic_save_npz(out, o0=o0, offsets=off, features=x, wrist_pos=stack("wrist_pos"),
                           wrist_rot=stack("wrist_rot"), object_pos=stack("object_pos"), object_rot=stack("object_rot"),
                           keypoints=stack("keypoints"), fps=np.float64(prior.fps(text)), task_text=np.str_(text),
                           method=np.str_(prior.method), checkpoint=np.str_(str(checkpoint)), seed=np.int64(seed))


def load_bank(path) -> dict:
    with np.load(path, allow_pickle=False) as z:
        d = {k: z[k] for k in z.files}
    M = d["o0"].shape[0]
    if d["o0"].shape != (M, 9) or d["features"].shape[0] != M or d["features"].shape[2] != 93:
        raise ValueError(f"{path}: o0/features: expected (M, 9) and (M, T, 93), got {d['o0'].shape}, {d['features'].shape}")
    return d
