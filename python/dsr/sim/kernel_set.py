"""The kernel seam of the environment: what dsr.sim.env.DexEnv calls for every array operation and kernel, so that
one step, one observation builder, one termination rule and one info dict serve both array worlds.

A kernel set has two parts:
- ``ops``, an array namespace (a tiny array-API shim): ``cat`` (along axis 1), ``where``, ``norm``,
  ``clamp_min``, ``isfinite``, ``to_float``, ``clean`` (non-finite -> finite), ``count``, ``any``, ``zeros``,
  ``rotate`` (R v), ``arange``, and the host boundary: ``rows`` (host int64 ids -> an index), ``asarray`` (host
  floats -> the namespace's dtype), ``from_host``, ``to_host``, ``host_ids``. ``NumpyOps`` here (float64 NumPy
  arrays); dsr.sim.device_env.TorchOps (torch tensors on one device, any floating dtype).
- the kernels: ``phys`` (the physics backend as the namespace sees it: set_controls / step / qpos / qvel /
  sensordata / diverged), ``frame(t)`` (the reference frame), ``actions(u)``, ``controls(...)`` (action ->
  quintic -> IK -> (N, S, nu) controls), ``proprioception(qpos, ref_wrist_quat)``, ``quat_to_matrix``,
  ``reward(inputs, latch, bad)`` (the teacher reward, Table 5), the success tracker's per-step events
  (``update_events``, ``orientation_error``, ``sync_events``), the per-instance constants of the current
  episodes (``episode_length``, ``progress``, ``object_scale``, ``intrinsics``, ``robot_params``), ``start(...)``
  (the kernel-side state of newly started episodes) and ``set_reward_params``; optionally
  ``observe_state(fr, joint_target, latch, t) -> (state, blocks)``, a kernel set's own fused state dict and
  observation blocks (dsr.sim.warp_kernel_set.WarpKernels), in place of DexEnv's composition of them from
  ``proprioception`` and the ops (``DexEnv._state_and_blocks``).

``HostKernels`` (here) calls dsr._core and NumPy and supports every action representation;
dsr.sim.device_env.TorchKernels calls dsr.torch_kernels on a torch device (``task_residual``). A kernel set is
built by the environment (``kernels(env)``) after the environment's host side (scene, model, layout, backend,
robot description and C++ kinematics, references, randomizer, success tracker) and reads only that public side.
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np

from dsr import _core, kernels
from dsr.kernels.arm import ArmIkSettings, _core_settings
from dsr.kernels.batched_kinematics import BatchedKinematics
from dsr.kernels.quintic import QuinticInterpolator, quintic_positions
from dsr.kernels.reward import TERM_NAMES, TeacherReward
from dsr.sim.actions import ReferenceFrame, make_action

__all__ = ["NumpyOps", "NUMPY", "HostKernels", "LayoutArrays", "EpisodeStart", "episode_lengths", "column_selector"]


def _rows(x):
    return np.ascontiguousarray(x, dtype=np.float64)


class NumpyOps:
    """The array namespace of the host kernel set: float64 NumPy arrays."""

    name = "numpy"
    dtype = np.float64
    device = None
    where = staticmethod(np.where)
    isfinite = staticmethod(np.isfinite)

    @staticmethod
    def cat(arrays):
        return np.concatenate(arrays, axis=1)

    @staticmethod
    def norm(x, axis: int, keepdims: bool = False):
        return np.linalg.norm(x, axis=axis, keepdims=keepdims)

    @staticmethod
    def clamp_min(x, lo: float):
        return np.maximum(x, lo)

    @staticmethod
    def to_float(x):
        return x.astype(np.float64)

    @staticmethod
    def clean(x, check=None):
        """x with non-finite entries -> finite (NaN 0, +-inf the largest floats); x itself when ``check`` (a
        reduction of x, default x) is all finite."""
        return x if np.isfinite(x if check is None else check).all() else np.nan_to_num(x)

    @staticmethod
    def count(mask) -> int:
        return int(mask.sum())

    @staticmethod
    def any(mask) -> bool:
        return bool(mask.any())

    @staticmethod
    def zeros(shape, kind: str = "float"):
        return np.zeros(shape, dtype={"float": np.float64, "int64": np.int64, "uint8": np.uint8, "bool": bool}[kind])

    @staticmethod
    def rotate(R, v):
        """R (N, 3, 3) applied to a constant v (3,) -> (N, 3)."""
        return R @ v

    @staticmethod
    def arange(k: int):
        return np.arange(k)

    @staticmethod
    def rows(ids):
        return ids

    @staticmethod
    def asarray(x):
        return np.asarray(x, dtype=np.float64)

    @staticmethod
    def from_host(x):
        return np.asarray(x)

    @staticmethod
    def to_host(x):
        return np.asarray(x)

    @staticmethod
    def host_ids(env_ids, n: int) -> np.ndarray:
        """None (all), indices or anything np.asarray takes -> (M,) int64 host ids."""
        return np.arange(n) if env_ids is None else np.asarray(env_ids, dtype=np.int64).reshape(-1)


NUMPY = NumpyOps()


def episode_lengths(length: np.ndarray, max_episode_steps: int) -> np.ndarray:
    """(N,) int64 policy steps of each episode: ``max_episode_steps`` if > 0, else the reference's length T - 1
    (at least 1), from the references' lengths (N,)."""
    if max_episode_steps > 0:
        return np.full(len(length), max_episode_steps, dtype=np.int64)
    return np.maximum(length - 1, 1)


def column_selector(ids: np.ndarray):
    """Consecutive column ids (the scenes' case) as a slice (a strided copy, not a scatter), else the ids."""
    ids = np.asarray(ids, dtype=np.int64)
    if ids.size and np.all(np.diff(ids) == 1):
        return slice(int(ids[0]), int(ids[-1]) + 1)
    return ids


class LayoutArrays:
    """The SceneLayout addresses and constants the state code reads, in one array namespace.

    qpos / qvel columns: ``obj_pos`` (3), ``obj_quat`` (4, wxyz), ``arm_qvel`` (7), ``hand_qvel`` (16), ``obj_qvel``
    (6); sensordata columns (K, 3): ``zone_cols`` (11 zones), ``arm_force_cols``, ``hand_force_cols``; constants:
    ``center_offset`` (3,) the bounding sphere's centre in the object frame [m], ``identity_quat`` (4,).
    """

    def __init__(self, layout, ops):
        i, f = ops.rows, ops.asarray
        self.obj_pos, self.obj_quat = i(layout.object_qpos_adr[:3]), i(layout.object_qpos_adr[3:])
        self.arm_qvel, self.hand_qvel, self.obj_qvel = i(layout.arm_qvel_adr), i(layout.hand_qvel_adr), \
            i(layout.object_qvel_adr)
        self.zone_cols, self.arm_force_cols = i(layout.zone_force_cols), i(layout.arm_force_cols)
        self.hand_force_cols = i(layout.hand_force_cols)
        self.center_offset, self.identity_quat = f(layout.object_center_offset), f([1.0, 0.0, 0.0, 0.0])


class EpisodeStart(NamedTuple):
    """The start of the episodes of M instances (host NumPy, float64): ``ids`` (M,) int64, the start pose's joints
    ``arm_q`` (M, 7) and ``hand_q`` (M, 16) [rad] (IK of the reference's frame 0), its wrist ``wrist_pos`` (M, 3)
    and ``wrist_quat`` (M, 4 wxyz) in the world, and the fingertips ``tips_wrist`` (M, 12) in the wrist frame."""

    ids: np.ndarray
    arm_q: np.ndarray
    hand_q: np.ndarray
    wrist_pos: np.ndarray
    wrist_quat: np.ndarray
    tips_wrist: np.ndarray


class HostKernels:
    """The host kernel set: NumPy float64 arrays, the C++ kernels (dsr._core) and every action representation.

    Kernels: the action representation (dsr.sim.actions), the C++ quintic interpolator (15 task-space dims: wrist
    3 + tips 12, plus the wrist rotation) and, for task-space targets, one fused C++ call per step for the arm IK
    of every substep (warm-started from the previous one) and the hand IK (``BatchedKinematics
    .task_space_controls``, written into the actuator columns); joint targets go through the quintic in joint
    space. Proprioception is one fused C++ call (``BatchedKinematics.proprioception``), the reward the C++
    teacher reward.

    Attributes: ``action`` (the representation), ``interp`` (QuinticInterpolator), ``kin`` (BatchedKinematics on
    ``max(1, physics.nthread)`` threads), ``reward_fn`` (TeacherReward), ``arm_cols`` (7,) / ``hand_cols`` (16,)
    int64 actuator columns, ``act_arm`` / ``act_hand`` their selectors (slices when consecutive).
    """

    ops = NUMPY
    device = None

    def __init__(self, env):
        self.env = env
        cfg, lay, n = env.cfg, env.layout, env.num_envs
        self.num_envs = n
        self.phys = env.backend
        self.action = make_action(cfg.action, n, (env.arm.q_min, env.arm.q_max), (env.hand.q_min, env.hand.q_max),
                                  env.dt)
        self.num_actions = self.action.dim
        self.interp = QuinticInterpolator(n, 15, env.dt, env.substeps)
        self.reward_fn = TeacherReward()
        self._total, self._terms = np.empty(n), np.empty((n, len(TERM_NAMES)))
        act = lay.actuator_ids
        self.act_arm, self.act_hand = column_selector(act[:7]), column_selector(act[7:])
        self.arm_cols = np.ascontiguousarray(act[:7], dtype=np.int64)
        self.hand_cols = np.ascontiguousarray(act[7:], dtype=np.int64)
        self.adr = LayoutArrays(lay, self.ops)
        self.joint_v0 = np.zeros((n, 23))  # the joint-space quintic's velocity at the last target
        self.ref_joints: tuple[np.ndarray, np.ndarray] | None = None  # IK of every reference frame (joint_residual)
        self._ik_settings = _core_settings(ArmIkSettings(max_iterations=cfg.physics.ik_max_iterations))
        # the batched kinematics on as many threads as the physics (rows split across a persistent pool; the
        # results do not depend on the thread count)
        self.kin = BatchedKinematics(env.arm, env.hand, max(1, cfg.physics.nthread))
        self._q_last = np.empty((n, 7))
        self._arm_qpos = np.ascontiguousarray(lay.arm_qpos_adr, dtype=np.int64)
        self._hand_qpos = np.ascontiguousarray(lay.hand_qpos_adr, dtype=np.int64)
        self._palm_in_wrist = np.ascontiguousarray(lay.palm_in_wrist, dtype=np.float64)
        self._ep_len_src = self._ep_len_copy = self._ep_len = None

    # -- episodes ----------------------------------------------------------------------------------------------
    def episode_length(self) -> np.ndarray:
        """(N,) policy steps of each instance's episode (cached; updated when the references change)."""
        refs = self.env.refs
        if self._ep_len_src is not refs.length or not np.array_equal(self._ep_len_copy, refs.length):
            self._ep_len_src, self._ep_len_copy = refs.length, refs.length.copy()
            self._ep_len = episode_lengths(refs.length, self.env.cfg.max_episode_steps)
        return self._ep_len

    def progress(self, t: np.ndarray) -> np.ndarray:
        """(N,) t / T of each episode."""
        return t / self.episode_length()

    def object_scale(self) -> np.ndarray:
        return self.env.randomizer.params["object_scale"]

    def intrinsics(self) -> np.ndarray:
        return self.env.randomizer.intrinsics()

    def robot_params(self) -> np.ndarray:
        return self.env.randomizer.robot_params()

    def start(self, start: EpisodeStart, rows) -> None:
        """The kernel-side state of the episodes started in ``start``: the action representation, the
        interpolator (at the start wrist pose and fingertips, at rest), the joint-space velocity."""
        ids, env = start.ids, self.env
        if self.action.needs_reference_joints:
            self._reference_joints(ids)
        self.joint_v0[ids] = 0.0
        self.interp.reset(ids, np.concatenate([start.wrist_pos, start.tips_wrist], axis=1), start.wrist_quat)
        fr = {k: v[ids] for k, v in env.refs.frame(np.zeros(self.num_envs, np.int64)).items()}
        self.action.reset(ids, ReferenceFrame(fr["wrist_pos"], fr["wrist_quat"], fr["tips_wrist"], start.arm_q,
                                              start.hand_q), start.arm_q, start.hand_q)

    def references_changed(self, ids: np.ndarray) -> None:
        """The kernel-side state of references replaced mid-episode for ids (M,) (a re-query): the IK of every
        reference frame for joint-space residual actions; the interpolator and the action's state run on."""
        if self.action.needs_reference_joints:
            self._reference_joints(np.asarray(ids, dtype=np.int64))

    def _reference_joints(self, ids: np.ndarray) -> None:
        """IK of every frame of the references of ids (for joint-space residual actions)."""
        env = self.env
        refs = env.refs
        if self.ref_joints is None or self.ref_joints[0].shape[1] != refs.max_len:
            T = refs.max_len
            self.ref_joints = (np.zeros((self.num_envs, T, 7)), np.zeros((self.num_envs, T, 16)))
        T, m = refs.max_len, ids.size
        # frame by frame, each solve warm-started from the previous frame's: the IK follows one continuous branch
        q = np.repeat(env.q_start[None], m, axis=0)
        for t in range(T):
            q = env.arm.ik(np.ascontiguousarray(refs.wrist_pos[ids, t]), np.ascontiguousarray(refs.wrist_quat[ids, t]),
                           q).q
            self.ref_joints[0][ids, t] = q
        q_hand, _ = env.hand.ik(refs.tips_wrist[ids].reshape(-1, 4, 3))
        self.ref_joints[1][ids] = q_hand.reshape(m, T, 16)

    # -- the step ----------------------------------------------------------------------------------------------
    def frame(self, t: np.ndarray) -> dict:
        """t (N,) -> every instance's reference frame (clamped to its length), (N, d) arrays."""
        return self.env.refs.frame(t)

    def actions(self, actions):
        """The policy's (N, dim) actions as the representation takes them (validated and clipped there)."""
        return np.zeros((self.num_envs, 0)) if self.num_actions == 0 and actions is None else actions

    def controls(self, u, fr: dict, t: np.ndarray, ctrl: np.ndarray, arm_warm: np.ndarray,
                 joint_target: np.ndarray) -> np.ndarray:
        """Actions u (N, dim) around the reference frame fr of steps t (N,) -> the (N, S, nu) controls of the next
        policy step, written into ``ctrl``; returns the arm IK's next warm start (N, 7). ``joint_target`` (N, 23):
        the last step's joint targets (the joint-space quintic's start)."""
        arm_q = hand_q = None
        if self.action.needs_reference_joints:
            tt = np.minimum(t, self.env.refs.length - 1)
            rows = np.arange(self.num_envs)
            arm_q, hand_q = self.ref_joints[0][rows, tt], self.ref_joints[1][rows, tt]
        targets = self.action(u, ReferenceFrame(fr["wrist_pos"], fr["wrist_quat"], fr["tips_wrist"], arm_q, hand_q))
        S, dt = self.env.substeps, self.env.dt
        if targets.wrist_pos is not None:
            tips = targets.tips_wrist if targets.tips_wrist is not None else self.interp.positions[:, 3:]
            smp = self.interp.step(np.concatenate([targets.wrist_pos, tips], axis=1), targets.wrist_quat)
            # one C++ call for all substeps: arm IK per substep warm-started from the previous one, hand IK,
            # written into the actuator columns of ctrl (the hand's only when fingertip targets are given)
            self.kin._model.task_space_controls(
                smp.positions.pos, smp.rotations.quat_wxyz, arm_warm, self._ik_settings,
                targets.tips_wrist is not None, self.arm_cols, self.hand_cols, ctrl, self._q_last)
            arm_warm = self._q_last.copy()
        if targets.arm_q is not None or targets.hand_q is not None:
            p1 = joint_target.copy()
            if targets.arm_q is not None:
                p1[:, :7] = targets.arm_q
            if targets.hand_q is not None:
                p1[:, 7:] = targets.hand_q
            qp = quintic_positions(joint_target, self.joint_v0, p1, dt, S)
            self.joint_v0 = qp.v1
            if targets.arm_q is not None:
                ctrl[:, :, self.act_arm] = qp.pos[:, :, :7]
                arm_warm = np.ascontiguousarray(targets.arm_q)
            if targets.hand_q is not None:
                ctrl[:, :, self.act_hand] = qp.pos[:, :, 7:]
        return arm_warm

    def proprioception(self, qpos: np.ndarray, ref_wrist_quat: np.ndarray) -> dict:
        """qpos (N, nq) -> ``q_arm`` (N, 7), ``q_hand`` (N, 16), ``wrist_pos`` (N, 3) and ``wrist_quat`` (N, 4 wxyz)
        in the world, ``wrist_rot6d`` (N, 6), ``tips_world`` (N, 12), ``palm`` (N, 3) world, ``wrist_angle_err``
        (N,) rad to ref_wrist_quat (N, 4): one C++ call split across the kinematics pool (qpos rows read in
        place); fresh arrays, since the observation blocks hold them."""
        n = qpos.shape[0]
        q_arm, q_hand, wrist_pos, wrist_quat = np.empty((n, 7)), np.empty((n, 16)), np.empty((n, 3)), np.empty((n, 4))
        R_w, wrist_rot6d, tips = np.empty((n, 3, 3)), np.empty((n, 6)), np.empty((n, 4, 3))
        palm, ang = np.empty((n, 3)), np.empty(n)
        self.kin._model.proprioception(qpos, self._arm_qpos, self._hand_qpos, self._palm_in_wrist,
                                       _rows(ref_wrist_quat), q_arm, q_hand, wrist_pos, wrist_quat, R_w, wrist_rot6d,
                                       tips, palm, ang)
        return {"q_arm": q_arm, "q_hand": q_hand, "wrist_pos": wrist_pos, "wrist_quat": wrist_quat,
                "wrist_rot6d": wrist_rot6d, "tips_world": tips.reshape(n, 12), "palm": palm, "wrist_angle_err": ang}

    @staticmethod
    def quat_to_matrix(q: np.ndarray) -> np.ndarray:
        return kernels.quat_to_matrix(_rows(q))

    def reward(self, inputs: dict, latch: np.ndarray, bad: np.ndarray):
        """The teacher reward of the good rows: inputs (dsr.kernels.TeacherReward.compute's keyword arrays, (N, .)),
        latch (N,) uint8 updated in place, bad (N,) bool -> (reward (N,), terms (N, 6), latch). Bad rows get 0
        and keep their latch (they are reset right after)."""
        if not bad.any():
            self._teacher_reward(inputs, latch, self._total, self._terms)
            return self._total.copy(), self._terms.copy(), latch
        good = np.flatnonzero(~bad)
        reward, terms = np.zeros(self.num_envs), np.zeros((self.num_envs, len(TERM_NAMES)))
        if good.size:
            sub = np.ascontiguousarray(latch[good])
            r, tm = np.empty(good.size), np.empty((good.size, len(TERM_NAMES)))
            self._teacher_reward({k: v[good] for k, v in inputs.items()}, sub, r, tm)
            reward[good], terms[good], latch[good] = r, tm, sub
        return reward, terms, latch

    def _teacher_reward(self, inputs: dict, latch, total, terms) -> None:
        # the C++ kernel directly: the arrays here are float64 (N, ...) already (the wrapper's coercion of 17
        # arguments costs as much as the kernel at small N); the binding still checks them
        c = np.ascontiguousarray  # a no-op for the arrays that already are
        _core.teacher_reward(self.reward_fn._core_params, **{k: c(v) for k, v in inputs.items()}, latch=latch,
                             total=total, terms=terms)

    def set_reward_params(self, params) -> None:
        self.reward_fn = TeacherReward(params)

    def update_events(self, obj_pos, obj_quat, R_obj, obj_vel) -> None:
        """The success tracker's per-step events (obj_vel (N, 6): linear world, angular object frame)."""
        self.env.success_tracker.update(obj_pos, obj_quat, obj_vel[:, :3], obj_vel[:, 3:])

    def orientation_error(self, R, R_ref) -> np.ndarray:
        return self.env.success_tracker.orientation_error(R, R_ref)

    def sync_events(self) -> None:
        """The tracker's events live in the tracker itself here."""
