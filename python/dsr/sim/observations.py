"""The observation blocks (Table 8), defined once: the layout of every block, filled from a state dict by the
environment (dsr.sim.env.DexEnv, on NumPy arrays or on torch tensors alike) and, for the proprioception and
reference blocks, by the deployment runtime (dsr.deploy.runtime.PolicyRuntime), so that a policy sees the same
numbers in simulation and on the robot.

Blocks ((N, .) in the environment's floating dtype, float64 on the host); frames: world z up, wrist = the hand
root frame of docs/conventions.md:
- p_arm (23): arm q (7), wrist position (3, world), wrist rot6d (6), previous arm joint target (7);
- p_hand (44): hand q (16), fingertips in the world (12: thumb, index, middle, ring), previous hand joint target (16);
- b (11): zone in contact, 0/1 (distal 4, medial 4, proximal 3); f (33): the zones' normalized net forces (world);
- tau_hat (46): reference wrist pose (3 + 6), reference object pose (3 + 6), reference fingertips in the world
  (12), wrist tracking error (position 3, angle 1), fingertip tracking error (12); errors are reference - actual;
- e (8): object intrinsics (dsr.sim.randomization.INTRINSIC_NAMES);
- priv (57): object pose (3 + 4 wxyz), object velocity (linear 3 world + angular 3 object frame), object position
  error to the reference (3), joint velocities (23), palm position (3, world), reward latch (1), episode progress
  t / T (1), robot/desk/gravity randomization parameters (13).
"""
from __future__ import annotations

import numpy as np


__all__ = ["proprioception_blocks", "assemble_blocks", "observation_blocks", "PROPRIO_DIMS", "OBS_DIMS"]

PROPRIO_DIMS = {"p_arm": 23, "p_hand": 44, "tau_hat": 46}
OBS_DIMS = {"p_arm": 23, "p_hand": 44, "b": 11, "f": 33, "tau_hat": 46, "e": 8, "priv": 57}

_FRAME_KEYS = ("wrist_pos", "wrist_rot6d", "wrist_quat", "object_pos", "object_rot6d", "tips_world")


def _rows(x):
    return np.ascontiguousarray(x, dtype=np.float64)


def _np_cat(arrays):
    return np.concatenate(arrays, axis=1)


def proprioception_blocks(kin, q_arm, q_hand, joint_target, ref_frame: dict) -> dict:
    """p_arm, p_hand, tau_hat of N robots, and the kinematic quantities they are made of.

    Args:
        kin: a dsr.kernels.BatchedKinematics on the wrist-frame arm (``ArmKinematics.wrist``, base in the world)
            and the hand: the same fused C++ kinematics as DexEnv's host kernels, so the numbers are bit-identical.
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
    out = assemble_blocks(pro.q_arm, pro.q_hand, pro.wrist_pos, pro.wrist_rot6d, tips_world,
                          np.asarray(pro.wrist_angle_error), joint_target, ref_frame)
    out.update(wrist_pos=pro.wrist_pos, wrist_quat=pro.wrist_quat, R_wrist_to_world=pro.R_wrist_to_world,
               tips_world=tips_world)
    return out


_ARM_COLS, _HAND_COLS = np.arange(7), np.arange(7, 23)


def assemble_blocks(q_arm, q_hand, wrist_pos, wrist_rot6d, tips_world, wrist_angle_err, joint_target,
                    ref_frame: dict, cat=_np_cat) -> dict:
    """The Table 8 layout of p_arm (N, 23), p_hand (N, 44), tau_hat (N, 46) from the robot's kinematic state
    (q_arm (N, 7), q_hand (N, 16) rad, wrist_pos (N, 3) world, wrist_rot6d (N, 6), tips_world (N, 12) world,
    wrist_angle_err (N,) rad to the reference wrist), joint_target (N, 23) and the reference frame's (N, .)
    arrays. ``cat`` joins arrays along axis 1 (default NumPy; the environment passes its array namespace's, so
    the same code lays out torch tensors)."""
    fr = ref_frame
    p_arm = cat([q_arm, wrist_pos, wrist_rot6d, joint_target[:, :7]])
    p_hand = cat([q_hand, tips_world, joint_target[:, 7:]])
    tau = cat([fr["wrist_pos"], fr["wrist_rot6d"], fr["object_pos"], fr["object_rot6d"], fr["tips_world"],
               fr["wrist_pos"] - wrist_pos, wrist_angle_err[:, None], fr["tips_world"] - tips_world])
    return {"p_arm": p_arm, "p_hand": p_hand, "tau_hat": tau}


def observation_blocks(ops, state: dict, ref_frame: dict, joint_target, latch, progress, intrinsics,
                       robot_params) -> dict:
    """Every Table 8 block (``OBS_DIMS``) of N instances from the environment's state dict.

    Args:
        ops: the array namespace of the arrays (dsr.sim.kernel_set.NumpyOps or the torch one): ``cat``,
            ``to_float``.
        state: (N, .) arrays ``q_arm`` (7), ``q_hand`` (16), ``wrist_pos`` (3), ``wrist_rot6d`` (6), ``tips_world``
            (12), ``wrist_angle_err`` (N,), ``obj_pos`` (3), ``obj_quat`` (4 wxyz), ``obj_vel`` (6), ``joint_vel``
            (23), ``palm`` (3), ``b`` (11), ``f`` (33); world frame except the object's angular velocity (object
            frame, MuJoCo's free joint).
        ref_frame: the reference frame of the observation (dsr.sim.reference.ReferenceBank.frame's keys).
        joint_target (N, 23): the joint targets sent last (arm 7, hand 16) [rad].
        latch (N,): the reward's contact-activation latch (any integer or bool dtype).
        progress (N,): t / T of each episode.
        intrinsics (N, 8), robot_params (N, 13): the randomizer's values (the ``e`` block is ``intrinsics``).
    Returns:
        dict block name -> (N, dim) array.
    """
    st, fr = state, ref_frame
    out = assemble_blocks(st["q_arm"], st["q_hand"], st["wrist_pos"], st["wrist_rot6d"], st["tips_world"],
                          st["wrist_angle_err"], joint_target, fr, cat=ops.cat)
    priv = ops.cat([st["obj_pos"], st["obj_quat"], st["obj_vel"], fr["object_pos"] - st["obj_pos"], st["joint_vel"],
                    st["palm"], ops.to_float(latch[:, None]), progress[:, None], robot_params])
    return {"p_arm": out["p_arm"], "p_hand": out["p_hand"], "b": st["b"], "f": st["f"], "tau_hat": out["tau_hat"],
            "e": intrinsics, "priv": priv}
