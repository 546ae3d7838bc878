"""The teacher reward (paper App. C.1, Table 5 defaults) of one row as ONE kernel launch, the mirror of
``dsr.torch_kernels.reward`` / ``cpp/src/reward.cpp`` (formulas, latch rule and open choices in docs/reward.md):

    r = w_obj r_obj + w_hand r_hand + w_wrist r_wrist + w_contact r_contact + w_penalty (p_col + p_reg)

with the device kernel set's rule for diverged rows (``bad``): reward and terms 0, the latch kept.

Arrays (N rows, world frame, any row stride): object_pos (N,) vec3 [m], object_quat (N,) vec4 (w, x, y, z; need
not be unit), ref_object_pos, ref_object_quat; fingertips, ref_fingertips (N, 4) vec3 (thumb, index, middle,
ring); wrist_pos, wrist_quat, ref_wrist_pos, ref_wrist_quat; palm (N,) vec3; object_center (N,) vec3,
object_radius (N,) [m]; contact (N, 11) (> 0.5: active); hand_forces (N, Kh) vec3, arm_forces (N, Ka) vec3 [N];
joint_vel (N, J) [rad/s]; bad (N,) bool; latch (N,) uint8 in/out; total (N,) out; terms (N, 6) out (TERM_NAMES
order, unweighted).
"""
import functools

from dsr.warp_kernels._common import reals, require_warp
from dsr.warp_kernels.rotation import funcs as rotation_funcs

__all__ = ["reward_kernel", "reward_constants", "CONTACT_THRESHOLD"]

CONTACT_THRESHOLD = 0.5


@functools.cache
def _constants_type(real):
    wp = require_warp()

    @wp.struct
    class RewardConstants:
        """The RewardParams fields (weights w_*, scales a_* [1/m, 1/rad, s/rad], delta [m])."""

        w_obj: real
        w_hand: real
        w_wrist: real
        w_contact: real
        w_penalty: real
        a_p_obj: real
        a_r_obj: real
        a_p_hand: real
        a_p_wrist: real
        a_r_wrist: real
        a_v: real
        delta: real

    return RewardConstants


def reward_constants(real, params):
    """A ``RewardConstants`` of precision ``real`` from a ``dsr.kernels.RewardParams``."""
    c = _constants_type(real)()
    for name in ("w_obj", "w_hand", "w_wrist", "w_contact", "w_penalty", "a_p_obj", "a_r_obj", "a_p_hand",
                 "a_p_wrist", "a_r_wrist", "a_v", "delta"):
        setattr(c, name, real(float(getattr(params, name))))
    return c


@functools.cache
def reward_kernel(real):
    """The reward kernel in precision ``real`` (see the module docstring for its arrays)."""
    wp = require_warp()
    T = reals(real)
    vec3, vec4 = T.vec3, T.vec4
    rot = rotation_funcs(real)
    RewardConstants = _constants_type(real)

    @wp.kernel(module="unique")
    def reward_rows(object_pos: wp.array(dtype=vec3), object_quat: wp.array(dtype=vec4),
                    ref_object_pos: wp.array(dtype=vec3), ref_object_quat: wp.array(dtype=vec4),
                    fingertips: wp.array2d(dtype=vec3), ref_fingertips: wp.array2d(dtype=vec3),
                    wrist_pos: wp.array(dtype=vec3), wrist_quat: wp.array(dtype=vec4),
                    ref_wrist_pos: wp.array(dtype=vec3), ref_wrist_quat: wp.array(dtype=vec4),
                    palm: wp.array(dtype=vec3), object_center: wp.array(dtype=vec3),
                    object_radius: wp.array(dtype=real), contact: wp.array2d(dtype=real),
                    hand_forces: wp.array2d(dtype=vec3), arm_forces: wp.array2d(dtype=vec3),
                    joint_vel: wp.array2d(dtype=real), bad: wp.array(dtype=wp.bool),
                    latch: wp.array(dtype=wp.uint8), total: wp.array(dtype=real), terms: wp.array2d(dtype=real),
                    p: RewardConstants):
        i = wp.tid()
        if bad[i]:
            total[i] = real(0.0)
            for j in range(6):
                terms[i, j] = real(0.0)
            return
        # the latch first: the step at which the palm first gets close already earns the object term
        latched = latch[i] != wp.uint8(0) or wp.length(palm[i] - object_center[i]) <= object_radius[i] + p.delta
        if latched:
            latch[i] = wp.uint8(1)
        r_obj = real(0.0)
        if latched:
            d_pos = wp.length(object_pos[i] - ref_object_pos[i])
            d_rot = rot.geodesic_angle(rot.quat_to_matrix(object_quat[i]), rot.quat_to_matrix(ref_object_quat[i]))
            r_obj = wp.exp(-p.a_p_obj * d_pos) + wp.exp(-p.a_r_obj * d_rot)
        tip_err = real(0.0)
        for f in range(4):
            tip_err += wp.length(fingertips[i, f] - ref_fingertips[i, f])
        r_hand = wp.exp(-p.a_p_hand * (tip_err / real(4.0)))
        d_wrist = rot.geodesic_angle(rot.quat_to_matrix(wrist_quat[i]), rot.quat_to_matrix(ref_wrist_quat[i]))
        r_wrist = wp.exp(-p.a_p_wrist * wp.length(wrist_pos[i] - ref_wrist_pos[i])) + wp.exp(-p.a_r_wrist * d_wrist)
        r_contact = real(0.0)
        for k in range(contact.shape[1]):
            if contact[i, k] > real(CONTACT_THRESHOLD):
                r_contact += real(1.0)
        f_hand = real(0.0)
        for k in range(hand_forces.shape[1]):
            f_hand += wp.length(hand_forces[i, k])
        f_arm = real(0.0)
        for k in range(arm_forces.shape[1]):
            f_arm += wp.length(arm_forces[i, k])
        p_col = -f_hand - f_arm
        v2 = real(0.0)
        for k in range(joint_vel.shape[1]):
            v2 += joint_vel[i, k] * joint_vel[i, k]
        p_reg = -p.a_v * wp.sqrt(v2)
        terms[i, 0] = r_obj
        terms[i, 1] = r_hand
        terms[i, 2] = r_wrist
        terms[i, 3] = r_contact
        terms[i, 4] = p_col
        terms[i, 5] = p_reg
        total[i] = (p.w_obj * r_obj + p.w_hand * r_hand + p.w_wrist * r_wrist + p.w_contact * r_contact
                    + p.w_penalty * (p_col + p_reg))

    return reward_rows
