"""The environment's state and every observation block (Table 8, dsr.sim.observations) as ONE kernel launch, one
thread per world: the mirror of what dsr.sim.env.DexEnv._observe_state composes from the torch kernel set
(non-finite state -> finite, proprioception, the object pose and bounding sphere, the contact zones' bits and
normalized forces, the penalty forces, the joint velocities, the block layout).

Inputs (N rows): qpos (N, nq), qvel (N, nv), sensordata (N, ns) as read from the backend; the layout's columns
(int32): arm_qpos (7,), hand_qpos (16,), obj_qpos (7,) (position 3, quaternion w, x, y, z 4), arm_qvel (7,),
hand_qvel (16,), obj_qvel (6,) (linear world 3, angular object frame 3), zone_cols (11, 3), arm_force_cols
(Ka, 3), hand_force_cols (Kh, 3) (a contact sensor reads the force on the object: the force on the robot is its
negative); the reference frame's ref_wrist_pos (N,) vec3, ref_wrist_rot6d (N, 6), ref_wrist_quat (N,) vec4,
ref_object_pos (N,) vec3, ref_object_rot6d (N, 6), ref_tips_world (N, 12) (world frame, any row stride); the
step state joint_target (N, 23), latch (N,) uint8, t (N,) int64, the episode lengths ep_len (N,), object_scale
(N,), intrinsics (N, 8), robot_params (N, 13).

Outputs: the blocks p_arm (N, 23), p_hand (N, 44), b (N, 11), f (N, 33), tau_hat (N, 46), e (N, 8), priv (N, 57)
(layouts in dsr.sim.observations), and wrist_quat (N, 4 w, x, y, z world), obj_center (N, 3) [m, world],
obj_radius (N,) [m], hand_forces (N, Kh) vec3, arm_forces (N, Ka) vec3 [N, world], check (N,) (the sum of the
raw qpos and qvel: non-finite on a diverged row).
"""
import functools

from dsr.warp_kernels import arm as arm_mod
from dsr.warp_kernels import hand as hand_mod
from dsr.warp_kernels._common import reals, require_warp
from dsr.warp_kernels.rotation import funcs as rotation_funcs

__all__ = ["observe_kernel", "observe_constants"]


@functools.cache
def _constants_type(real):
    wp = require_warp()
    T = reals(real)

    @wp.struct
    class ObserveConstants:
        """The layout's columns (int32 arrays, see the module docstring) and constants: the bounding sphere's
        centre in the object frame center_offset [m] and its radius [m] at scale 1, palm_in_wrist [m], the
        contact threshold [N] and force scale [N], big (the dtype's largest finite value)."""

        arm_qpos: wp.array(dtype=wp.int32)
        hand_qpos: wp.array(dtype=wp.int32)
        obj_qpos: wp.array(dtype=wp.int32)
        arm_qvel: wp.array(dtype=wp.int32)
        hand_qvel: wp.array(dtype=wp.int32)
        obj_qvel: wp.array(dtype=wp.int32)
        zone_cols: wp.array2d(dtype=wp.int32)
        arm_force_cols: wp.array2d(dtype=wp.int32)
        hand_force_cols: wp.array2d(dtype=wp.int32)
        center_offset: T.vec3
        object_radius: real
        palm_in_wrist: T.vec3
        contact_threshold: real
        force_scale: real
        big: real

    return ObserveConstants


def observe_constants(real, layout, observation, device):
    """An ``ObserveConstants`` of precision ``real`` on the Warp ``device`` from a ``dsr.sim.layout.SceneLayout``
    and the ``ObservationConfig`` (contact_threshold, force_scale)."""
    import numpy as np

    wp = require_warp()
    T = reals(real)
    npr = np.float32 if real == wp.float32 else np.float64
    i32 = lambda x, n=1: wp.array(np.asarray(x, dtype=np.int32).reshape((-1, 3) if n == 2 else -1),  # noqa: E731
                                  dtype=wp.int32, device=device)
    lay = layout
    c = _constants_type(real)()
    c.arm_qpos, c.hand_qpos, c.obj_qpos = i32(lay.arm_qpos_adr), i32(lay.hand_qpos_adr), i32(lay.object_qpos_adr)
    c.arm_qvel, c.hand_qvel, c.obj_qvel = i32(lay.arm_qvel_adr), i32(lay.hand_qvel_adr), i32(lay.object_qvel_adr)
    c.zone_cols, c.arm_force_cols = i32(lay.zone_force_cols, 2), i32(lay.arm_force_cols, 2)
    c.hand_force_cols = i32(lay.hand_force_cols, 2)
    c.center_offset = T.vec3(*np.asarray(lay.object_center_offset, dtype=np.float64).tolist())
    c.object_radius = real(float(lay.object_radius))
    c.palm_in_wrist = T.vec3(*np.asarray(lay.palm_in_wrist, dtype=np.float64).tolist())
    c.contact_threshold, c.force_scale = real(observation.contact_threshold), real(observation.force_scale)
    c.big = real(float(np.finfo(npr).max))
    return c


@functools.cache
def observe_kernel(real):
    """The state + observation kernel in precision ``real`` (see the module docstring for its arrays)."""
    wp = require_warp()
    T = reals(real)
    vec3, vec4, vec7 = T.vec3, T.vec4, T.vec7
    arm = arm_mod.funcs(real)
    hand = hand_mod.funcs(real)
    rot = rotation_funcs(real)
    Consts = _constants_type(real)

    @wp.func
    def finite(x: real, big: real):
        """torch.nan_to_num: NaN -> 0, +-inf -> +-big."""
        if wp.isnan(x):
            return real(0.0)
        if wp.isinf(x):
            if x > real(0.0):
                return big
            return -big
        return x

    @wp.func
    def sensor_force(sens: wp.array2d(dtype=real), i: int, cols: wp.array2d(dtype=wp.int32), k: int, big: real):
        """The force on the robot (world) of sensor k: minus the finite sensor reading."""
        return -vec3(finite(sens[i, cols[k, 0]], big), finite(sens[i, cols[k, 1]], big),
                     finite(sens[i, cols[k, 2]], big))

    @wp.kernel(module="unique")
    def observe_rows(qpos: wp.array2d(dtype=real), qvel: wp.array2d(dtype=real), sens: wp.array2d(dtype=real),
                     ref_wrist_pos: wp.array(dtype=vec3), ref_wrist_rot6d: wp.array2d(dtype=real),
                     ref_wrist_quat: wp.array(dtype=vec4), ref_object_pos: wp.array(dtype=vec3),
                     ref_object_rot6d: wp.array2d(dtype=real), ref_tips_world: wp.array2d(dtype=real),
                     joint_target: wp.array2d(dtype=real), latch: wp.array(dtype=wp.uint8),
                     t: wp.array(dtype=wp.int64), ep_len: wp.array(dtype=real), object_scale: wp.array(dtype=real),
                     intrinsics: wp.array2d(dtype=real), robot_params: wp.array2d(dtype=real), c: Consts,
                     ac: arm.ArmConstants, hc: hand.HandConstants, p_arm: wp.array2d(dtype=real),
                     p_hand: wp.array2d(dtype=real), b: wp.array2d(dtype=real), f: wp.array2d(dtype=real),
                     tau: wp.array2d(dtype=real), e: wp.array2d(dtype=real), priv: wp.array2d(dtype=real),
                     wrist_quat: wp.array(dtype=vec4), obj_center: wp.array(dtype=vec3),
                     obj_radius: wp.array(dtype=real), hand_forces: wp.array2d(dtype=vec3),
                     arm_forces: wp.array2d(dtype=vec3), check: wp.array(dtype=real)):
        i = wp.tid()
        big = c.big
        # the divergence check on the raw state, then the finite state
        s = real(0.0)
        for j in range(qpos.shape[1]):
            s += qpos[i, j]
        s2 = real(0.0)
        for j in range(qvel.shape[1]):
            s2 += qvel[i, j]
        check[i] = s + s2
        # proprioception: arm FK (the wrist), the wrist matrix of its quaternion, hand FK, palm, wrist angle error
        q = vec7()
        for j in range(7):
            q[j] = finite(qpos[i, c.arm_qpos[j]], big)
            p_arm[i, j] = q[j]
        R_tool, w_pos = arm.fk_tool(ac, q)
        quat = rot.matrix_to_quat(R_tool)
        R = rot.quat_to_matrix(quat)
        wrist_quat[i] = quat
        for r in range(3):
            p_arm[i, 7 + r] = w_pos[r]
            p_arm[i, 10 + r] = R[r, 0]
            p_arm[i, 13 + r] = R[r, 1]
        for j in range(7):
            p_arm[i, 16 + j] = joint_target[i, j]
        for j in range(16):
            p_hand[i, j] = finite(qpos[i, c.hand_qpos[j]], big)
            p_hand[i, 28 + j] = joint_target[i, 7 + j]
        r_wrist = ref_wrist_pos[i]
        for fi in range(4):
            tip = R * hand.fk_tip(hc, fi, T.vec4(p_hand[i, 4 * fi], p_hand[i, 4 * fi + 1], p_hand[i, 4 * fi + 2],
                                                 p_hand[i, 4 * fi + 3])) + w_pos
            for r in range(3):
                p_hand[i, 16 + 3 * fi + r] = tip[r]
                tau[i, 34 + 3 * fi + r] = ref_tips_world[i, 3 * fi + r] - tip[r]
        palm = w_pos + R * c.palm_in_wrist
        # tau_hat: the reference (wrist pose, object pose, tips) and the wrist / tip tracking errors
        r_obj = ref_object_pos[i]
        for r in range(3):
            tau[i, r] = r_wrist[r]
            tau[i, 9 + r] = r_obj[r]
            tau[i, 30 + r] = r_wrist[r] - w_pos[r]
        for r in range(6):
            tau[i, 3 + r] = ref_wrist_rot6d[i, r]
            tau[i, 12 + r] = ref_object_rot6d[i, r]
        for r in range(12):
            tau[i, 18 + r] = ref_tips_world[i, r]
        tau[i, 33] = rot.geodesic_angle(R, rot.quat_to_matrix(ref_wrist_quat[i]))
        # the object: pose (unit quaternion, identity when degenerate), bounding sphere
        obj_pos = vec3(finite(qpos[i, c.obj_qpos[0]], big), finite(qpos[i, c.obj_qpos[1]], big),
                       finite(qpos[i, c.obj_qpos[2]], big))
        oq = vec4(finite(qpos[i, c.obj_qpos[3]], big), finite(qpos[i, c.obj_qpos[4]], big),
                  finite(qpos[i, c.obj_qpos[5]], big), finite(qpos[i, c.obj_qpos[6]], big))
        norm = wp.length(oq)
        if norm > real(1e-9):
            oq = oq / wp.max(norm, real(1e-12))
        else:
            oq = vec4(real(1.0), real(0.0), real(0.0), real(0.0))
        scale = object_scale[i]
        obj_center[i] = obj_pos + (rot.quat_to_matrix(oq) * c.center_offset) * scale
        obj_radius[i] = c.object_radius * scale
        # contact zones: bits and normalized net forces (world); the penalty forces
        for k in range(11):
            F = sensor_force(sens, i, c.zone_cols, k, big)
            mag = wp.length(F)
            b[i, k] = real(0.0)
            if mag > c.contact_threshold:
                b[i, k] = real(1.0)
            Fn = F / wp.max(mag, c.force_scale)
            for r in range(3):
                f[i, 3 * k + r] = Fn[r]
        for k in range(hand_forces.shape[1]):
            hand_forces[i, k] = sensor_force(sens, i, c.hand_force_cols, k, big)
        for k in range(arm_forces.shape[1]):
            arm_forces[i, k] = sensor_force(sens, i, c.arm_force_cols, k, big)
        # e, priv
        for k in range(8):
            e[i, k] = intrinsics[i, k]
        for r in range(3):
            priv[i, r] = obj_pos[r]
            priv[i, 13 + r] = r_obj[r] - obj_pos[r]
            priv[i, 39 + r] = palm[r]
        for r in range(4):
            priv[i, 3 + r] = oq[r]
        for r in range(6):
            priv[i, 7 + r] = finite(qvel[i, c.obj_qvel[r]], big)
        for j in range(7):
            priv[i, 16 + j] = finite(qvel[i, c.arm_qvel[j]], big)
        for j in range(16):
            priv[i, 23 + j] = finite(qvel[i, c.hand_qvel[j]], big)
        priv[i, 42] = real(latch[i])
        priv[i, 43] = real(t[i]) / ep_len[i]
        for k in range(13):
            priv[i, 44 + k] = robot_params[i, k]

    return observe_rows
