"""The Warp kernel set of the environment: ``WarpKernels``, the device kernel set (dsr.sim.device_env.TorchKernels)
with its launch-bound stages replaced by fused Warp kernels (dsr.warp_kernels), one thread per world:

- ``controls`` (with ``actions``' cleaning): ONE launch for the residual integration, the quintic, the arm DLS
  IK of every substep (warm-started) and the hand IK, written into the (N, S, nu) controls
  (dsr.warp_kernels.controls);
- ``observe_state`` (the seam's optional fused state + observation blocks, in place of DexEnv's composition
  from ``proprioception`` and the ops): ONE launch for the finite state, the proprioception (arm FK, hand FK,
  rot6d, palm, wrist angle error), the object pose and bounding sphere, the contact bits and forces, the penalty
  forces and every Table 8 block (dsr.warp_kernels.observations); ``proprioception`` alone is one launch too;
- ``reward``: ONE launch (the Table 5 terms, the latch, diverged rows 0);
- ``quat_to_matrix``: ONE launch.

Everything else (the reference frame lookup, the history ring, terminations, the success events, the
orientation error, the info dict, the episode starts) is TorchKernels' and DexEnv's torch code. The torch tensors of the state
(residual, interpolator, ctrl, warm start, latch) are viewed by Warp arrays sharing their memory
(``wp.from_torch``, no copies); on CUDA the kernels are launched on torch's current stream.

The kernels run in the kernel set's dtype (float64 or float32), on the torch device's Warp device (the CPU
device included: Warp compiles the kernels with its bundled clang; they are cached in ``~/.cache/warp`` or
``$DSR_WARP_CACHE``).
"""
from __future__ import annotations

import numpy as np
import torch

from dsr.sim.device_env import TorchKernels
from dsr.sim.observations import OBS_DIMS

__all__ = ["WarpKernels"]


class WarpKernels(TorchKernels):
    """TorchKernels with fused Warp kernels for controls, the state and observations, reward and quat_to_matrix.

    Args: those of TorchKernels (``ik_early_exit`` has no effect: each thread's IK stops at its own convergence,
    without a host sync, with the iteration counts of the torch and C++ kernels).

    Raises:
        ImportError: warp-lang is not installed (``pip install '.[warp]'``).
        ValueError: a dtype other than float32 / float64, or TorchKernels' errors.
    """

    def __init__(self, env, device=None, dtype: torch.dtype = torch.float64, ik_early_exit: bool = True):
        from dsr.warp_kernels._common import as_warp, real_of, reals, require_warp, warp_device

        self.wp = wp = require_warp()
        real = real_of(dtype)
        super().__init__(env, device=device, dtype=dtype, ik_early_exit=ik_early_exit)
        from dsr.warp_kernels.arm import arm_constants
        from dsr.warp_kernels.controls import controls_kernel
        from dsr.warp_kernels.hand import hand_constants
        from dsr.warp_kernels.observations import observe_constants, observe_kernel
        from dsr.warp_kernels.proprioception import proprioception_kernel
        from dsr.warp_kernels.quintic import quintic_constants
        from dsr.warp_kernels.residual import residual_constants
        from dsr.warp_kernels.reward import reward_constants, reward_kernel
        from dsr.warp_kernels.rotation import quat_to_matrix_kernel

        self.real, self.types, self._as_warp = real, reals(real), as_warp
        self.wp_device = dev = warp_device(self.device)
        self._cuda = self.device.type == "cuda"
        lay = env.layout
        i32 = lambda x: wp.array(np.asarray(x, dtype=np.int32), dtype=wp.int32, device=dev)  # noqa: E731
        act = lay.actuator_ids
        self._arm_cols, self._hand_cols = i32(act[:7]), i32(act[7:])
        self._arm_qpos_wp, self._hand_qpos_wp = i32(lay.arm_qpos_adr), i32(lay.hand_qpos_adr)
        self._palm_in_wrist_wp = self.types.vec3(*np.asarray(lay.palm_in_wrist, dtype=np.float64).tolist())
        self._rp = residual_constants(real, self.integrator.params, dev)
        self._qc = quintic_constants(real, env.dt, env.substeps, dev)
        self._ac = arm_constants(real, env.arm.geometry, self.ik_settings)
        self._hc = hand_constants(real, env.description, dev)
        self._rc = reward_constants(real, self.reward_fn.params)
        self._oc = observe_constants(real, lay, env.cfg.observation, dev)
        self._num_hand_forces, self._num_arm_forces = len(lay.hand_force_cols), len(lay.arm_force_cols)
        self._observe_kernel = observe_kernel(real)
        self._controls_kernel = controls_kernel(real)
        self._proprioception_kernel = proprioception_kernel(real)
        self._reward_kernel = reward_kernel(real)
        self._quat_to_matrix_kernel = quat_to_matrix_kernel(real)
        # Warp views of the persistent torch state (updated in place by the kernels and by ``start``)
        T, ig, it = self.types, self.integrator, self.interp
        self._state = [as_warp(ig.u_filtered), as_warp(ig.delta), as_warp(ig.nonfinite), as_warp(it.positions),
                       as_warp(it.quat_wxyz, T.vec4), as_warp(it.v0), as_warp(it.w0, T.vec3)]

    def _launch(self, kernel, inputs) -> None:
        """One thread per world, on torch's current stream of the device (CUDA; so that a torch stream or graph
        capture around the step orders the launches with the torch calls)."""
        stream = self.wp.stream_from_torch(self.device) if self._cuda else None
        self.wp.launch(kernel, dim=self.num_envs, inputs=inputs, device=self.wp_device, stream=stream)

    # -- the step ----------------------------------------------------------------------------------------------
    def actions(self, actions) -> torch.Tensor:
        """The validated actions (N, 18) in the kernels' dtype on the device; the controls kernel cleans them
        (non-finite -> 0, clip to [-1, 1])."""
        n, dim = self.num_envs, self.num_actions
        u = actions if isinstance(actions, torch.Tensor) else torch.as_tensor(np.asarray(actions))
        if u.dtype == torch.bool or u.is_complex():
            raise ValueError(f"actions: expected a real array of shape ({n}, {dim}), got dtype {u.dtype}")
        if tuple(u.shape) != (n, dim):
            raise ValueError(f"actions: expected shape ({n}, {dim}), got {tuple(u.shape)}")
        return u.to(device=self.device, dtype=self.dtype)

    def controls(self, u: torch.Tensor, fr: dict, t, ctrl: torch.Tensor, arm_warm: torch.Tensor,
                 joint_target) -> torch.Tensor:
        """One launch (dsr.warp_kernels.controls): residual, quintic, arm IK per substep (warm-started), hand IK
        -> ctrl (N, S, nu) (the actuator columns); ``arm_warm`` (N, 7) is advanced in place and returned."""
        w, T = self._as_warp, self.types
        self._launch(self._controls_kernel, [
            w(u), w(fr["wrist_pos"], T.vec3), w(fr["wrist_quat"], T.vec4), w(fr["tips_wrist"]), *self._state,
            w(arm_warm), w(ctrl), self._arm_cols, self._hand_cols, self._rp, self._qc, self._ac, self._hc])
        return arm_warm

    def observe_state(self, fr: dict, joint_target: torch.Tensor, latch: torch.Tensor, t: torch.Tensor):
        """DexEnv's state dict and every observation block in one launch (dsr.warp_kernels.observations), from the
        backend's state: -> (state, blocks). ``state`` holds what the step reads (obj_pos, obj_quat, obj_vel,
        obj_center, obj_radius, tips_world, wrist_pos, wrist_quat, palm, b, f, hand_forces, arm_forces, joint_vel,
        check); its (N, .) entries are fresh tensors or views of the fresh blocks."""
        n, dev, dt, w, T = self.num_envs, self.device, self.dtype, self._as_warp, self.types
        e = lambda *shape: torch.empty(shape, dtype=dt, device=dev)  # noqa: E731
        qpos, qvel, sens = self.phys.qpos(), self.phys.qvel(), self.phys.sensordata()
        blocks = {k: e(n, d) for k, d in OBS_DIMS.items()}
        wrist_quat, obj_center, obj_radius, check = e(n, 4), e(n, 3), e(n), e(n)
        hand_forces, arm_forces = e(n, self._num_hand_forces, 3), e(n, self._num_arm_forces, 3)
        v3, v4 = T.vec3, T.vec4
        self._launch(self._observe_kernel, [
            w(qpos), w(qvel), w(sens), w(fr["wrist_pos"], v3), w(fr["wrist_rot6d"]), w(fr["wrist_quat"], v4),
            w(fr["object_pos"], v3), w(fr["object_rot6d"]), w(fr["tips_world"]), w(joint_target), w(latch), w(t),
            w(self._ep_len_f), w(self._obj_scale), w(self._intrinsics), w(self._robot_params), self._oc, self._ac,
            self._hc, *[w(blocks[k]) for k in OBS_DIMS], w(wrist_quat, v4), w(obj_center, v3), w(obj_radius),
            w(hand_forces, v3), w(arm_forces, v3), w(check)])
        pa, ph, pv = blocks["p_arm"], blocks["p_hand"], blocks["priv"]
        st = {"obj_pos": pv[:, 0:3], "obj_quat": pv[:, 3:7], "obj_vel": pv[:, 7:13], "joint_vel": pv[:, 16:39],
              "palm": pv[:, 39:42], "wrist_pos": pa[:, 7:10], "tips_world": ph[:, 16:28], "wrist_quat": wrist_quat,
              "obj_center": obj_center, "obj_radius": obj_radius, "b": blocks["b"], "f": blocks["f"],
              "hand_forces": hand_forces, "arm_forces": arm_forces, "check": check}
        return st, blocks

    def proprioception(self, qpos: torch.Tensor, ref_wrist_quat: torch.Tensor) -> dict:
        """One launch (dsr.warp_kernels.proprioception); fresh (N, .) tensors, the keys of TorchKernels'."""
        n, dev, dt, w, T = self.num_envs, self.device, self.dtype, self._as_warp, self.types
        e = lambda *shape: torch.empty(shape, dtype=dt, device=dev)  # noqa: E731
        q_arm, q_hand, wrist_pos, wrist_quat, rot6d = e(n, 7), e(n, 16), e(n, 3), e(n, 4), e(n, 6)
        tips, palm, ang = e(n, 12), e(n, 3), e(n)
        self._launch(self._proprioception_kernel, [
            w(qpos), self._arm_qpos_wp, self._hand_qpos_wp, self._palm_in_wrist_wp, w(ref_wrist_quat, T.vec4),
            self._ac, self._hc, w(q_arm), w(q_hand), w(wrist_pos, T.vec3), w(wrist_quat, T.vec4), w(rot6d),
            w(tips.view(n, 4, 3), T.vec3), w(palm, T.vec3), w(ang)])
        return {"q_arm": q_arm, "q_hand": q_hand, "wrist_pos": wrist_pos, "wrist_quat": wrist_quat,
                "wrist_rot6d": rot6d, "tips_world": tips, "palm": palm, "wrist_angle_err": ang}

    def quat_to_matrix(self, q: torch.Tensor) -> torch.Tensor:
        """(N, 4) wxyz in the kernels' dtype -> (N, 3, 3) in one launch (other shapes: the torch function)."""
        if q.shape != (self.num_envs, 4):
            return super().quat_to_matrix(q)
        R = torch.empty((self.num_envs, 3, 3), dtype=self.dtype, device=self.device)
        self._launch(self._quat_to_matrix_kernel, [self._as_warp(q, self.types.vec4),
                                                   self._as_warp(R, self.types.mat33)])
        return R

    def reward(self, inputs: dict, latch: torch.Tensor, bad: torch.Tensor):
        """One launch (dsr.warp_kernels.reward): (reward (N,), terms (N, 6), latch (N,) uint8 updated in place;
        bad rows: 0 and the latch kept)."""
        n, w, T, x = self.num_envs, self._as_warp, self.types, inputs
        total = torch.empty(n, dtype=self.dtype, device=self.device)
        terms = torch.empty((n, 6), dtype=self.dtype, device=self.device)
        v3, v4 = T.vec3, T.vec4
        self._launch(self._reward_kernel, [
            w(x["object_pos"], v3), w(x["object_quat_wxyz"], v4), w(x["ref_object_pos"], v3),
            w(x["ref_object_quat_wxyz"], v4), w(x["fingertip_pos"], v3), w(x["ref_fingertip_pos"], v3),
            w(x["wrist_pos"], v3), w(x["wrist_quat_wxyz"], v4), w(x["ref_wrist_pos"], v3),
            w(x["ref_wrist_quat_wxyz"], v4), w(x["palm_pos"], v3), w(x["object_center"], v3), w(x["object_radius"]),
            w(x["contact"]), w(x["hand_contact_forces"], v3), w(x["arm_contact_forces"], v3), w(x["joint_vel"]),
            w(bad), w(latch), w(total), w(terms), self._rc])
        return total, terms, latch

    def set_reward_params(self, params) -> None:
        super().set_reward_params(params)
        from dsr.warp_kernels.reward import reward_constants

        self._rc = reward_constants(self.real, self.reward_fn.params)
