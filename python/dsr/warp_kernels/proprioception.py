"""Proprioception (the kinematic part of the observation) as ONE kernel launch, one thread per world, the
mirror of ``dsr.sim.device_env.TorchKernels.proprioception`` (and of the C++ ``BatchedKinematics
.proprioception``): arm FK of the wrist (the arm's tool frame), the wrist matrix of the FK's quaternion, hand FK,
the palm, the wrist's angle to the reference wrist.

Arrays (N rows): qpos (N, nq); arm_qpos (7,), hand_qpos (16,) int32 qpos columns; palm_in_wrist vec3 [m, wrist
frame]; ref_wrist_quat (N,) vec4 (w, x, y, z, any row stride). Outputs: q_arm (N, 7), q_hand (N, 16) [rad];
wrist_pos (N,) vec3 [m, world]; wrist_quat (N,) vec4 (w >= 0, world); wrist_rot6d (N, 6) ([R00, R10, R20, R01,
R11, R21] of the wrist-to-world matrix); tips_world (N, 4) vec3 [m, world]; palm (N,) vec3 [m, world];
wrist_angle_err (N,) [rad].
"""
import functools

from dsr.warp_kernels import arm as arm_mod
from dsr.warp_kernels import hand as hand_mod
from dsr.warp_kernels._common import reals, require_warp
from dsr.warp_kernels.rotation import funcs as rotation_funcs

__all__ = ["proprioception_kernel"]


@functools.cache
def proprioception_kernel(real):
    """The proprioception kernel in precision ``real`` (see the module docstring for its arrays)."""
    wp = require_warp()
    T = reals(real)
    vec3, vec4, vec7 = T.vec3, T.vec4, T.vec7
    arm = arm_mod.funcs(real)
    hand = hand_mod.funcs(real)
    rot = rotation_funcs(real)

    @wp.kernel(module="unique")
    def proprioception_rows(qpos: wp.array2d(dtype=real), arm_qpos: wp.array(dtype=wp.int32),
                            hand_qpos: wp.array(dtype=wp.int32), palm_in_wrist: vec3,
                            ref_wrist_quat: wp.array(dtype=vec4), ac: arm.ArmConstants, hc: hand.HandConstants,
                            q_arm: wp.array2d(dtype=real), q_hand: wp.array2d(dtype=real),
                            wrist_pos: wp.array(dtype=vec3), wrist_quat: wp.array(dtype=vec4),
                            wrist_rot6d: wp.array2d(dtype=real), tips_world: wp.array2d(dtype=vec3),
                            palm: wp.array(dtype=vec3), wrist_angle_err: wp.array(dtype=real)):
        i = wp.tid()
        q = vec7()
        for j in range(7):
            q[j] = qpos[i, arm_qpos[j]]
            q_arm[i, j] = q[j]
        for j in range(16):
            q_hand[i, j] = qpos[i, hand_qpos[j]]
        R_tool, p = arm.fk_tool(ac, q)
        quat = rot.matrix_to_quat(R_tool)
        R = rot.quat_to_matrix(quat)  # the wrist matrix of the FK's quaternion (as the C++ proprioception)
        wrist_pos[i] = p
        wrist_quat[i] = quat
        for r in range(3):
            wrist_rot6d[i, r] = R[r, 0]
            wrist_rot6d[i, 3 + r] = R[r, 1]
        for f in range(4):
            tip = hand.fk_tip(hc, f, T.vec4(q_hand[i, 4 * f], q_hand[i, 4 * f + 1], q_hand[i, 4 * f + 2],
                                            q_hand[i, 4 * f + 3]))
            tips_world[i, f] = R * tip + p
        palm[i] = p + R * palm_in_wrist
        wrist_angle_err[i] = rot.geodesic_angle(R, rot.quat_to_matrix(ref_wrist_quat[i]))

    return proprioception_rows
