"""The proprioception and reference observation blocks (Table 8), as one pure function shared by the training
environment (dsr.sim.env.DexEnv) and the deployment runtime (dsr.deploy.runtime.PolicyRuntime), so that a policy
sees the same numbers in simulation and on the robot.

Blocks (float64, (N, .)); frames: world z up, wrist = the hand root frame of docs/conventions.md:
- p_arm (23): arm q (7), wrist position (3, world), wrist rot6d (6), previous arm joint target (7);
- p_hand (44): hand q (16), fingertips in the world (12: thumb, index, middle, ring), previous hand joint target (16);
- tau_hat (46): reference wrist pose (3 + 6), reference object pose (3 + 6), reference fingertips in the world
  (12), wrist tracking error (position 3, angle 1), fingertip tracking error (12); errors are reference - actual.
"""
from __future__ import annotations

import numpy as np

from dsr import kernels

__all__ = ["proprioception_blocks", "PROPRIO_DIMS"]

PROPRIO_DIMS = {"p_arm": 23, "p_hand": 44, "tau_hat": 46}

_FRAME_KEYS = ("wrist_pos", "wrist_rot6d", "wrist_quat", "object_pos", "object_rot6d", "tips_world")


def _rows(x):
    return np.ascontiguousarray(x, dtype=np.float64)


def proprioception_blocks(arm, hand, q_arm, q_hand, joint_target, ref_frame: dict) -> dict:
    """p_arm, p_hand, tau_hat of N robots, and the kinematic quantities they are made of.

    Args:
        arm: a dsr.kernels.ArmKinematics whose tool frame is the wrist (``ArmKinematics.wrist``), base in the world.
        hand: a dsr.kernels.HandKinematics.
        q_arm (N, 7), q_hand (N, 16): measured joint positions [rad].
        joint_target (N, 23): the previous joint targets (arm 7, hand 16) [rad].
        ref_frame: the reference frame of this observation, (N, .) arrays ``wrist_pos`` (3), ``wrist_quat`` (4
            wxyz), ``wrist_rot6d`` (6), ``object_pos`` (3), ``object_rot6d`` (6), ``tips_world`` (12) (the keys of
            dsr.sim.reference.ReferenceBank.frame).
    Returns:
        dict with ``p_arm`` (N, 23), ``p_hand`` (N, 44), ``tau_hat`` (N, 46), and ``wrist_pos`` (N, 3),
        ``wrist_quat`` (N, 4), ``R_wrist_to_world`` (N, 3, 3), ``tips_world`` (N, 12).
    """
    missing = [k for k in _FRAME_KEYS if k not in ref_frame]
    if missing:
        raise ValueError(f"ref_frame: missing {missing}")
    q_arm, q_hand = _rows(q_arm), _rows(q_hand)
    n = q_arm.shape[0]
    fr = ref_frame
    wrist_pos, wrist_quat = arm.fk(q_arm)
    R_w = kernels.quat_to_matrix(wrist_quat)
    tips_world = (np.einsum("nij,nkj->nki", R_w, hand.fk(q_hand)) + wrist_pos[:, None]).reshape(n, 12)
    wrist_rot6d = kernels.matrix_to_rot6d(R_w)
    ang = kernels.geodesic_angle(R_w, kernels.quat_to_matrix(_rows(fr["wrist_quat"])))
    p_arm = np.concatenate([q_arm, wrist_pos, wrist_rot6d, joint_target[:, :7]], axis=1)
    p_hand = np.concatenate([q_hand, tips_world, joint_target[:, 7:]], axis=1)
    tau = np.concatenate([fr["wrist_pos"], fr["wrist_rot6d"], fr["object_pos"], fr["object_rot6d"],
                          fr["tips_world"], fr["wrist_pos"] - wrist_pos, ang[:, None],
                          fr["tips_world"] - tips_world], axis=1)
    return {"p_arm": p_arm, "p_hand": p_hand, "tau_hat": tau, "wrist_pos": wrist_pos, "wrist_quat": wrist_quat,
            "R_wrist_to_world": R_w, "tips_world": tips_world}
