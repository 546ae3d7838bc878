"""NumPy reference of the task-space control kernel (``cpp/src/batched_kinematics.cpp``,
``BatchedKinematics::task_space_controls``): per substep the arm DLS IK of the wrist target, warm-started from the
previous substep, and the hand's closed-form IK of the fingertip targets, scattered into the control array.

Vectorized over the N instances; the only loop runs over the S substeps (the warm-start chain). The batched FK/IK
of the multi-threaded class are the single-threaded kernels split by rows, so their references are
``dsr.reference.arm`` and ``dsr.reference.hand``.

The result types (``Proprioception``, ``TaskSpaceControls``) are the C++ wrapper's
(``dsr.kernels.batched_kinematics``).

Layouts: positions (N, S, 15) = wrist target position in the world [m], then the fingertips thumb, index, middle,
ring in the wrist frame [m]; quats (N, S, 4) wxyz wrist target orientation in the world; ctrl (N, S, nu).
"""
from __future__ import annotations

import numpy as np

from dsr.kernels.batched_kinematics import Proprioception, TaskSpaceControls
from dsr.reference import arm as arm_ref
from dsr.reference.hand import HandReference
from dsr.reference.rotation import geodesic_angle, matrix_to_rot6d, quat_to_matrix

__all__ = ["Proprioception", "TaskSpaceControls", "proprioception", "task_space_controls"]


def task_space_controls(geometry: arm_ref.ArmGeometry, hand: HandReference, positions, quats, q_init,
                        settings: arm_ref.ArmIkSettings | None, solve_hand: bool, arm_cols, hand_cols,
                        ctrl) -> TaskSpaceControls:
    """Writes substep k's arm joints (IK from substep k - 1's, substep 0 from q_init (N, 7)) into a copy of
    ctrl (N, S, nu) at arm_cols (7,) and, with solve_hand, the hand IK's joints at hand_cols (16,)."""
    positions = np.asarray(positions, dtype=np.float64)
    quats = np.asarray(quats, dtype=np.float64)
    out = np.array(ctrl, dtype=np.float64, copy=True)
    n, S = positions.shape[:2]
    arm_cols, hand_cols = np.asarray(arm_cols), np.asarray(hand_cols)
    q = np.asarray(q_init, dtype=np.float64)
    worst_pos, worst_rot = np.zeros(n), np.zeros(n)
    for k in range(S):
        res = arm_ref.ik(geometry, positions[:, k, :3], quats[:, k], q, settings)
        q = res.q
        out[:, k, arm_cols] = q
        worst_pos, worst_rot = np.maximum(worst_pos, res.pos_err), np.maximum(worst_rot, res.rot_err)
    if solve_hand:
        q_hand, _ = hand.ik(positions[:, :, 3:].reshape(n * S, 4, 3))
        out[:, :, hand_cols] = q_hand.reshape(n, S, 16)
    return TaskSpaceControls(out, q, worst_pos, worst_rot)


def proprioception(geometry: arm_ref.ArmGeometry, hand: HandReference, qpos, arm_qpos, hand_qpos, palm_in_wrist,
                   ref_wrist_quat=None) -> Proprioception:
    """qpos (N, nq) with the arm / hand joints at arm_qpos (7,) / hand_qpos (16,) -> Proprioception: the wrist
    by the arm FK, its rotation the matrix of the FK's quaternion, fingertips (hand FK, wrist frame) and the
    palm point palm_in_wrist (3,) mapped to the world by p_world = R p_wrist + wrist_pos; the geodesic angle to
    ref_wrist_quat (N, 4) wxyz when given."""
    qpos = np.asarray(qpos, dtype=np.float64)
    q_arm, q_hand = qpos[:, np.asarray(arm_qpos)], qpos[:, np.asarray(hand_qpos)]
    wrist_pos, wrist_quat = arm_ref.fk(geometry, q_arm)
    R = quat_to_matrix(wrist_quat)
    tips = np.einsum("nij,nkj->nki", R, hand.fk(q_hand)) + wrist_pos[:, None]
    palm = wrist_pos + R @ np.asarray(palm_in_wrist, dtype=np.float64)
    angle = None if ref_wrist_quat is None else geodesic_angle(R, quat_to_matrix(np.asarray(ref_wrist_quat, dtype=np.float64)))
    return Proprioception(q_arm, q_hand, wrist_pos, wrist_quat, R, matrix_to_rot6d(R), tips, palm, angle)
