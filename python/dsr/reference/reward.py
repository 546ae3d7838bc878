"""NumPy reference of the teacher reward kernel (``cpp/src/reward.cpp``), for parity tests and benchmarks.
Batched and vectorized; same formulas, contact threshold, mean fingertip distance and latch rule (docs/reward.md).
"""
from __future__ import annotations

import numpy as np

from dsr.reference.rotation import geodesic_angle, quat_to_matrix

__all__ = ["CONTACT_THRESHOLD", "NUM_FINGERTIPS", "teacher_reward"]

CONTACT_THRESHOLD = 0.5
NUM_FINGERTIPS = 4


def _rotation_distance(q_wxyz: np.ndarray, ref_q_wxyz: np.ndarray) -> np.ndarray:
    return geodesic_angle(quat_to_matrix(q_wxyz), quat_to_matrix(ref_q_wxyz))


def teacher_reward(
    params,
    *,
    object_pos,
    object_quat_wxyz,
    ref_object_pos,
    ref_object_quat_wxyz,
    fingertip_pos,
    ref_fingertip_pos,
    wrist_pos,
    wrist_quat_wxyz,
    ref_wrist_pos,
    ref_wrist_quat_wxyz,
    palm_pos,
    object_center,
    object_radius,
    contact,
    hand_contact_forces,
    arm_contact_forces,
    joint_vel,
    latch,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Same arguments and units as ``dsr.kernels.TeacherReward.compute`` (world frame, (N, ...) arrays).

    ``params`` is any object with the RewardParams attributes. ``latch`` (N,) is read, not modified.

    Returns:
        total (N,), terms (N, 6) = [r_obj, r_hand, r_wrist, r_contact, p_col, p_reg], new latch (N,) uint8.
    """
    p = params
    palm_to_center = np.linalg.norm(np.asarray(palm_pos) - object_center, axis=-1)
    latched = (np.asarray(latch) != 0) | (palm_to_center <= np.asarray(object_radius) + p.delta)

    d_obj_pos = np.linalg.norm(np.asarray(object_pos) - ref_object_pos, axis=-1)
    d_obj_rot = _rotation_distance(np.asarray(object_quat_wxyz, float), np.asarray(ref_object_quat_wxyz, float))
    r_obj = np.where(latched, np.exp(-p.a_p_obj * d_obj_pos) + np.exp(-p.a_r_obj * d_obj_rot), 0.0)

    mean_tip_distance = np.linalg.norm(np.asarray(fingertip_pos) - ref_fingertip_pos, axis=-1).mean(axis=-1)
    r_hand = np.exp(-p.a_p_hand * mean_tip_distance)

    d_wrist_pos = np.linalg.norm(np.asarray(wrist_pos) - ref_wrist_pos, axis=-1)
    d_wrist_rot = _rotation_distance(np.asarray(wrist_quat_wxyz, float), np.asarray(ref_wrist_quat_wxyz, float))
    r_wrist = np.exp(-p.a_p_wrist * d_wrist_pos) + np.exp(-p.a_r_wrist * d_wrist_rot)

    r_contact = np.sum(np.asarray(contact) > CONTACT_THRESHOLD, axis=-1).astype(np.float64)

    p_col = -(np.linalg.norm(hand_contact_forces, axis=-1).sum(axis=-1)
              + np.linalg.norm(arm_contact_forces, axis=-1).sum(axis=-1))
    p_reg = -p.a_v * np.linalg.norm(joint_vel, axis=-1)

    terms = np.stack([r_obj, r_hand, r_wrist, r_contact, p_col, p_reg], axis=-1)
    total = (p.w_obj * r_obj + p.w_hand * r_hand + p.w_wrist * r_wrist + p.w_contact * r_contact
             + p.w_penalty * (p_col + p_reg))
    return total, terms, latched.astype(np.uint8)
