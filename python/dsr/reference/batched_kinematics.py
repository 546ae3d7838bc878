"""NumPy reference of the task-space control kernel (``cpp/src/batched_kinematics.cpp``,
``BatchedKinematics::task_space_controls``): per substep the arm DLS IK of the wrist target, warm-started from the
previous substep, and the hand's closed-form IK of the fingertip targets, scattered into the control array.

Vectorized over the N instances; the only loop runs over the S substeps (the warm-start chain). The batched FK/IK
of the multi-threaded class are the single-threaded kernels split by rows, so their references are
``dsr.reference.arm`` and ``dsr.reference.hand``.

Layouts: positions (N, S, 15) = wrist target position in the world [m], then the fingertips thumb, index, middle,
ring in the wrist frame [m]; quats (N, S, 4) wxyz wrist target orientation in the world; ctrl (N, S, nu).
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np

from dsr.reference import arm as arm_ref
from dsr.reference.hand import HandReference

__all__ = ["TaskSpaceControls", "task_space_controls"]


class TaskSpaceControls(NamedTuple):
    """ctrl (N, S, nu) with the joint targets scattered in; q_last (N, 7) the last substep's arm joints [rad];
    max_pos_err (N,) [m], max_rot_err (N,) [rad] the largest arm IK errors over the substeps."""

    ctrl: np.ndarray
    q_last: np.ndarray
    max_pos_err: np.ndarray
    max_rot_err: np.ndarray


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
