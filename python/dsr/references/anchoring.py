"""Object-centric re-anchoring of prior references: the object rests at its true pose until the hand arrives,
and the hand-object relation of the sample is kept from then on (``references.anchor`` of an RL config)."""
from __future__ import annotations

import numpy as np

__all__ = ["anchor_to_rest", "task_object_radius"]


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
    from dsr.data.hand import FINGERTIP_KEYPOINTS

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


def task_object_radius(task: str) -> float:
    """The task object's bounding-sphere radius about its frame origin [m] (the nominal scene's)."""
    from dsr.sim.scene import build_scene

    return float(build_scene(task)[1].object_bounding_radius)
