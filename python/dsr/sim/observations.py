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


__all__ = ["proprioception_blocks", "assemble_blocks", "PROPRIO_DIMS"]

PROPRIO_DIMS = {"p_arm": 23, "p_hand": 44, "tau_hat": 46}

_FRAME_KEYS = ("wrist_pos", "wrist_rot6d", "wrist_quat", "object_pos", "object_rot6d", "tips_world")


def _rows(x):
    return np.ascontiguousarray(x, dtype=np.float64)


def proprioception_blocks(kin, q_arm, q_hand, joint_target, ref_frame: dict) -> dict:
    """p_arm, p_hand, tau_hat of N robots, and the kinematic quantities they are made of.

    Args:
        kin: a dsr.kernels.BatchedKinematics on the wrist-frame arm (``ArmKinematics.wrist``, base in the world)
            and the hand: the same fused C++ kinematics as DexEnv's, so the numbers are bit-identical.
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
    q = np.concatenate([_rows(q_arm), _rows(q_hand)], axis=1)
    n = q.shape[0]
    pro = kin.proprioception(q, _ARM_COLS, _HAND_COLS, np.zeros(3), _rows(ref_frame["wrist_quat"]))
    tips_world = pro.tips_world.reshape(n, 12)
    out = assemble_blocks(pro.q_arm, pro.q_hand, pro.wrist_pos, pro.wrist_rot6d, tips_world, pro.wrist_angle_error,
                          joint_target, ref_frame)
    out.update(wrist_pos=pro.wrist_pos, wrist_quat=pro.wrist_quat, R_wrist_to_world=pro.R_wrist_to_world,
               tips_world=tips_world)
    return out


_ARM_COLS, _HAND_COLS = np.arange(7), np.arange(7, 23)


def assemble_blocks(q_arm, q_hand, wrist_pos, wrist_rot6d, tips_world, wrist_angle_err, joint_target,
                    ref_frame: dict) -> dict:
    """The Table 8 layout of p_arm (N, 23), p_hand (N, 44), tau_hat (N, 46) from the robot's kinematic state
    (wrist_pos (N, 3), wrist_rot6d (N, 6), tips_world (N, 12) world, wrist_angle_err (N,) rad to the reference
    wrist) -- the one definition of the layout, for the environment's fused C++ path and for
    proprioception_blocks."""
    fr = ref_frame
    p_arm = np.concatenate([q_arm, wrist_pos, wrist_rot6d, joint_target[:, :7]], axis=1)
    p_hand = np.concatenate([q_hand, tips_world, joint_target[:, 7:]], axis=1)
    tau = np.concatenate([fr["wrist_pos"], fr["wrist_rot6d"], fr["object_pos"], fr["object_rot6d"],
                          fr["tips_world"], fr["wrist_pos"] - wrist_pos, np.asarray(wrist_angle_err)[:, None],
                          fr["tips_world"] - tips_world], axis=1)
    return {"p_arm": p_arm, "p_hand": p_hand, "tau_hat": tau}
