"""The batched dexterous manipulation environment: N instances of one task scene, policy at 20 Hz, physics at
120 Hz (6 substeps), every instance tracking its own reference tau_hat.

One policy step, for all instances at once (no Python loop over instances):
1. the action representation (actions.py) maps u (N, dim) and the reference frame t+1 to targets;
2. task-space targets (wrist pose, fingertips in the wrist frame) go through the C++ quintic interpolator
   (6 samples), then per substep the C++ damped-least-squares arm IK (warm-started from the previous substep)
   and, for all 6 substeps in one call, the C++ analytic hand IK; joint-space targets go through the quintic in
   joint space;
3. the 6 x 23 joint targets are the position actuators' controls of one ``backend.step`` (mujoco.rollout);
4. state, contact sensors, observations (Table 8) and the C++ teacher reward (Table 5) are computed from qpos,
   qvel and sensordata, with the C++ forward kinematics.

Frames: world z up; wrist = the hand root frame of docs/conventions.md; fingertips thumb, index, middle, ring.

Observation blocks (``observe()``, all float64 (N, .)):
- p_arm (23): arm q (7), wrist position (3), wrist rot6d (6), previous arm joint target (7);
- p_hand (44): hand q (16), fingertips in the world (12), previous hand joint target (16);
- b (11): |F_k| > contact_threshold for the zones (distal 4, medial 4, proximal 3); f (33): F_k / max(force_scale,
  |F_k|) (dsr.sim.scene.read_contacts' normalization, norm <= 1), F_k the net force on zone k (world);
- tau_hat (46): reference wrist pose (3 + 6), reference object pose (3 + 6), reference fingertips in the world
  (12), wrist tracking error (position 3, angle 1), fingertip tracking error (12); errors are reference - actual;
- e (8): object intrinsics (randomization.INTRINSIC_NAMES); priv (57): object pose (3 + 4), object velocity
  (3 + 3), object position error to the reference (3), joint velocities (23), palm position (3), reward latch
  (1), episode progress t / T (1), robot/desk/gravity randomization parameters (13);
- H_full (K, 67): the last K = 30 [p_arm, p_hand], oldest first; H_hand = H_full[:, :, 23:].
"""
from __future__ import annotations

import copy
from typing import Callable

import numpy as np

from dsr import _core, kernels
from dsr.kernels.arm import ArmKinematics
from dsr.kernels.batched_kinematics import BatchedKinematics
from dsr.kernels.hand import HandKinematics
from dsr.kernels.quintic import QuinticInterpolator, quintic_positions
from dsr.kernels.reward import TeacherReward
from dsr.sim.actions import ReferenceFrame, make_action
from dsr.sim.backend import PhysicsBackend, RolloutBackend
from dsr.sim.config import SimConfig
from dsr.sim.layout import SceneLayout
from dsr.sim.observations import assemble_blocks
from dsr.sim.randomization import DomainRandomizer
from dsr.sim.reference import ReferenceBank

__all__ = ["DexEnv", "OBS_DIMS"]

OBS_DIMS = {"p_arm": 23, "p_hand": 44, "b": 11, "f": 33, "tau_hat": 46, "e": 8, "priv": 57}


def _rows(x):
    return np.ascontiguousarray(x, dtype=np.float64)


class DexEnv:
    """Batched environment of ``cfg.num_envs`` instances.

    Args:
        cfg: the SimConfig (task, action representation, randomization, ...).
        model, index: a compiled scene and its SceneIndex (None: ``dsr.sim.scene.build_scene(cfg.task)``).
        references: the initial references, (N, T, 93) or a list of N (T_i, 93) arrays (dsr.data.features layout).
        reference_sampler: optional callable(env_ids (M,), rng) -> M references, called at every automatic reset
            (None: an instance keeps its reference).
        success_fn: optional callable(object_pos, object_quat, ref_object_pos, ref_object_quat) -> (N,) bool
            replacing the task's criterion (None: dsr.tasks.success.SuccessTracker with the task's config).
        backend: a PhysicsBackend (None: a RolloutBackend on the scene).
    """

    def __init__(self, cfg: SimConfig, references, model=None, index=None, reference_sampler: Callable | None = None,
                 success_fn: Callable | None = None, backend: PhysicsBackend | None = None, description=None):
        self.cfg = cfg
        n = self.num_envs = cfg.num_envs
        self.substeps = cfg.physics.substeps
        self.dt = cfg.physics.policy_dt
        if model is None:
            from dsr.sim.scene import build_scene, contact_settings_from_dict

            model, index = build_scene(cfg.task, contact=contact_settings_from_dict(cfg.contact, "sim.contact"))
        self.model = copy.copy(model)
        self.model.opt.timestep = self.dt / self.substeps
        self.index = index
        self.layout = lay = SceneLayout.from_index(self.model, index)
        self.backend = backend or RolloutBackend(self.model, n, nthread=cfg.physics.nthread,
                                                 max_qvel=cfg.physics.max_qvel)
        from dsr.robot.description import load_description

        desc = load_description() if description is None else description
        self.arm = ArmKinematics.wrist(desc, (lay.base_pos, lay.base_quat))
        self.hand = HandKinematics.from_description(desc)
        self.q_home = np.asarray(desc.arm.q_home, dtype=np.float64)
        self.action = make_action(cfg.action, n, (self.arm.q_min, self.arm.q_max), (self.hand.q_min, self.hand.q_max), self.dt)
        self.num_actions = self.action.dim
        self.interp = QuinticInterpolator(n, 15, self.dt, self.substeps)
        self.reward_fn = TeacherReward()
        self._reward_total, self._reward_terms = np.empty(n), np.empty((n, 6))
        act = lay.actuator_ids  # as slices when consecutive (the scenes' case): a strided copy, not a scatter
        as_slice = lambda ids: slice(int(ids[0]), int(ids[-1]) + 1) if np.all(np.diff(ids) == 1) else ids  # noqa: E731
        self._act_arm, self._act_hand = as_slice(act[:7]), as_slice(act[7:])
        self.randomizer = DomainRandomizer(cfg.randomization, self.model, lay, n)
        self.rng = np.random.default_rng(cfg.seed)
        self.refs = ReferenceBank(n)
        self._ep_len_src = self._ep_len_copy = self._ep_len = None
        self.reference_sampler = reference_sampler
        self.success_fn = success_fn
        from dsr.tasks import load_task_config
        from dsr.tasks.success import SuccessTracker

        self.task_config = load_task_config(cfg.task)
        self.success_tracker = SuccessTracker(self.task_config, n)
        self.t = np.zeros(n, dtype=np.int64)
        self.latch = np.zeros(n, dtype=np.uint8)
        self.joint_target = np.zeros((n, 23))  # last commanded joint targets (arm 7, hand 16)
        self.joint_v0 = np.zeros((n, 23))
        self.arm_warm = np.repeat(self.q_home[None], n, axis=0)
        self.ctrl = np.zeros((n, self.substeps, self.model.nu))
        from dsr.kernels.arm import ArmIkSettings, _core_settings

        self._ik_settings = _core_settings(ArmIkSettings(max_iterations=cfg.physics.ik_max_iterations))
        # the batched kinematics on as many threads as the physics (rows split across a persistent pool; the
        # results do not depend on the thread count)
        self.kin = BatchedKinematics(self.arm, self.hand, max(1, cfg.physics.nthread))
        self._arm_cols = np.ascontiguousarray(act[:7], dtype=np.int64)
        self._hand_cols = np.ascontiguousarray(act[7:], dtype=np.int64)
        self._q_last = np.empty((n, 7))
        self._arm_qpos = np.ascontiguousarray(lay.arm_qpos_adr, dtype=np.int64)
        self._hand_qpos = np.ascontiguousarray(lay.hand_qpos_adr, dtype=np.int64)
        self._palm_in_wrist = np.ascontiguousarray(lay.palm_in_wrist, dtype=np.float64)
        self._ring = np.zeros((n, cfg.observation.history, 67))  # proprioception history, a ring buffer
        self._head = 0  # ring row of the newest entry
        self.ref_joints: tuple[np.ndarray, np.ndarray] | None = None
        self.qpos0 = np.array(self.model.qpos0)
        self.episode_return = np.zeros(n)
        self.num_diverged_total = 0
        self.refs.assign(np.arange(n), references)
        self.obs: dict[str, np.ndarray] = {}
        self._reset_ids(np.arange(n), sample_reference=False)
        self._compute_state(self.refs.frame(self.t + 1))

    # -- helpers ---------------------------------------------------------------------------------------------
    def episode_length(self) -> np.ndarray:
        """(N,) policy steps of each instance's episode (cached; updated when references change)."""
        if self._ep_len_src is not self.refs.length or not np.array_equal(self._ep_len_copy, self.refs.length):
            self._ep_len_src, self._ep_len_copy = self.refs.length, self.refs.length.copy()
            if self.cfg.max_episode_steps > 0:
                self._ep_len = np.full(self.num_envs, self.cfg.max_episode_steps, dtype=np.int64)
            else:
                self._ep_len = np.maximum(self.refs.length - 1, 1)
        return self._ep_len

    def _reference_joints(self, ids: np.ndarray) -> None:
        """IK of every frame of the references of ids (for joint-space residual actions)."""
        if self.ref_joints is None or self.ref_joints[0].shape[1] != self.refs.max_len:
            T = self.refs.max_len
            self.ref_joints = (np.zeros((self.num_envs, T, 7)), np.zeros((self.num_envs, T, 16)))
        T, m = self.refs.max_len, ids.size
        pos = self.refs.wrist_pos[ids].reshape(-1, 3)
        quat = self.refs.wrist_quat[ids].reshape(-1, 4)
        res = self.arm.ik(pos, quat, np.repeat(self.q_home[None], m * T, axis=0))
        self.ref_joints[0][ids] = res.q.reshape(m, T, 7)
        q_hand, _ = self.hand.ik(self.refs.tips_wrist[ids].reshape(-1, 4, 3))
        self.ref_joints[1][ids] = q_hand.reshape(m, T, 16)

    def _reference_frame(self, t: np.ndarray) -> tuple[dict, ReferenceFrame]:
        fr = self.refs.frame(t)
        arm_q = hand_q = None
        if self.action.needs_reference_joints:
            tt = np.minimum(t, self.refs.length - 1)
            rows = np.arange(self.num_envs)
            arm_q, hand_q = self.ref_joints[0][rows, tt], self.ref_joints[1][rows, tt]
        return fr, ReferenceFrame(fr["wrist_pos"], fr["wrist_quat"], fr["tips_wrist"], arm_q, hand_q)

    def _reset_ids(self, ids: np.ndarray, sample_reference: bool = True) -> None:
        ids = np.asarray(ids, dtype=np.int64).reshape(-1)
        if ids.size == 0:
            return
        if sample_reference and self.reference_sampler is not None:
            self.refs.assign(ids, self.reference_sampler(ids, self.rng))
        self.randomizer.randomize(self.backend, ids, self.rng)
        if self.action.needs_reference_joints:
            self._reference_joints(ids)
        m = ids.size
        wrist_pos, wrist_quat = self.refs.wrist_pos[ids, 0], self.refs.wrist_quat[ids, 0]
        tips = self.refs.tips_wrist[ids, 0]
        arm_q = self.arm.ik(_rows(wrist_pos), _rows(wrist_quat), np.repeat(self.q_home[None], m, axis=0)).q
        hand_q, _ = self.hand.ik(_rows(tips.reshape(m, 4, 3)))
        qpos = np.repeat(self.qpos0[None], m, axis=0)
        lay = self.layout
        qpos[:, lay.arm_qpos_adr] = arm_q
        qpos[:, lay.hand_qpos_adr] = hand_q
        qpos[:, lay.object_qpos_adr[:3]] = self.refs.object_pos[ids, 0]
        qpos[:, lay.object_qpos_adr[3:]] = self.refs.object_quat[ids, 0]
        self.backend.reset(ids, qpos, np.zeros((m, self.model.nv)))
        self.t[ids] = 0
        self.latch[ids] = 0
        self.episode_return[ids] = 0.0
        self.joint_target[ids, :7] = arm_q
        self.joint_target[ids, 7:] = hand_q
        self.joint_v0[ids] = 0.0
        self.arm_warm[ids] = arm_q
        self.interp.reset(ids, np.concatenate([wrist_pos, tips], axis=1), wrist_quat)
        mask = np.zeros(self.num_envs, dtype=bool)
        mask[ids] = True
        rest_z = np.zeros(self.num_envs)
        rest_z[ids] = self.refs.object_pos[ids, 0, 2]
        self.success_tracker.reset(mask, rest_z)
        fr = {k: v[ids] for k, v in self.refs.frame(np.zeros(self.num_envs, np.int64)).items()}
        self.action.reset(ids, ReferenceFrame(fr["wrist_pos"], fr["wrist_quat"], fr["tips_wrist"],
                                              arm_q, hand_q), arm_q, hand_q)
        self._pending_history_fill = np.union1d(getattr(self, "_pending_history_fill", np.zeros(0, np.int64)), ids)

    # -- public API ------------------------------------------------------------------------------------------
    def set_reward_params(self, params) -> None:
        """The teacher reward's weights and scales from now on (a dsr.kernels.RewardParams; curricula)."""
        self.reward_fn = TeacherReward(params)

    def reset(self, env_ids=None, references=None) -> dict:
        """Resets env_ids (None: all) -- with new references (M, T, 93) / list if given -- and returns observe()."""
        ids = np.arange(self.num_envs) if env_ids is None else np.asarray(env_ids, dtype=np.int64).reshape(-1)
        if references is not None:
            self.refs.assign(ids, references)
        self._reset_ids(ids, sample_reference=references is None)
        self._compute_state(self.refs.frame(self.t + 1))
        return self.observe()

    def _targets_to_controls(self, targets) -> None:
        """Writes the (N, S, nu) controls of the next policy step into self.ctrl and updates the joint targets."""
        S = self.substeps
        if targets.wrist_pos is not None:
            tips = targets.tips_wrist if targets.tips_wrist is not None else self.interp.positions[:, 3:]
            smp = self.interp.step(np.concatenate([targets.wrist_pos, tips], axis=1), targets.wrist_quat)
            # one C++ call for all substeps: arm IK per substep warm-started from the previous one, hand IK,
            # written into the actuator columns of self.ctrl (the hand's only when fingertip targets are given)
            self.kin._model.task_space_controls(
                smp.positions.pos, smp.rotations.quat_wxyz, self.arm_warm, self._ik_settings,
                targets.tips_wrist is not None, self._arm_cols, self._hand_cols, self.ctrl, self._q_last)
            self.arm_warm = self._q_last.copy()
        if targets.arm_q is not None or targets.hand_q is not None:
            p1 = self.joint_target.copy()
            if targets.arm_q is not None:
                p1[:, :7] = targets.arm_q
            if targets.hand_q is not None:
                p1[:, 7:] = targets.hand_q
            qp = quintic_positions(self.joint_target, self.joint_v0, p1, self.dt, S)
            self.joint_v0 = qp.v1
            if targets.arm_q is not None:
                self.ctrl[:, :, self._act_arm] = qp.pos[:, :, :7]
                self.arm_warm = np.ascontiguousarray(targets.arm_q)
            if targets.hand_q is not None:
                self.ctrl[:, :, self._act_hand] = qp.pos[:, :, 7:]
        self.joint_target[:, :7] = self.ctrl[:, -1, self._act_arm]
        self.joint_target[:, 7:] = self.ctrl[:, -1, self._act_hand]

    def step(self, actions) -> tuple[dict, np.ndarray, np.ndarray, dict]:
        """actions (N, dim) in [-1, 1] -> (obs, reward (N,), done (N,) bool, info).

        Done instances are reset automatically; ``obs`` (``observe()``, without the histories: ``history()``)
        is the first observation of their new episode. info:
        time_outs, terminated, success (at the instances' termination, else False), diverged (N,) bool,
        num_diverged, warnings, reward_terms (N, 6), episode_return (of the done ones, else 0), object_pos_err (m)
        and object_rot_err (rad; symmetric objects: the symmetry axes' angle) against the reference frame of this
        step (N,) (NaN for diverged instances), and conditions: each condition of the task's criterion (N,) bool
        (dsr.tasks.success), at the steps where some instance is done and the task's criterion is in use, else {}.
        """
        n = self.num_envs
        actions = np.zeros((n, 0)) if self.num_actions == 0 and actions is None else actions
        fr, ref = self._reference_frame(self.t + 1)
        targets = self.action(actions, ref)
        self._targets_to_controls(targets)
        self.backend.set_controls(self.ctrl)
        self.backend.step(self.substeps)
        self.t += 1
        diverged = self.backend.diverged().copy()
        st = self._compute_state(fr)
        bad = diverged | ~np.isfinite(st["check"])
        if bad.any():
            reward, terms, _ = self._reward_masked(st, fr, bad)
        else:
            # the C++ kernel directly: every array here is already float64, C-contiguous, (N, ...) (the wrapper's
            # coercion of 17 arguments costs as much as the kernel at small N); the binding still checks them
            reward, terms = self._reward_total, self._reward_terms
            c = np.ascontiguousarray  # a no-op for the arrays that already are
            _core.teacher_reward(
                self.reward_fn._core_params, object_pos=c(st["obj_pos"]), object_quat_wxyz=c(st["obj_quat"]),
                ref_object_pos=c(fr["object_pos"]), ref_object_quat_wxyz=c(fr["object_quat"]),
                fingertip_pos=c(st["tips_world"]).reshape(n, 4, 3),
                ref_fingertip_pos=c(fr["tips_world"]).reshape(n, 4, 3), wrist_pos=c(st["wrist_pos"]),
                wrist_quat_wxyz=c(st["wrist_quat"]), ref_wrist_pos=c(fr["wrist_pos"]),
                ref_wrist_quat_wxyz=c(fr["wrist_quat"]), palm_pos=c(st["palm"]), object_center=c(st["obj_center"]),
                object_radius=c(st["obj_radius"]), contact=c(st["b"]), hand_contact_forces=c(st["hand_forces"]),
                arm_contact_forces=c(st["arm_forces"]), joint_vel=c(st["joint_vel"]), latch=self.latch,
                total=reward, terms=terms)
            reward, terms = reward.copy(), terms.copy()
        reward = np.where(bad, 0.0, reward)
        self.episode_return += reward
        time_outs = (self.t >= self.episode_length()) & ~bad
        pos_err = np.linalg.norm(st["obj_pos"] - fr["object_pos"], axis=1)
        terminated = st["obj_center"][:, 2] < self.cfg.physics.object_drop_height
        if self.cfg.physics.object_deviation_limit > 0.0:
            terminated |= pos_err > self.cfg.physics.object_deviation_limit
        terminated &= ~bad
        done = time_outs | terminated | bad
        obj_vel = np.where(bad[:, None], 0.0, st["obj_vel"])
        self.success_tracker.update(st["obj_pos"], st["obj_quat"], obj_vel[:, :3], obj_vel[:, 3:])
        success = np.zeros(n, dtype=bool)
        conditions = {}
        if done.any():
            last = self.refs.length - 1
            rows = np.arange(n)
            ref_pos, ref_quat = self.refs.object_pos[rows, last], self.refs.object_quat[rows, last]
            if self.success_fn is not None:
                ok = self.success_fn(st["obj_pos"], st["obj_quat"], ref_pos, ref_quat)
            else:
                conditions = self.success_tracker.conditions(st["obj_pos"], st["obj_quat"], obj_vel[:, :3], ref_pos,
                                                             ref_quat)
                ok = np.logical_and.reduce(list(conditions.values()))
            success = np.asarray(ok, dtype=bool) & (time_outs | terminated)
        # the evaluation metrics of this step (OTE, OOE before averaging over the episode), against frame t
        rot_err = self.success_tracker.orientation_error(kernels.quat_to_matrix(_rows(st["obj_quat"])),
                                                         kernels.quat_to_matrix(_rows(fr["object_quat"])))
        ep_ret = np.where(done, self.episode_return, 0.0)
        ids = np.flatnonzero(done)
        self.num_diverged_total += int(bad.sum())
        if ids.size:
            self._reset_ids(ids)
            self._compute_state(self.refs.frame(self.t + 1), ids_only=ids)
        obs = self.observe()
        info = {"time_outs": time_outs, "terminated": terminated, "success": success, "diverged": bad,
                "num_diverged": int(bad.sum()), "warnings": int(np.sum(getattr(self.backend, "last_warnings", 0))),
                "reward_terms": terms, "episode_return": ep_ret, "object_pos_err": np.where(bad, np.nan, pos_err),
                "object_rot_err": np.where(bad, np.nan, rot_err), "conditions": conditions}
        return obs, reward, done, info

    def _reward_masked(self, st, fr, bad):
        """The reward of the good rows only (diverged rows get 0 and keep their latch: they are reset anyway)."""
        n = self.num_envs
        good = np.flatnonzero(~bad)
        reward, terms = np.zeros(n), np.zeros((n, 6))
        if good.size:
            sub = {k: (v[good] if isinstance(v, np.ndarray) and v.shape[:1] == (n,) else v) for k, v in st.items()}
            frs = {k: v[good] for k, v in fr.items()}
            latch = np.ascontiguousarray(self.latch[good])
            r, tm, latch = self.reward_fn.compute(
                object_pos=sub["obj_pos"], object_quat_wxyz=sub["obj_quat"], ref_object_pos=frs["object_pos"],
                ref_object_quat_wxyz=frs["object_quat"], fingertip_pos=sub["tips_world"].reshape(-1, 4, 3),
                ref_fingertip_pos=frs["tips_world"].reshape(-1, 4, 3), wrist_pos=sub["wrist_pos"],
                wrist_quat_wxyz=sub["wrist_quat"], ref_wrist_pos=frs["wrist_pos"],
                ref_wrist_quat_wxyz=frs["wrist_quat"], palm_pos=sub["palm"], object_center=sub["obj_center"],
                object_radius=sub["obj_radius"], contact=sub["b"],
                hand_contact_forces=sub["hand_forces"], arm_contact_forces=sub["arm_forces"],
                joint_vel=sub["joint_vel"], latch=latch)
            reward[good], terms[good] = r, tm
            self.latch[good] = latch
        return reward, terms, self.latch

    def _compute_state(self, fr: dict, ids_only: np.ndarray | None = None) -> dict:
        """Reads the backend, computes every observation block into ``self.obs`` (the rows ids_only, or all)."""
        lay, n = self.layout, self.num_envs
        qpos, qvel = self.backend.qpos(), self.backend.qvel()
        check = qpos.sum(axis=1) + qvel.sum(axis=1)
        finite = bool(np.isfinite(check).all())
        clean = (lambda x: x) if finite else np.nan_to_num  # diverged rows are reset right after; keep them finite
        qpos, qvel = clean(qpos), clean(qvel)
        # the robot's joints, wrist pose, fingertips, palm and wrist angle error in one C++ call (split across the
        # kinematics pool; qpos rows are read in place); fresh arrays, since the observation blocks hold them
        q_arm, q_hand, wrist_pos, wrist_quat = np.empty((n, 7)), np.empty((n, 16)), np.empty((n, 3)), np.empty((n, 4))
        R_w, wrist_rot6d, tips, palm, ang = np.empty((n, 3, 3)), np.empty((n, 6)), np.empty((n, 4, 3)), np.empty((n, 3)), np.empty(n)
        self.kin._model.proprioception(qpos, self._arm_qpos, self._hand_qpos, self._palm_in_wrist, _rows(fr["wrist_quat"]),
                                       q_arm, q_hand, wrist_pos, wrist_quat, R_w, wrist_rot6d, tips, palm, ang)
        tips_world = tips.reshape(n, 12)
        obj_pos = qpos[:, lay.object_qpos_adr[:3]]
        obj_quat = qpos[:, lay.object_qpos_adr[3:]]
        norm = np.linalg.norm(obj_quat, axis=1, keepdims=True)
        obj_quat = np.where(norm > 1e-9, obj_quat / np.maximum(norm, 1e-12), np.array([1.0, 0, 0, 0]))
        R_o = kernels.quat_to_matrix(_rows(obj_quat))
        scale = self.randomizer.params["object_scale"]
        obj_center = obj_pos + R_o @ lay.object_center_offset * scale[:, None]
        sens = self.backend.sensordata()
        if not np.isfinite(sens).all():
            sens = np.nan_to_num(sens)
        forces = lay.forces(sens, lay.zone_force_cols)  # (N, 11, 3)
        arm_forces = lay.forces(sens, lay.arm_force_cols)
        hand_forces = lay.forces(sens, lay.hand_force_cols)
        oc = self.cfg.observation
        mag = np.linalg.norm(forces, axis=2)
        b = (mag > oc.contact_threshold).astype(np.float64)
        f = (forces / np.maximum(oc.force_scale, mag)[..., None]).reshape(n, 33)
        joint_vel = np.concatenate([qvel[:, lay.arm_qvel_adr], qvel[:, lay.hand_qvel_adr]], axis=1)
        obj_vel = qvel[:, lay.object_qvel_adr]
        blocks = assemble_blocks(q_arm, q_hand, wrist_pos, wrist_rot6d, tips_world, ang, self.joint_target, fr)
        p_arm, p_hand, tau = blocks["p_arm"], blocks["p_hand"], blocks["tau_hat"]
        progress = (self.t / self.episode_length())[:, None]
        priv = np.concatenate([obj_pos, obj_quat, obj_vel, fr["object_pos"] - obj_pos, joint_vel, palm,
                               self.latch[:, None].astype(np.float64), progress, self.randomizer.robot_params()], axis=1)
        blocks = {"p_arm": p_arm, "p_hand": p_hand, "b": b, "f": f, "tau_hat": tau,
                  "e": self.randomizer.intrinsics(), "priv": priv}
        if ids_only is None or not self.obs:
            self.obs = blocks
        else:
            for k, v in blocks.items():
                self.obs[k][ids_only] = v[ids_only]
        # histories: shift in the new proprioception; freshly reset instances are filled with it
        cur = np.concatenate([p_arm, p_hand], axis=1)
        if ids_only is None:
            self._head = (self._head + 1) % self._ring.shape[1]
            self._ring[:, self._head] = cur
        fill = getattr(self, "_pending_history_fill", np.zeros(0, np.int64))
        if fill.size:
            self._ring[fill] = cur[fill, None, :]
            self._pending_history_fill = np.zeros(0, np.int64)
        return {"obj_pos": obj_pos, "obj_quat": obj_quat, "tips_world": tips_world, "wrist_pos": wrist_pos,
                "wrist_quat": wrist_quat, "palm": palm, "obj_center": obj_center,
                "obj_radius": lay.object_radius * scale, "b": b, "forces": forces, "arm_forces": arm_forces,
                "hand_forces": hand_forces,
                "joint_vel": joint_vel, "obj_vel": obj_vel, "check": check}

    def history(self) -> np.ndarray:
        """H_full (N, K, 67): the last K [p_arm, p_hand], oldest first (a new array; H_hand = [..., 23:]).
        A freshly reset instance's history repeats its first proprioception."""
        K = self._ring.shape[1]
        return self._ring[:, (self._head + 1 + np.arange(K)) % K]

    def observe(self, history: bool = False) -> dict:
        """The observation blocks (see the module docstring; the environment's own buffers: copy to keep),
        with ``history=True`` also H_full (N, K, 67) and H_hand (N, K, 44) (ordered copies, see history())."""
        out = dict(self.obs)
        if history:
            out["H_full"] = self.history()
            out["H_hand"] = out["H_full"][:, :, 23:]
        return out

    def close(self) -> None:
        self.backend.close()
