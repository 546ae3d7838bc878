"""The HOI trajectory (Sec. 3.1, App. B.1): wrist and object poses in the world, 25 hand keypoints in the wrist frame.

Frames: world is z up. The wrist frame is the robot hand's root frame (see ``dsr/robot/panda_allegro.json``):
origin at the wrist, +z from the wrist toward the middle finger's base, +x the palm normal (the palm faces +x),
+y toward the index finger / thumb side of a right hand.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = ["NUM_KEYPOINTS", "FINGERS", "KEYPOINT_LAYOUT", "FEATURE_DIM", "Trajectory", "TrajectoryMeta"]

#: Five fingers x five points each, base to tip: keypoint index = 5 * finger + point.
FINGERS = ("thumb", "index", "middle", "ring", "little")
NUM_KEYPOINTS = 25
#: Name of the 25-point layout above, stored in every file so that a file in another layout is rejected.
KEYPOINT_LAYOUT = "dsr25"
#: Feature vector: wrist pos 3, wrist rot6d 6, object pos 3, object rot6d 6, keypoints 75.
FEATURE_DIM = 93


@dataclass
class TrajectoryMeta:
    task_text: str
    object_name: str
    fps: float
    symmetry_axis: np.ndarray | None = None  # (3,) unit axis in the object frame, or None
    source: str = "unknown"
    synthetic: bool = False
    extra: dict = field(default_factory=dict)


@dataclass
class Trajectory:
    """One HOI trajectory of T frames.

    Attributes:
        wrist_pos: (T, 3) wrist position in the world [m].
        wrist_rot: (T, 3, 3) wrist orientation, R_wrist_to_world.
        object_pos: (T, 3) object position in the world [m].
        object_rot: (T, 3, 3) R_object_to_world.
        keypoints: (T, 25, 3) hand keypoints in the wrist frame [m].
        meta: metadata.
    """

    wrist_pos: np.ndarray
    wrist_rot: np.ndarray
    object_pos: np.ndarray
    object_rot: np.ndarray
    keypoints: np.ndarray
    meta: TrajectoryMeta

    @property
    def num_frames(self) -> int:
        return int(self.wrist_pos.shape[0])

    def keypoints_world(self) -> np.ndarray:
        """(T, 25, 3) keypoints in the world: x_tk = R(w_t) h_tk + p(w_t)."""
        return np.einsum("tij,tkj->tki", self.wrist_rot, self.keypoints) + self.wrist_pos[:, None, :]

    def slice(self, start: int, stop: int | None = None) -> "Trajectory":
        """Frames [start, stop) as a new trajectory (copies; same metadata)."""
        sl = np.s_[start:stop]
        return Trajectory(self.wrist_pos[sl].copy(), self.wrist_rot[sl].copy(), self.object_pos[sl].copy(),
                          self.object_rot[sl].copy(), self.keypoints[sl].copy(), self.meta)
