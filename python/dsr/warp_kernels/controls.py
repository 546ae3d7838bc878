"""The fused ``controls`` stage of the task-space residual step: ONE kernel launch, one thread per world, for
what ``dsr.sim.device_env.TorchKernels`` does in ``actions`` + ``controls`` (dsr.torch_kernels' residual
integrator, quintic interpolator, arm DLS IK per substep warm-started from the previous one, analytic hand IK):

1. the action u (18) cleaned (non-finite -> 0, clip [-1, 1]), the residual EMA / integration / bounds;
2. the refined targets around the reference frame t + 1: wrist position (world) + d[0:3], wrist rotation
   exp(d[3:6]) R_ref (world composition) or R_ref exp(d[3:6]), fingertips (wrist frame) + d[6:18];
3. the quintic from the interpolator's state to the targets, sampled at the S substeps, and the state advanced;
4. per substep k: the arm IK of the wrist sample (world frame; warm start: the previous substep's solution, the
   first from ``arm_warm``) and the hand IK of the fingertip samples (wrist frame), written into the actuator
   columns of ctrl[:, k]; ``arm_warm`` <- the last substep's arm joints.

Arrays (N rows; ``real`` = the kernels' precision): u (N, 18); ref_wrist_pos (N,) vec3 [m, world], ref_wrist_quat
(N,) vec4 (w, x, y, z), ref_tips (N, 12) [m, wrist frame] (views of the reference frame, any row stride); the
residual state u_filtered, delta (N, 18) and nonfinite (N,) bool; the interpolator's state positions (N, 15)
(wrist 3 + tips 12), quat (N,) vec4, v0 (N, 15), w0 (N,) vec3; arm_warm (N, 7) [rad] in/out; ctrl (N, S, nu) out;
arm_cols (7,), hand_cols (16,) int32 actuator columns.
"""
import functools

from dsr.warp_kernels import arm as arm_mod
from dsr.warp_kernels import hand as hand_mod
from dsr.warp_kernels import quintic as quintic_mod
from dsr.warp_kernels import residual as residual_mod
from dsr.warp_kernels._common import reals, require_warp

__all__ = ["controls_kernel"]


@functools.cache
def controls_kernel(real):
    """The fused controls kernel in precision ``real`` (see the module docstring for its arrays)."""
    wp = require_warp()
    T = reals(real)
    vec3, vec4, vec7, vec15 = T.vec3, T.vec4, T.vec7, T.vec15
    arm = arm_mod.funcs(real)
    hand = hand_mod.funcs(real)
    qn = quintic_mod.funcs(real)
    res = residual_mod.funcs(real)

    @wp.kernel(module="unique")
    def controls_rows(u: wp.array2d(dtype=real), ref_wrist_pos: wp.array(dtype=vec3),
                      ref_wrist_quat: wp.array(dtype=vec4), ref_tips: wp.array2d(dtype=real),
                      u_filtered: wp.array2d(dtype=real), delta: wp.array2d(dtype=real),
                      nonfinite: wp.array(dtype=wp.bool), positions: wp.array2d(dtype=real),
                      quat: wp.array(dtype=vec4), v0: wp.array2d(dtype=real), w0: wp.array(dtype=vec3),
                      arm_warm: wp.array2d(dtype=real), ctrl: wp.array3d(dtype=real),
                      arm_cols: wp.array(dtype=wp.int32), hand_cols: wp.array(dtype=wp.int32),
                      rp: res.ResidualConstants, qc: qn.QuinticConstants, ac: arm.ArmConstants,
                      hc: hand.HandConstants):
        i = wp.tid()
        # 1. residual state
        for j in range(18):
            uf, d = res.step_component(rp, j, u[i, j], u_filtered[i, j], delta[i, j])
            u_filtered[i, j] = uf
            delta[i, j] = d
        nonfinite[i] = False  # the cleaned action is finite
        # 2. refined targets: p1 = [wrist (world), tips (wrist frame)], q1 (world)
        p_ref = ref_wrist_pos[i]
        p1 = vec15()
        for j in range(3):
            p1[j] = p_ref[j] + delta[i, j]
        for j in range(12):
            p1[3 + j] = ref_tips[i, j] + delta[i, 6 + j]
        q1 = res.apply_rotation(rp, ref_wrist_quat[i], vec3(delta[i, 3], delta[i, 4], delta[i, 5]))
        # 3. quintic segment from the interpolator's state, then the state advanced to the targets
        duration = qc.duration
        p0 = vec15()
        e = vec15()
        vT = vec15()
        for j in range(15):
            p0[j] = positions[i, j]
            e[j] = p1[j] - p0[j]
            vT[j] = v0[i, j] * duration
            positions[i, j] = p1[j]
            v0[i, j] = e[j] / duration
        q0, q1n, phi_end = qn.rotation_end(quat[i], q1)
        w_start = w0[i]
        quat[i] = q1n
        w0[i] = phi_end / duration
        # 4. per substep: arm IK (warm-started), hand IK -> the actuator columns
        q = vec7()
        for j in range(7):
            q[j] = arm_warm[i, j]
        for k in range(qc.substeps):
            b = qc.b[k]
            smb = qc.s_minus_b[k]
            pk = p0 + e * b + vT * smb
            qk = qn.rotation_sample(qc, k, q0, phi_end, w_start)
            q = arm.ik(ac, vec3(pk[0], pk[1], pk[2]), qk, q)
            for j in range(7):
                ctrl[i, k, arm_cols[j]] = q[j]
            a0, a1, a2, a3 = hand.thumb_ik(hc, hand.to_base(hc, 0, vec3(pk[3], pk[4], pk[5])))
            ctrl[i, k, hand_cols[0]] = a0[0]
            ctrl[i, k, hand_cols[1]] = a1[0]
            ctrl[i, k, hand_cols[2]] = a2[0]
            ctrl[i, k, hand_cols[3]] = a3[0]
            for f in range(1, 4):
                tip = vec3(pk[3 + 3 * f], pk[4 + 3 * f], pk[5 + 3 * f])
                b0, b1, b2 = hand.finger_ik(hc, f, hand.to_base(hc, f, tip))
                ctrl[i, k, hand_cols[4 * f + 0]] = b0[0]
                ctrl[i, k, hand_cols[4 * f + 1]] = b1[0]
                ctrl[i, k, hand_cols[4 * f + 2]] = b2[0]
                ctrl[i, k, hand_cols[4 * f + 3]] = b2[0]
        for j in range(7):
            arm_warm[i, j] = q[j]

    return controls_rows
