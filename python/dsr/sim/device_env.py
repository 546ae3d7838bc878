"""The device kernel set of the environment (dsr.sim.env.DexEnv) for the task-space residual action (the paper's
method, Sec. 3.4): every per-step computation in torch on one device (a GPU next to a MuJoCo Warp backend), so
that a step never copies state to the host. ``DeviceDexEnv`` is DexEnv on this kernel set; the step, the state,
the observations, the terminations and the info dict are DexEnv's own.

Per policy step, on the device (float64 by default, any floating dtype allowed), the kernels DexEnv.step calls:
1. actions (N, 18): non-finite components -> 0, clip to [-1, 1] (as actions.py's ``_clean``);
2. the residual EMA / integration / bounds and the refined targets around the reference frame t + 1
   (``dsr.torch_kernels.TorchResidualIntegrator``);
3. the quintic over the policy step, 6 samples (``TorchQuinticInterpolator``), then per substep the arm's
   damped-least-squares IK warm-started from the previous substep and the hand's IK of all substeps
   (``TorchArmKinematics.ik``, ``TorchHandKinematics.ik``), written into the (N, S, nu) controls;
4. ``backend.set_controls`` / ``backend.step`` (WarpBackend takes the device tensor as it is);
5. state reads from the backend's torch views (``qpos_torch()`` ...), proprioception (arm FK, hand FK);
6. the teacher reward (``TorchTeacherReward``, with the contact-activation latch; diverged rows get 0 and keep
   their latch), the success tracker's per-step events, the tracking errors.

What goes through the host, and when:
- construction: DexEnv's host side (model, references, domain randomizer, reference sampler, success tracker,
  RNG, the C++ kinematics of the start poses), shared with the host kernel set;
- resets (``reset()``, and inside ``step()`` the automatic reset of done instances): DexEnv starts the episodes
  on the host (reference sampling, randomization, start-pose IK with the C++ kernels, backend.reset), and the
  kernel set uploads their rows (``start``): the references, the randomized constants, the start state;
- success evaluation: at a step where some instance is done, the final object state and the tracker's events go
  to the host for the task's criterion (dsr.tasks.success);
- each step reads one scalar from the device: whether any instance is done (to decide on the two items above);
- the arm IK with ``ik_early_exit=True`` (the default) reads convergence flags per iteration (no tensor data;
  docs/torch_kernels.md); ``ik_early_exit=False`` is sync-free and does more arithmetic.

Backends: a backend with torch views (``WarpBackend``: ``qpos_torch()``, ``qvel_torch()``, ``sensordata_torch()``,
``diverged_torch()``, device ``set_controls``) is used directly; any other ``PhysicsBackend`` (``RolloutBackend``:
NumPy float64 arrays) is converted at the backend boundary only (``TorchStateView``), which is how the tests
compare this kernel set with the host one on the same physics.

Everything DeviceDexEnv returns is a torch tensor on ``env.device`` (observation blocks in ``dtype``, masks bool).
"""
from __future__ import annotations

import functools
from typing import Callable

import numpy as np
import torch

from dsr.kernels.arm import ArmIkSettings
from dsr.sim.actions import ACTION_DIMS, residual_params
from dsr.sim.config import SimConfig
from dsr.sim.env import DexEnv
from dsr.sim.kernel_set import EpisodeStart, LayoutArrays, column_selector, episode_lengths
from dsr.sim.observations import OBS_DIMS
from dsr.torch_kernels.arm import TorchArmKinematics
from dsr.torch_kernels.hand import TorchHandKinematics
from dsr.torch_kernels.quintic import TorchQuinticInterpolator
from dsr.torch_kernels.residual import TorchResidualIntegrator
from dsr.torch_kernels.reward import TorchTeacherReward
from dsr.torch_kernels.rotation import geodesic_angle, matrix_to_rot6d, quat_to_matrix

__all__ = ["DeviceDexEnv", "TorchKernels", "TorchOps", "TorchStateView", "OBS_DIMS"]


class TorchOps:
    """The array namespace of the device kernel set: torch tensors on ``device`` in the floating ``dtype``
    (integer and bool tensors for indices and masks). Host arrays enter through ``rows`` / ``asarray`` /
    ``from_host`` (uploads) and leave through ``to_host`` (float64 / bool NumPy)."""

    name = "torch"
    where = staticmethod(torch.where)
    isfinite = staticmethod(torch.isfinite)

    def __init__(self, device, dtype: torch.dtype):
        self.device, self.dtype = torch.device(device), dtype
        self._kinds = {"float": dtype, "int64": torch.int64, "uint8": torch.uint8, "bool": torch.bool}

    @staticmethod
    def cat(arrays):
        return torch.cat(arrays, dim=1)

    @staticmethod
    def norm(x, axis: int, keepdims: bool = False):
        return torch.linalg.vector_norm(x, dim=axis, keepdim=keepdims)

    @staticmethod
    def clamp_min(x, lo: float):
        return torch.clamp(x, min=lo)

    def to_float(self, x):
        return x.to(self.dtype)

    @staticmethod
    def clean(x, check=None):
        """x with non-finite entries -> finite (the identity on finite rows; no read of the values)."""
        return torch.nan_to_num(x)

    @staticmethod
    def count(mask) -> torch.Tensor:
        return mask.sum()

    @staticmethod
    def any(mask) -> bool:
        return bool(mask.any())

    def zeros(self, shape, kind: str = "float") -> torch.Tensor:
        return torch.zeros(shape, dtype=self._kinds[kind], device=self.device)

    @staticmethod
    def rotate(R, v):
        """R (N, 3, 3) applied to a constant v (3,) -> (N, 3)."""
        return (R @ v[:, None])[..., 0]

    def arange(self, k: int) -> torch.Tensor:
        return torch.arange(k, device=self.device)

    def rows(self, ids) -> torch.Tensor:
        return torch.as_tensor(np.array(ids, dtype=np.int64), device=self.device)

    def asarray(self, x) -> torch.Tensor:
        return torch.as_tensor(np.array(x, dtype=np.float64), dtype=self.dtype, device=self.device)

    def from_host(self, x) -> torch.Tensor:
        return torch.as_tensor(x, device=self.device)

    @staticmethod
    def to_host(x) -> np.ndarray:
        x = x.detach()
        return (x.to("cpu", torch.float64) if x.is_floating_point() else x.cpu()).numpy()

    @staticmethod
    def host_ids(env_ids, n: int) -> np.ndarray:
        """None (all), indices (a tensor on any device, or anything np.asarray takes) -> (M,) int64 host ids."""
        if isinstance(env_ids, torch.Tensor):
            env_ids = env_ids.detach().cpu().numpy()
        return np.arange(n) if env_ids is None else np.asarray(env_ids, dtype=np.int64).reshape(-1)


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


class TorchKernels:
    """The device kernel set (see the module docstring): DexEnv's kernels in torch on ``device``.

    Args:
        env: the DexEnv whose host side is built (its ``cfg``, ``layout``, ``backend``, ``arm``, ``description``,
            ``refs``, ``randomizer``, ``success_tracker`` are read; ``cfg.action.representation`` must be
            ``task_residual``).
        device: torch device (None: the backend's ``torch_device`` if it has one, else the CPU).
        dtype: floating dtype of the per-step computation (default float64, the host kernels').
        ik_early_exit: passed to TorchArmKinematics.ik (True: stop at convergence, a few flag reads per IK
            iteration; False: sync-free, fixed iteration count, the same results).

    Per-instance constants of the current episodes (device tensors, uploaded in ``start``): the packed references
    (N, T, 50), their lengths, the episode lengths, the object scale, the intrinsics (N, 8) and the robot
    parameters (N, 13); the success tracker's events ``rest_z`` (N,), ``poured``, ``struck`` (N,) bool.
    """

    def __init__(self, env, device=None, dtype: torch.dtype = torch.float64, ik_early_exit: bool = True):
        self.check(env.cfg, dtype)
        self.env = env
        cfg, lay, n = env.cfg, env.layout, env.num_envs
        self.num_envs = n
        self.num_actions = ACTION_DIMS["task_residual"]
        if device is None:
            device = getattr(env.backend, "torch_device", None) or "cpu"
        self.ops = ops = TorchOps(device, dtype)
        self.device = dev = ops.device
        self.dtype = dtype
        self.ik_early_exit = bool(ik_early_exit)
        self.phys = TorchStateView(env.backend, dev, dtype)
        f, i = ops.asarray, ops.rows
        # the torch mirrors of the host kernels, with the same constants and parameters
        self.arm = TorchArmKinematics.from_kinematics(env.arm)
        self.hand = TorchHandKinematics(env.description)
        self.ik_settings = ArmIkSettings(max_iterations=cfg.physics.ik_max_iterations)
        self.integrator = TorchResidualIntegrator(n, residual_params(cfg.action, env.dt), device=dev, dtype=dtype)
        self.interp = TorchQuinticInterpolator(n, 15, env.dt, env.substeps, device=dev, dtype=dtype)
        self.reward_fn = TorchTeacherReward()
        act = lay.actuator_ids
        self.act_arm, self.act_hand = (s if isinstance(s, slice) else i(s) for s in
                                       (column_selector(act[:7]), column_selector(act[7:])))
        self.adr = LayoutArrays(lay, ops)
        self._arm_qpos, self._hand_qpos = i(lay.arm_qpos_adr), i(lay.hand_qpos_adr)
        self._palm_in_wrist = f(lay.palm_in_wrist)
        self._rows = torch.arange(n, device=dev)
        tr = env.success_tracker
        self._sym_axis = None if tr.symmetry_axis is None else f(tr.symmetry_axis)
        self._head_point = None if tr.head_point is None else f(tr.head_point)
        self.rest_z = torch.zeros(n, dtype=dtype, device=dev)
        self.poured = torch.zeros(n, dtype=torch.bool, device=dev)
        self.struck = torch.zeros(n, dtype=torch.bool, device=dev)
        self._columns = env.refs.columns
        self._packed = None

    @staticmethod
    def check(cfg: SimConfig, dtype) -> None:
        """Raises ValueError unless the config's action is ``task_residual`` and dtype a torch floating dtype."""
        if cfg.action.representation != "task_residual":
            raise ValueError(f"sim.action.representation: the device kernel set implements 'task_residual' only, "
                             f"got {cfg.action.representation!r} (use DexEnv with the host kernels)")
        if not (isinstance(dtype, torch.dtype) and dtype.is_floating_point):
            raise ValueError(f"dtype: expected a torch floating dtype, got {dtype!r}")

    # -- episodes ----------------------------------------------------------------------------------------------
    def start(self, start: EpisodeStart, rows: torch.Tensor) -> None:
        """Uploads what the host computed for the episodes started in ``start`` (rows: their ids on the device):
        the references (the whole bank when it grew), the episode lengths and randomized constants, the
        integrator's reset, the interpolator at the start pose (at rest), the tracker's events."""
        env, f, i, ids = self.env, self.ops.asarray, self.ops.rows, start.ids
        packed = env.refs.packed
        if self._packed is None or self._packed.shape != packed.shape:
            self._packed = f(packed)  # the bank grew (a longer reference): the whole bank
        else:
            self._packed[rows] = f(packed[ids])
        self._ref_len = i(env.refs.length)
        self._ep_len = i(episode_lengths(env.refs.length, env.cfg.max_episode_steps))
        self._ep_len_f = self._ep_len.to(self.dtype)
        rnd = env.randomizer
        self._obj_scale = f(rnd.params["object_scale"])
        self._intrinsics, self._robot_params = f(rnd.intrinsics()), f(rnd.robot_params())
        self.integrator.reset(rows)
        # the interpolator's start state as dsr.kernels.QuinticInterpolator.reset sets it (unit quaternion, rest)
        q = np.asarray(start.wrist_quat, dtype=np.float64)
        it = self.interp
        it.positions[rows] = f(np.concatenate([start.wrist_pos, start.tips_wrist], axis=1))
        it.quat_wxyz[rows] = f(q / np.linalg.norm(q, axis=1, keepdims=True))
        it.v0[rows] = 0.0
        it.w0[rows] = 0.0
        tr = env.success_tracker
        self.rest_z[rows] = f(tr.rest_z[ids])
        self.poured[rows] = torch.as_tensor(tr.poured[ids], device=self.device)
        self.struck[rows] = torch.as_tensor(tr.struck[ids], device=self.device)

    def episode_length(self) -> torch.Tensor:
        """(N,) int64 policy steps of each instance's episode."""
        return self._ep_len

    def progress(self, t: torch.Tensor) -> torch.Tensor:
        return t.to(self.dtype) / self._ep_len_f

    def object_scale(self) -> torch.Tensor:
        return self._obj_scale

    def intrinsics(self) -> torch.Tensor:
        return self._intrinsics.clone()

    def robot_params(self) -> torch.Tensor:
        return self._robot_params

    # -- the step ----------------------------------------------------------------------------------------------
    def frame(self, t: torch.Tensor) -> dict:
        """t (N,) -> the reference frame of every instance (clamped to its length), dict of (N, d) views."""
        tt = torch.minimum(t, self._ref_len - 1)
        block = self._packed[self._rows, tt]
        return {name: block[:, cols] for name, cols in self._columns.items()}

    def actions(self, actions) -> torch.Tensor:
        n, dim = self.num_envs, self.num_actions
        u = actions if isinstance(actions, torch.Tensor) else torch.as_tensor(np.asarray(actions))
        if u.dtype == torch.bool or u.is_complex():
            raise ValueError(f"actions: expected a real array of shape ({n}, {dim}), got dtype {u.dtype}")
        if tuple(u.shape) != (n, dim):
            raise ValueError(f"actions: expected shape ({n}, {dim}), got {tuple(u.shape)}")
        u = u.to(device=self.device, dtype=self.dtype)
        return torch.clamp(torch.nan_to_num(u, nan=0.0, posinf=0.0, neginf=0.0), -1.0, 1.0)

    def controls(self, u: torch.Tensor, fr: dict, t, ctrl: torch.Tensor, arm_warm: torch.Tensor,
                 joint_target) -> torch.Tensor:
        """Residual, quintic, arm IK per substep (warm-started), hand IK -> ctrl (N, S, nu); returns the warm
        start of the next step (N, 7)."""
        n, S = self.num_envs, self.env.substeps
        self.integrator.step(u)
        tg = self.integrator.apply(fr["wrist_pos"], fr["wrist_quat"], fr["tips_wrist"])
        smp = self.interp.step(torch.cat([tg.wrist_pos, tg.fingertips], dim=1), tg.wrist_quat)
        pos, quat = smp.positions.pos, smp.rotations.quat_wxyz  # (N, S, 15), (N, S, 4)
        q = arm_warm
        for k in range(S):
            q = self.arm.ik(pos[:, k, :3], quat[:, k], q, self.ik_settings, early_exit=self.ik_early_exit).q
            ctrl[:, k, self.act_arm] = q
        hand_q, _ = self.hand.ik(pos[:, :, 3:].reshape(n * S, 4, 3))
        ctrl[:, :, self.act_hand] = hand_q.reshape(n, S, 16)
        return q

    def proprioception(self, qpos: torch.Tensor, ref_wrist_quat: torch.Tensor) -> dict:
        """HostKernels.proprioception on the device: arm FK, hand FK (the wrist matrix of the FK's quaternion, as
        the C++ proprioception)."""
        n = qpos.shape[0]
        q_arm, q_hand = qpos[:, self._arm_qpos], qpos[:, self._hand_qpos]
        wrist_pos, wrist_quat = self.arm.fk(q_arm)
        R_w = quat_to_matrix(wrist_quat)
        wrist_rot6d = matrix_to_rot6d(R_w)
        tips_world = ((R_w[:, None] @ self.hand.fk(q_hand)[..., None])[..., 0] + wrist_pos[:, None]).reshape(n, 12)
        palm = wrist_pos + (R_w @ self._palm_in_wrist[:, None])[..., 0]
        ang = geodesic_angle(R_w, quat_to_matrix(ref_wrist_quat))
        return {"q_arm": q_arm, "q_hand": q_hand, "wrist_pos": wrist_pos, "wrist_quat": wrist_quat,
                "wrist_rot6d": wrist_rot6d, "tips_world": tips_world, "palm": palm, "wrist_angle_err": ang}

    quat_to_matrix = staticmethod(quat_to_matrix)

    def reward(self, inputs: dict, latch: torch.Tensor, bad: torch.Tensor):
        """The teacher reward of every row, then 0 (and the latch kept) on the bad rows: -> (reward (N,),
        terms (N, 6), latch (N,) uint8, a fresh tensor)."""
        total, terms, updated = self.reward_fn.compute(**inputs, latch=latch.clone())
        latch = torch.where(bad, latch, updated)
        return torch.where(bad, 0.0, total), torch.where(bad[:, None], 0.0, terms), latch

    def set_reward_params(self, params) -> None:
        self.reward_fn = TorchTeacherReward(params)

    def update_events(self, obj_pos, obj_quat, R, obj_vel) -> None:
        """SuccessTracker.update on the device: the pour / strike events while the object is lifted."""
        s = self.env.success_tracker.cfg.success
        if s.pour_tilt_deg <= 0 and not (s.strike_speed > 0 and self._head_point is not None):
            return
        lifted = obj_pos[:, 2] > self.rest_z + s.lift_height
        if s.pour_tilt_deg > 0:
            self.poured |= lifted & (R[:, 2, 0] <= -float(np.sin(np.deg2rad(s.pour_tilt_deg))))
        if s.strike_speed > 0 and self._head_point is not None:
            w = obj_vel[:, 3:]
            v_head = obj_vel[:, :3] + (R @ torch.linalg.cross(w, self._head_point.expand_as(w))[..., None])[..., 0]
            self.struck |= lifted & (v_head[:, 2] <= -s.strike_speed)

    def orientation_error(self, R, R_ref) -> torch.Tensor:
        """SuccessTracker.orientation_error: the geodesic angle, or the symmetry axes' angle (N,) rad."""
        if self._sym_axis is None:
            return geodesic_angle(R, R_ref)
        a, b = R @ self._sym_axis, R_ref @ self._sym_axis
        return torch.arccos(torch.clamp(torch.sum(a * b, dim=1), -1.0, 1.0))

    def sync_events(self) -> None:
        """The device's events into the host tracker (before its criterion is evaluated)."""
        tr = self.env.success_tracker
        tr.poured[:] = self.poured.cpu().numpy()
        tr.struck[:] = self.struck.cpu().numpy()


class DeviceDexEnv(DexEnv):
    """DexEnv (task_residual) on the device kernel set (TorchKernels).

    Args:
        cfg: the SimConfig (``cfg.action.representation`` must be ``task_residual``).
        references, model, index, reference_sampler, success_fn, description: as DexEnv's.
        backend: a PhysicsBackend: WarpBackend (device tensors, the GPU path) or RolloutBackend (None: a RolloutBackend
            on the scene, as DexEnv; its NumPy arrays are converted at the boundary).
        device, dtype, ik_early_exit: TorchKernels'.
        kernels: ``"torch"`` (default: TorchKernels) or ``"warp"`` (dsr.sim.warp_kernel_set.WarpKernels: the
            controls, state + observation, reward and quat_to_matrix stages as fused Warp kernels, one thread per
            world; needs warp-lang, else ImportError).

    Attributes (device tensors): t (N,) int64, latch (N,) uint8, episode_return (N,), joint_target (N, 23),
    ctrl (N, S, nu), obs (dict of blocks); the host side is DexEnv's.
    """

    def __init__(self, cfg: SimConfig, references, model=None, index=None, reference_sampler: Callable | None = None,
                 success_fn: Callable | None = None, backend=None, description=None, device=None,
                 dtype: torch.dtype = torch.float64, ik_early_exit: bool = True, kernels: str = "torch"):
        TorchKernels.check(cfg, dtype)
        if kernels == "torch":
            kernel_set = TorchKernels
        elif kernels == "warp":
            from dsr.sim.warp_kernel_set import WarpKernels  # ImportError without warp-lang

            kernel_set = WarpKernels
        else:
            raise ValueError(f"kernels: expected 'torch' or 'warp', got {kernels!r}")
        super().__init__(cfg, references, model=model, index=index, reference_sampler=reference_sampler,
                         success_fn=success_fn, backend=backend, description=description,
                         kernels=functools.partial(kernel_set, device=device, dtype=dtype,
                                                   ik_early_exit=ik_early_exit))
        self.ik_early_exit = self.kernels.ik_early_exit
