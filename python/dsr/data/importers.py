"""Importers for real recordings: world-frame hand keypoints with a wrist pose and an object pose per frame.

21-point MANO/MediaPipe order: 0 wrist; thumb 1-4 (CMC, MCP, IP, tip); index 5-8 (MCP, PIP, DIP, tip);
middle 9-12; ring 13-16; little 17-20.

Mapping onto our 25-point layout (5 fingers x 5 points, base to tip; see dsr.data.hand):
points 1-4 of finger f are the four 21-point joints of that finger (thumb CMC, MCP, IP, tip; fingers MCP, PIP,
DIP, tip). Point 0 of each finger (the carpal base) has no 21-point counterpart: it is filled with the canonical
hand's carpal base, which is rigid in the wrist frame, scaled by the recorded hand size (wrist to middle MCP).
Lost: the true carpal bases (metacarpal arch), and the 21-point wrist keypoint itself (replaced by the given
wrist pose, whose origin should be that keypoint).
"""
from __future__ import annotations

import numpy as np

from dsr.data.hand import DEFAULT_HAND
from dsr.data.io import validate_trajectory
from dsr.data.poses import resample_trajectory
from dsr.data.schema import Trajectory, TrajectoryMeta

__all__ = ["MANO21_TO_DSR25", "import_world_keypoints"]

#: For our keypoint 5 f + i (i = 1..4), the 21-point index; -1 where there is none (point 0 of each finger).
MANO21_TO_DSR25 = np.array([[-1, 1 + 4 * f, 2 + 4 * f, 3 + 4 * f, 4 + 4 * f] for f in range(5)]).reshape(-1)


def import_world_keypoints(keypoints_world, wrist_pos, wrist_rot, object_pos, object_rot, fps: float,
                           meta: TrajectoryMeta, target_fps: float | None = None) -> Trajectory:
    """Build a validated Trajectory from world-frame keypoints (T, 21, 3) or (T, 25, 3) [m].

    wrist_pos (T, 3), wrist_rot (T, 3, 3) R_wrist_to_world, object_pos (T, 3), object_rot (T, 3, 3), fps [Hz].
    Keypoints are moved into the wrist frame, h = R^T (x - p). ``target_fps`` resamples (lerp + slerp).
    """
    x = np.asarray(keypoints_world, dtype=np.float64)
    wp = np.asarray(wrist_pos, np.float64)
    wR = np.asarray(wrist_rot, np.float64)
    if x.ndim != 3 or x.shape[1:] not in ((21, 3), (25, 3)):
        raise ValueError(f"keypoints_world: expected shape (T, 21, 3) or (T, 25, 3), got {x.shape}")
    if wp.shape != (x.shape[0], 3) or wR.shape != (x.shape[0], 3, 3):
        raise ValueError(f"wrist_pos/wrist_rot: expected shapes ({x.shape[0]}, 3) and ({x.shape[0]}, 3, 3), "
                         f"got {wp.shape} and {wR.shape}")
    h = np.einsum("tji,tkj->tki", wR, x - wp[:, None, :])  # R^T (x - p)
    if x.shape[1] == 21:
        out = np.empty((x.shape[0], 25, 3))
        have = MANO21_TO_DSR25 >= 0
        out[:, have] = h[:, MANO21_TO_DSR25[have]]
        size = np.linalg.norm(h[:, 9], axis=-1, keepdims=True) / np.linalg.norm(DEFAULT_HAND.root[2])
        out[:, ~have] = size[:, None, :] * DEFAULT_HAND.base[None]
        h = out
    meta.fps = float(fps)
    traj = Trajectory(wp.copy(), wR.copy(), np.array(object_pos, np.float64), np.array(object_rot, np.float64), h, meta)
    validate_trajectory(traj, "import")
    if target_fps is not None and target_fps != fps:
        traj = resample_trajectory(traj, fps=target_fps)
    return traj
