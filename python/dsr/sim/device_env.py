"""The device-resident policy step of DexEnv for the task-space residual action (the paper's method, Sec. 3.4):
the same environment as dsr.sim.env.DexEnv, with every per-step computation in torch on one device (a GPU next
to a MuJoCo Warp backend), so that a step never copies state to the host.

Per policy step, on the device, in DexEnv.step's order (float64 by default, any floating dtype allowed):
1. actions (N, 18): non-finite components -> 0, clip to [-1, 1] (actions.py ``_clean``);
2. the residual EMA / integration / bounds and the refined targets around the reference frame t + 1
   (``dsr.torch_kernels.TorchResidualIntegrator``);
3. the quintic over the policy step, 6 samples (``TorchQuinticInterpolator``), then per substep the arm's
   damped-least-squares IK warm-started from the previous substep and the hand's IK of all substeps
   (``TorchArmKinematics.ik``, ``TorchHandKinematics.ik``), written into the (N, S, nu) controls;
4. ``backend.set_controls`` / ``backend.step`` (WarpBackend takes the device tensor as it is);
5. state reads from the backend's torch views (``qpos_torch()`` ...), proprioception (arm FK, hand FK),
   contact blocks, the Table 8 observation blocks in DexEnv's layout (``OBS_DIMS``), the history ring;
6. the teacher reward (``TorchTeacherReward``, with the contact-activation latch; diverged rows get 0 and keep
   their latch), time-outs, terminations (object drop height, ``physics.object_deviation_limit``), done mask,
   the success tracker's per-step events, the per-step tracking errors.

What goes through the host, and when:
- construction: a CPU ``DexEnv`` is built inside (``self.host``) on the same backend; it builds the model,
  decodes references, owns the domain randomizer, the reference sampler, the success tracker and the RNG;
- resets (``reset()``, and inside ``step()`` the automatic reset of done instances): ``DexEnv._reset_ids`` runs
  on the host (reference sampling, randomization, start-pose IK with the C++ kernels, backend.reset), then the
  reset rows of its state are uploaded;
- success evaluation: at a step where some instance is done, the final object state goes to the host for the
  task's criterion (dsr.tasks.success), as DexEnv computes it;
- each step reads one scalar from the device: whether any instance is done (to decide on the two items above);
- the arm IK with ``ik_early_exit=True`` (the default) reads convergence flags per iteration (no tensor data;
  docs/torch_kernels.md); ``ik_early_exit=False`` is sync-free and does more arithmetic.

Backends: a backend with torch views (``WarpBackend``: ``qpos_torch()``, ``qvel_torch()``, ``sensordata_torch()``,
``diverged_torch()``, device ``set_controls``) is used directly; any other ``PhysicsBackend`` (``RolloutBackend``:
NumPy float64 arrays) is converted at the backend boundary only (``torch.from_numpy`` / ``.numpy()``), which is
how the tests compare this environment with DexEnv on the same physics.

Everything returned is a torch tensor on ``self.device`` (observation blocks in ``dtype``, masks bool).
"""
from __future__ import annotations

from typing import Callable

import numpy as np
import torch

from dsr.kernels.arm import ArmIkSettings
from dsr.sim.config import SimConfig
from dsr.sim.env import OBS_DIMS, DexEnv
from dsr.torch_kernels.arm import TorchArmKinematics
from dsr.torch_kernels.hand import TorchHandKinematics
from dsr.torch_kernels.quintic import TorchQuinticInterpolator
from dsr.torch_kernels.residual import TorchResidualIntegrator
from dsr.torch_kernels.reward import TorchTeacherReward
from dsr.torch_kernels.rotation import geodesic_angle, matrix_to_rot6d, quat_to_matrix

__all__ = ["DeviceDexEnv", "TorchStateView", "OBS_DIMS"]

_REF_FIELDS = {"wrist_pos": 3, "wrist_quat": 4, "wrist_rot6d": 6, "object_pos": 3, "object_quat": 4,
               "object_rot6d": 6, "tips_wrist": 12, "tips_world": 12}  # dsr.sim.reference.ReferenceBank's packing


class TorchStateView:
    """A PhysicsBackend seen through torch tensors on ``device`` in ``dtype``.

    With a backend that has torch views (WarpBackend) the tensors are those views cast to ``dtype`` (on the
    backend's device) and the controls go in as they are; otherwise (RolloutBackend) the NumPy arrays are wrapped
    with ``torch.from_numpy`` and moved, and the controls converted to NumPy float64: the only host transfers of
    that mode, all here.
    """

    def __init__(self, backend, device, dtype: torch.dtype):
        self.backend = backend
        self.device, self.dtype = torch.device(device), dtype
        self.native = all(hasattr(backend, k) for k in ("qpos_torch", "qvel_torch", "sensordata_torch",
                                                         "diverged_torch"))

    def _host(self, a: np.ndarray) -> torch.Tensor:
        return torch.from_numpy(np.asarray(a)).to(self.device)

    def set_controls(self, ctrl: torch.Tensor) -> None:
        self.backend.set_controls(ctrl if self.native else ctrl.detach().to("cpu", torch.float64).numpy())

    def step(self, substeps: int) -> None:
        self.backend.step(substeps)

    def qpos(self) -> torch.Tensor:
        """(N, nq) in ``dtype`` (a fresh tensor)."""
        src = self.backend.qpos_torch() if self.native else self._host(self.backend.qpos())
        return src.to(self.dtype, copy=True)

    def qvel(self) -> torch.Tensor:
        src = self.backend.qvel_torch() if self.native else self._host(self.backend.qvel())
        return src.to(self.dtype, copy=True)

    def sensordata(self) -> torch.Tensor:
        src = self.backend.sensordata_torch() if self.native else self._host(self.backend.sensordata())
        return src.to(self.dtype, copy=True)

    def diverged(self) -> torch.Tensor:
        """(N,) bool (a fresh tensor)."""
        src = self.backend.diverged_torch() if self.native else self._host(self.backend.diverged())
        return src.to(torch.bool, copy=True)


def _as_slice(ids: np.ndarray):
    """Consecutive column ids as a slice (a strided write, not a scatter), else an index array."""
    ids = np.asarray(ids, dtype=np.int64)
    if ids.size and np.all(np.diff(ids) == 1):
        return slice(int(ids[0]), int(ids[-1]) + 1)
    return ids


class DeviceDexEnv:
    """DexEnv (task_residual) with the policy step on a torch device.

    Args:
        cfg: the SimConfig (``cfg.action.representation`` must be ``task_residual``).
        references, model, index, reference_sampler, success_fn, description: as DexEnv's.
        backend: a PhysicsBackend: WarpBackend (device tensors, the GPU path) or RolloutBackend (None: a new one,
            as DexEnv; its NumPy arrays are converted at the boundary).
        device: torch device of the environment's tensors (None: the backend's ``torch_device`` if it has one,
            else the CPU).
        dtype: floating dtype of the per-step computation (default float64, DexEnv's).
        ik_early_exit: passed to TorchArmKinematics.ik (True: stop at convergence, a few flag reads per IK
            iteration; False: sync-free, fixed iteration count, the same results).

    Attributes (device tensors): t (N,) int64, latch (N,) uint8, episode_return (N,), joint_target (N, 23),
    ctrl (N, S, nu), obs (dict of blocks). ``host`` is the CPU DexEnv used for resets.
    """

    def __init__(self, cfg: SimConfig, references, model=None, index=None, reference_sampler: Callable | None = None,
                 success_fn: Callable | None = None, backend=None, description=None, device=None,
                 dtype: torch.dtype = torch.float64, ik_early_exit: bool = True):
        if cfg.action.representation != "task_residual":
            raise ValueError(f"sim.action.representation: DeviceDexEnv implements 'task_residual' only, got "
                             f"{cfg.action.representation!r} (use DexEnv)")
        if not (isinstance(dtype, torch.dtype) and dtype.is_floating_point):
            raise ValueError(f"dtype: expected a torch floating dtype, got {dtype!r}")
        self.host = host = DexEnv(cfg, references, model=model, index=index, reference_sampler=reference_sampler,
                                  success_fn=success_fn, backend=backend, description=description)
        self.cfg, self.backend, self.layout = cfg, host.backend, host.layout
        if device is None:
            device = getattr(self.backend, "torch_device", None) or "cpu"
        self.device, self.dtype = torch.device(device), dtype
        self.num_envs = n = host.num_envs
        self.num_actions = host.num_actions
        self.substeps, self.dt = host.substeps, host.dt
        self.ik_early_exit = bool(ik_early_exit)
        self.phys = TorchStateView(self.backend, self.device, dtype)
        dev, lay = self.device, self.layout
        f = lambda x: torch.as_tensor(np.array(x, dtype=np.float64), dtype=dtype, device=dev)  # noqa: E731
        i = lambda x: torch.as_tensor(np.array(x, dtype=np.int64), device=dev)  # noqa: E731
        self._f, self._i = f, i
        # kernels: the torch mirrors of the host env's C++ kernels, with the same constants and parameters
        self.arm = TorchArmKinematics.from_kinematics(host.arm)
        from dsr.robot.description import load_description

        self.hand = TorchHandKinematics(load_description() if description is None else description)
        self.ik_settings = ArmIkSettings(max_iterations=cfg.physics.ik_max_iterations)
        self.integrator = TorchResidualIntegrator(n, host.action.integrator.params, device=dev, dtype=dtype)
        self.interp = TorchQuinticInterpolator(n, 15, self.dt, self.substeps, device=dev, dtype=dtype)
        self.reward_fn = TorchTeacherReward(host.reward_fn.params)
        # layout
        act = lay.actuator_ids
        self._act_arm, self._act_hand = _as_slice(act[:7]), _as_slice(act[7:])
        self._act_arm_t = self._act_arm if isinstance(self._act_arm, slice) else i(self._act_arm)
        self._act_hand_t = self._act_hand if isinstance(self._act_hand, slice) else i(self._act_hand)
        self._arm_qpos, self._hand_qpos = i(lay.arm_qpos_adr), i(lay.hand_qpos_adr)
        self._arm_qvel, self._hand_qvel = i(lay.arm_qvel_adr), i(lay.hand_qvel_adr)
        self._obj_pos_adr, self._obj_quat_adr = i(lay.object_qpos_adr[:3]), i(lay.object_qpos_adr[3:])
        self._obj_qvel = i(lay.object_qvel_adr)
        self._zone_cols, self._arm_cols = i(lay.zone_force_cols), i(lay.arm_force_cols)
        self._hand_cols = i(lay.hand_force_cols)
        self._palm_in_wrist = f(lay.palm_in_wrist)
        self._center_offset = f(lay.object_center_offset)
        self._identity_quat = f([1.0, 0.0, 0.0, 0.0])
        self._rows = torch.arange(n, device=dev)
        # success tracker events (dsr.tasks.success.SuccessTracker.update) on the device
        tr = host.success_tracker
        self._sym_axis = None if tr._axis is None else f(tr._axis)
        self._head_point = None if tr._head is None else f(tr._head)
        # state (uploaded from the host env, which has just reset every instance)
        self.t = torch.zeros(n, dtype=torch.int64, device=dev)
        self.latch = torch.zeros(n, dtype=torch.uint8, device=dev)
        self.episode_return = torch.zeros(n, dtype=dtype, device=dev)
        self.joint_target = torch.zeros((n, 23), dtype=dtype, device=dev)
        self.arm_warm = torch.zeros((n, 7), dtype=dtype, device=dev)
        self.ctrl = f(host.ctrl)
        self._ring = f(host._ring)
        self._head = host._head
        self.rest_z = torch.zeros(n, dtype=dtype, device=dev)
        self.poured = torch.zeros(n, dtype=torch.bool, device=dev)
        self.struck = torch.zeros(n, dtype=torch.bool, device=dev)
        self.num_diverged_total = torch.zeros((), dtype=torch.int64, device=dev)
        self._packed = None
        self.obs: dict[str, torch.Tensor] = {}
        self._pending_fill = None
        all_ids = np.arange(n)
        self._upload(all_ids)
        self._compute_state(self._frame(self.t + 1))
        self._last_conditions: dict = {}

    # -- host <-> device at resets ------------------------------------------------------------------------------
    def _upload(self, ids: np.ndarray) -> None:
        """Copies the host env's state of instances ids (M,) (just reset there) to the device."""
        h, f = self.host, self._f
        rows = self._i(ids)
        packed = h.refs._packed
        if self._packed is None or self._packed.shape != packed.shape:
            self._packed = f(packed)  # the bank grew (a longer reference): the whole bank
        else:
            self._packed[rows] = f(packed[ids])
        self._ref_len = self._i(h.refs.length)
        self._ep_len = self._i(h.episode_length())
        self._ep_len_f = self._ep_len.to(self.dtype)
        rnd = h.randomizer
        self._obj_scale = f(rnd.params["object_scale"])
        self._intrinsics, self._robot_params = f(rnd.intrinsics()), f(rnd.robot_params())
        self.t[rows] = self._i(h.t[ids])
        self.latch[rows] = torch.as_tensor(h.latch[ids], device=self.device)
        self.episode_return[rows] = f(h.episode_return[ids])
        self.joint_target[rows] = f(h.joint_target[ids])
        self.arm_warm[rows] = f(h.arm_warm[ids])
        self.integrator.reset(rows)
        it = h.interp
        self.interp.positions[rows] = f(it.positions[ids])
        self.interp.quat_wxyz[rows] = f(it.quat_wxyz[ids])
        self.interp.v0[rows] = f(it.v0[ids])
        self.interp.w0[rows] = f(it.w0[ids])
        tr = h.success_tracker
        self.rest_z[rows] = f(tr.rest_z[ids])
        self.poured[rows] = torch.as_tensor(tr.poured[ids], device=self.device)
        self.struck[rows] = torch.as_tensor(tr.struck[ids], device=self.device)
        self._pending_fill = rows if self._pending_fill is None else torch.unique(torch.cat([self._pending_fill, rows]))
        h._pending_history_fill = np.zeros(0, np.int64)  # the host env never computes this state itself

    def _frame(self, t: torch.Tensor) -> dict:
        """t (N,) -> the reference frame of every instance (clamped to its length), dict of (N, d) views."""
        tt = torch.minimum(t, self._ref_len - 1)
        block = self._packed[self._rows, tt]
        out, start = {}, 0
        for name, d in _REF_FIELDS.items():
            out[name] = block[:, start:start + d]
            start += d
        return out

    # -- public API -----------------------------------------------------------------------------------------
    @property
    def randomizer(self):
        """The host env's DomainRandomizer (its draws reach the device at each reset)."""
        return self.host.randomizer

    def set_reward_params(self, params) -> None:
        """The teacher reward's weights and scales from now on (a dsr.kernels.RewardParams; curricula)."""
        self.host.set_reward_params(params)
        self.reward_fn = TorchTeacherReward(self.host.reward_fn.params)

    def episode_length(self) -> torch.Tensor:
        """(N,) int64 policy steps of each instance's episode."""
        return self._ep_len

    def reset(self, env_ids=None, references=None) -> dict:
        """Resets env_ids (None: all) -- with new references if given -- on the host, and returns observe()."""
        if isinstance(env_ids, torch.Tensor):
            env_ids = env_ids.detach().cpu().numpy()
        ids = np.arange(self.num_envs) if env_ids is None else np.asarray(env_ids, dtype=np.int64).reshape(-1)
        if references is not None:
            self.host.refs.assign(ids, references)
        self.host._reset_ids(ids, sample_reference=references is None)
        self._upload(ids)
        self._compute_state(self._frame(self.t + 1))
        return self.observe()

    def _actions(self, actions) -> torch.Tensor:
        n, dim = self.num_envs, self.num_actions
        u = actions if isinstance(actions, torch.Tensor) else torch.as_tensor(np.asarray(actions))
        if u.dtype == torch.bool or u.is_complex():
            raise ValueError(f"actions: expected a real array of shape ({n}, {dim}), got dtype {u.dtype}")
        if tuple(u.shape) != (n, dim):
            raise ValueError(f"actions: expected shape ({n}, {dim}), got {tuple(u.shape)}")
        u = u.to(device=self.device, dtype=self.dtype)
        return torch.clamp(torch.nan_to_num(u, nan=0.0, posinf=0.0, neginf=0.0), -1.0, 1.0)

    def _targets_to_controls(self, fr: dict, u: torch.Tensor) -> None:
        """Residual, quintic, arm IK per substep (warm-started), hand IK -> self.ctrl (N, S, nu), joint_target."""
        n, S = self.num_envs, self.substeps
        self.integrator.step(u)
        tg = self.integrator.apply(fr["wrist_pos"], fr["wrist_quat"], fr["tips_wrist"])
        smp = self.interp.step(torch.cat([tg.wrist_pos, tg.fingertips], dim=1), tg.wrist_quat)
        pos, quat = smp.positions.pos, smp.rotations.quat_wxyz  # (N, S, 15), (N, S, 4)
        q = self.arm_warm
        for k in range(S):
            q = self.arm.ik(pos[:, k, :3], quat[:, k], q, self.ik_settings, early_exit=self.ik_early_exit).q
            self.ctrl[:, k, self._act_arm_t] = q
        hand_q, _ = self.hand.ik(pos[:, :, 3:].reshape(n * S, 4, 3))
        self.ctrl[:, :, self._act_hand_t] = hand_q.reshape(n, S, 16)
        self.arm_warm = q
        self.joint_target[:, :7] = self.ctrl[:, -1, self._act_arm_t]
        self.joint_target[:, 7:] = self.ctrl[:, -1, self._act_hand_t]

    def step(self, actions) -> tuple[dict, torch.Tensor, torch.Tensor, dict]:
        """actions (N, 18) (torch tensor, any device, or array) -> (obs, reward (N,), done (N,) bool, info), with
        DexEnv.step's meaning; every value is a tensor on ``self.device`` except ``warnings`` (the backend's host
        count), ``conditions`` (host NumPy masks, at steps where some instance is done, else {}) and ``any_done``
        (a Python bool).
        ``num_diverged`` is a 0-d tensor.

        Raises:
            ValueError: naming ``actions`` for a wrong shape or a non-real dtype (non-finite components count as
                0, as in DexEnv).
        """
        u = self._actions(actions)
        fr = self._frame(self.t + 1)
        self._targets_to_controls(fr, u)
        self.phys.set_controls(self.ctrl)
        self.phys.step(self.substeps)
        self.t += 1
        diverged = self.phys.diverged()
        st = self._compute_state(fr)
        bad = diverged | ~torch.isfinite(st["check"])
        latch = self.latch.clone()
        total, terms, latch = self.reward_fn.compute(
            object_pos=st["obj_pos"], object_quat_wxyz=st["obj_quat"], ref_object_pos=fr["object_pos"],
            ref_object_quat_wxyz=fr["object_quat"], fingertip_pos=st["tips_world"].reshape(-1, 4, 3),
            ref_fingertip_pos=fr["tips_world"].reshape(-1, 4, 3), wrist_pos=st["wrist_pos"],
            wrist_quat_wxyz=st["wrist_quat"], ref_wrist_pos=fr["wrist_pos"], ref_wrist_quat_wxyz=fr["wrist_quat"],
            palm_pos=st["palm"], object_center=st["obj_center"], object_radius=st["obj_radius"], contact=st["b"],
            hand_contact_forces=st["hand_forces"], arm_contact_forces=st["arm_forces"], joint_vel=st["joint_vel"],
            latch=latch)
        # diverged rows: reward and terms 0, latch kept (they are reset right below), as DexEnv._reward_masked
        self.latch = torch.where(bad, self.latch, latch)
        zero = torch.zeros((), dtype=self.dtype, device=self.device)
        reward = torch.where(bad, zero, total)
        terms = torch.where(bad[:, None], zero, terms)
        self.episode_return += reward
        time_outs = (self.t >= self._ep_len) & ~bad
        pos_err = torch.linalg.vector_norm(st["obj_pos"] - fr["object_pos"], dim=1)
        terminated = st["obj_center"][:, 2] < self.cfg.physics.object_drop_height
        if self.cfg.physics.object_deviation_limit > 0.0:
            terminated = terminated | (pos_err > self.cfg.physics.object_deviation_limit)
        terminated = terminated & ~bad
        done = time_outs | terminated | bad
        obj_vel = torch.where(bad[:, None], zero, st["obj_vel"])
        R_obj = quat_to_matrix(st["obj_quat"])
        self._update_events(st["obj_pos"], R_obj, obj_vel)
        rot_err = self._orientation_error(R_obj, quat_to_matrix(fr["object_quat"]))
        ep_ret = torch.where(done, self.episode_return, zero)
        self.num_diverged_total += bad.sum()
        success = torch.zeros(self.num_envs, dtype=torch.bool, device=self.device)
        conditions: dict = {}
        any_done = bool(done.any())  # the step's one read from the device; resets and success go through the host
        if any_done:
            success, conditions = self._done_on_host(st, obj_vel, done, time_outs, terminated)
        nan = torch.full((), float("nan"), dtype=self.dtype, device=self.device)
        info = {"time_outs": time_outs, "terminated": terminated, "success": success, "diverged": bad,
                "num_diverged": bad.sum(), "warnings": int(np.sum(getattr(self.backend, "last_warnings", 0))),
                "reward_terms": terms, "episode_return": ep_ret,
                "object_pos_err": torch.where(bad, nan, pos_err), "object_rot_err": torch.where(bad, nan, rot_err),
                "conditions": conditions, "any_done": any_done}
        return self.observe(), reward, done, info

    def _done_on_host(self, st, obj_vel, done, time_outs, terminated):
        """Success of the done instances (the task's criterion on the host) and their automatic reset."""
        h, n = self.host, self.num_envs
        cpu = lambda x: x.detach().to("cpu", torch.float64).numpy()  # noqa: E731
        obj_pos, obj_quat, vel = cpu(st["obj_pos"]), cpu(st["obj_quat"]), cpu(obj_vel)
        done_h, ended = done.cpu().numpy(), (time_outs | terminated).cpu().numpy()
        last = h.refs.length - 1
        rows = np.arange(n)
        ref_pos, ref_quat = h.refs.object_pos[rows, last], h.refs.object_quat[rows, last]
        conditions = {}
        if h.success_fn is not None:
            ok = h.success_fn(obj_pos, obj_quat, ref_pos, ref_quat)
        else:
            tr = h.success_tracker
            tr.poured[:] = self.poured.cpu().numpy()
            tr.struck[:] = self.struck.cpu().numpy()
            conditions = tr.conditions(obj_pos, obj_quat, vel[:, :3], ref_pos, ref_quat)
            ok = np.logical_and.reduce(list(conditions.values()))
        success = torch.as_tensor(np.asarray(ok, dtype=bool) & ended, device=self.device)
        ids = np.flatnonzero(done_h)
        h._reset_ids(ids)
        self._upload(ids)
        self._compute_state(self._frame(self.t + 1), ids_only=self._i(ids))
        return success, conditions

    def _update_events(self, obj_pos, R, obj_vel) -> None:
        """SuccessTracker.update on the device: the pour / strike events while the object is lifted."""
        s = self.host.success_tracker.cfg.success
        if s.pour_tilt_deg <= 0 and not (s.strike_speed > 0 and self._head_point is not None):
            return
        lifted = obj_pos[:, 2] > self.rest_z + s.lift_height
        if s.pour_tilt_deg > 0:
            self.poured |= lifted & (R[:, 2, 0] <= -float(np.sin(np.deg2rad(s.pour_tilt_deg))))
        if s.strike_speed > 0 and self._head_point is not None:
            w = obj_vel[:, 3:]
            v_head = obj_vel[:, :3] + (R @ torch.linalg.cross(w, self._head_point.expand_as(w))[..., None])[..., 0]
            self.struck |= lifted & (v_head[:, 2] <= -s.strike_speed)

    def _orientation_error(self, R, R_ref) -> torch.Tensor:
        """SuccessTracker.orientation_error: the geodesic angle, or the symmetry axes' angle (N,) rad."""
        if self._sym_axis is None:
            return geodesic_angle(R, R_ref)
        a, b = R @ self._sym_axis, R_ref @ self._sym_axis
        return torch.arccos(torch.clamp(torch.sum(a * b, dim=1), -1.0, 1.0))

    def _compute_state(self, fr: dict, ids_only: torch.Tensor | None = None) -> dict:
        """DexEnv._compute_state on the device: backend state -> observation blocks (rows ids_only, or all)."""
        n, oc = self.num_envs, self.cfg.observation
        qpos, qvel = self.phys.qpos(), self.phys.qvel()
        check = qpos.sum(dim=1) + qvel.sum(dim=1)
        qpos, qvel = torch.nan_to_num(qpos), torch.nan_to_num(qvel)  # the identity on finite rows
        q_arm, q_hand = qpos[:, self._arm_qpos], qpos[:, self._hand_qpos]
        wrist_pos, wrist_quat = self.arm.fk(q_arm)
        R_w = quat_to_matrix(wrist_quat)  # the matrix of the FK's quaternion, as the C++ proprioception
        wrist_rot6d = matrix_to_rot6d(R_w)
        tips_world = ((R_w[:, None] @ self.hand.fk(q_hand)[..., None])[..., 0] + wrist_pos[:, None]).reshape(n, 12)
        palm = wrist_pos + (R_w @ self._palm_in_wrist[:, None])[..., 0]
        ang = geodesic_angle(R_w, quat_to_matrix(fr["wrist_quat"]))
        obj_pos = qpos[:, self._obj_pos_adr]
        obj_quat = qpos[:, self._obj_quat_adr]
        norm = torch.linalg.vector_norm(obj_quat, dim=1, keepdim=True)
        obj_quat = torch.where(norm > 1e-9, obj_quat / torch.clamp(norm, min=1e-12), self._identity_quat)
        R_o = quat_to_matrix(obj_quat)
        scale = self._obj_scale
        obj_center = obj_pos + (R_o @ self._center_offset[:, None])[..., 0] * scale[:, None]
        sens = torch.nan_to_num(self.phys.sensordata())
        forces, arm_forces, hand_forces = -sens[:, self._zone_cols], -sens[:, self._arm_cols], -sens[:, self._hand_cols]
        mag = torch.linalg.vector_norm(forces, dim=2)
        b = (mag > oc.contact_threshold).to(self.dtype)
        f = (forces / torch.clamp(mag, min=oc.force_scale)[..., None]).reshape(n, 33)
        joint_vel = torch.cat([qvel[:, self._arm_qvel], qvel[:, self._hand_qvel]], dim=1)
        obj_vel = qvel[:, self._obj_qvel]
        jt = self.joint_target
        # the Table 8 layout of dsr.sim.observations.assemble_blocks
        p_arm = torch.cat([q_arm, wrist_pos, wrist_rot6d, jt[:, :7]], dim=1)
        p_hand = torch.cat([q_hand, tips_world, jt[:, 7:]], dim=1)
        tau = torch.cat([fr["wrist_pos"], fr["wrist_rot6d"], fr["object_pos"], fr["object_rot6d"], fr["tips_world"],
                         fr["wrist_pos"] - wrist_pos, ang[:, None], fr["tips_world"] - tips_world], dim=1)
        progress = (self.t.to(self.dtype) / self._ep_len_f)[:, None]
        priv = torch.cat([obj_pos, obj_quat, obj_vel, fr["object_pos"] - obj_pos, joint_vel, palm,
                          self.latch[:, None].to(self.dtype), progress, self._robot_params], dim=1)
        blocks = {"p_arm": p_arm, "p_hand": p_hand, "b": b, "f": f, "tau_hat": tau, "e": self._intrinsics.clone(),
                  "priv": priv}
        if ids_only is None or not self.obs:
            self.obs = blocks
        else:
            for k, v in blocks.items():
                self.obs[k][ids_only] = v[ids_only]
        cur = torch.cat([p_arm, p_hand], dim=1)
        if ids_only is None:
            self._head = (self._head + 1) % self._ring.shape[1]
            self._ring[:, self._head] = cur
        if self._pending_fill is not None:
            fill = self._pending_fill
            self._ring[fill] = cur[fill, None, :].expand(-1, self._ring.shape[1], -1)
            self._pending_fill = None
        return {"obj_pos": obj_pos, "obj_quat": obj_quat, "tips_world": tips_world, "wrist_pos": wrist_pos,
                "wrist_quat": wrist_quat, "palm": palm, "obj_center": obj_center,
                "obj_radius": self.layout.object_radius * scale, "b": b, "forces": forces, "arm_forces": arm_forces,
                "hand_forces": hand_forces, "joint_vel": joint_vel, "obj_vel": obj_vel, "check": check}

    def history(self) -> torch.Tensor:
        """H_full (N, K, 67): the last K [p_arm, p_hand], oldest first (a new tensor; H_hand = [..., 23:])."""
        K = self._ring.shape[1]
        order = (self._head + 1 + torch.arange(K, device=self.device)) % K
        return self._ring[:, order]

    def observe(self, history: bool = False) -> dict:
        """The observation blocks (OBS_DIMS; the environment's own tensors: clone to keep), with ``history=True``
        also H_full (N, K, 67) and H_hand (N, K, 44)."""
        out = dict(self.obs)
        if history:
            out["H_full"] = self.history()
            out["H_hand"] = out["H_full"][:, :, 23:]
        return out

    def close(self) -> None:
        self.host.close()
