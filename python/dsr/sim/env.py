"""The batched dexterous manipulation environment: N instances of one task scene, policy at 20 Hz, physics at
120 Hz (6 substeps), every instance tracking its own reference tau_hat.

One environment, two array worlds: ``DexEnv`` writes the step, the resets, the state and observations, the
terminations and the info dict once; every array operation and kernel goes through its kernel set
(dsr.sim.kernel_set): ``HostKernels`` (NumPy float64 and the C++ kernels, every action representation; the
default) or dsr.sim.device_env.TorchKernels (torch tensors on a device and the torch kernels, ``task_residual``;
``DeviceDexEnv``). Resets, the reference sampler, the domain randomizer and the task's success criterion run on
the host in both.

One policy step, for all instances at once (no Python loop over instances):
1. the kernel set maps the actions u (N, dim) and the reference frame t+1 to the (N, S, nu) controls: action
   representation, quintic interpolation over the policy step (S = 6 samples), arm IK per substep (warm-started
   from the previous substep) and hand IK of every substep (joint-space targets: the quintic in joint space);
2. the controls go to ``backend.step`` (one call for the S substeps);
3. state, contact sensors, observations (Table 8, dsr.sim.observations) and the teacher reward (Table 5) are
   computed from qpos, qvel and sensordata;
4. time-outs, terminations (``terminations``), the success events, and at a step where some instance is done
   the task's success criterion and the automatic reset of those instances (on the host).

Two options act on the object before the grasp (host kernel set only; both off by default): ``sim.push``
displaces the object at a given step, ``sim.requery`` samples a new reference for the object's current pose when
it drifts from the reference's (the reference sampler's ``sample_at``) and splices it in at the current frame
(dsr.sim.requery: the rule and the splice, shared with the deployment runtime).

Frames: world z up; wrist = the hand root frame of docs/conventions.md; fingertips thumb, index, middle, ring.

Observation blocks (``observe()``, (N, .) in the kernel set's dtype: float64 on the host): dsr.sim.observations
(``OBS_DIMS``); b (11): |F_k| > contact_threshold for the zones (distal 4, medial 4, proximal 3); f (33): F_k /
max(force_scale, |F_k|) (dsr.sim.scene.read_contacts' normalization, norm <= 1), F_k the net force on zone k
(world); H_full (K, 67): the last K = 30 [p_arm, p_hand], oldest first; H_hand = H_full[:, :, 23:].
"""
from __future__ import annotations

import copy
from typing import Callable

import numpy as np

from dsr.kernels.arm import ArmKinematics
from dsr.kernels.hand import HandKinematics
from dsr.sim.backend import PhysicsBackend, RolloutBackend
from dsr.sim.config import SimConfig
from dsr.sim.kernel_set import EpisodeStart, HostKernels
from dsr.sim.layout import SceneLayout
from dsr.sim.observations import OBS_DIMS, observation_blocks
from dsr.sim.randomization import DomainRandomizer, turn_com_below_axis
from dsr.sim.start import start_configuration, start_ik
from dsr.sim.reference import ReferenceBank

__all__ = ["DexEnv", "OBS_DIMS", "reward_inputs", "terminations", "step_info"]


def _rows(x):
    return np.ascontiguousarray(x, dtype=np.float64)


def reward_inputs(state: dict, ref_frame: dict) -> dict:
    """The teacher reward's keyword arrays (dsr.kernels.TeacherReward.compute, TorchTeacherReward.compute) from
    the environment's state dict and the step's reference frame, all (N, .) in the world frame: the object pose,
    the fingertips (N, 4, 3), the wrist pose, the palm, the object's bounding sphere, the contact zones (N, 11),
    the hand and arm penalty forces (N, K, 3) and the joint velocities (N, 23), with their references."""
    st, fr = state, ref_frame
    return dict(
        object_pos=st["obj_pos"], object_quat_wxyz=st["obj_quat"], ref_object_pos=fr["object_pos"],
        ref_object_quat_wxyz=fr["object_quat"], fingertip_pos=st["tips_world"].reshape(-1, 4, 3),
        ref_fingertip_pos=fr["tips_world"].reshape(-1, 4, 3), wrist_pos=st["wrist_pos"],
        wrist_quat_wxyz=st["wrist_quat"], ref_wrist_pos=fr["wrist_pos"], ref_wrist_quat_wxyz=fr["wrist_quat"],
        palm_pos=st["palm"], object_center=st["obj_center"], object_radius=st["obj_radius"], contact=st["b"],
        hand_contact_forces=st["hand_forces"], arm_contact_forces=st["arm_forces"], joint_vel=st["joint_vel"])


def terminations(state: dict, ref_frame: dict, t, episode_length, bad, physics, ops):
    """The episode ends of one step, (N,) each: ``time_outs`` (t >= the episode length), ``terminated`` (the
    object's bounding-sphere centre below ``physics.object_drop_height`` [m, world z], or with
    ``physics.object_deviation_limit`` > 0 the object farther than that from the reference [m]), both False on
    ``bad`` (diverged) rows, and ``pos_err`` (N,) the object's distance to the reference frame [m]."""
    time_outs = (t >= episode_length) & ~bad
    pos_err = ops.norm(state["obj_pos"] - ref_frame["object_pos"], axis=1)
    terminated = state["obj_center"][:, 2] < physics.object_drop_height
    if physics.object_deviation_limit > 0.0:
        terminated = terminated | (pos_err > physics.object_deviation_limit)
    terminated = terminated & ~bad
    return time_outs, terminated, pos_err


def step_info(ops, *, time_outs, terminated, success, bad, num_diverged, warnings, terms, episode_return, pos_err,
              rot_err, conditions, any_done) -> dict:
    """The step's info dict (see DexEnv.step); the tracking errors are NaN on diverged rows."""
    nan = float("nan")
    return {"time_outs": time_outs, "terminated": terminated, "success": success, "diverged": bad,
            "num_diverged": num_diverged, "warnings": warnings, "reward_terms": terms,
            "episode_return": episode_return, "object_pos_err": ops.where(bad, nan, pos_err),
            "object_rot_err": ops.where(bad, nan, rot_err), "conditions": conditions, "any_done": any_done}


class DexEnv:
    """Batched environment of ``cfg.num_envs`` instances.

    Args:
        cfg: the SimConfig (task, action representation, randomization, ...).
        references: the initial references, (N, T, 93) or a list of N (T_i, 93) arrays (dsr.data.features layout).
        model, index: a compiled scene and its SceneIndex (None: ``dsr.sim.scene.build_scene(cfg.task)``).
        reference_sampler: optional callable(env_ids (M,), rng) -> M references, called at every automatic reset
            (None: an instance keeps its reference).
        success_fn: optional callable(object_pos, object_quat, ref_object_pos, ref_object_quat) -> (N,) bool
            replacing the task's criterion (None: dsr.tasks.success.SuccessTracker with the task's config).
        backend: a PhysicsBackend (None: a RolloutBackend on the scene).
        description: the robot description (None: dsr.robot.description.load_description()).
        kernels: the kernel set factory, callable(env) -> kernel set (None: HostKernels; DeviceDexEnv passes
            dsr.sim.device_env.TorchKernels).

    The host side (NumPy, public): ``model`` (a copy with the physics timestep), ``index``, ``layout``,
    ``backend``, ``description``, ``arm`` / ``hand`` (the C++ kinematics; start poses), ``q_home``, ``q_start``
    (the start IK's warm start, dsr.sim.start), ``refs`` (ReferenceBank), ``randomizer``, ``rng``,
    ``reference_sampler``, ``success_fn``, ``task_config``,
    ``success_tracker``. The step state, in the kernel set's namespace (``ops``; ``device``, ``dtype``): ``t`` (N,)
    int64, ``latch`` (N,) uint8, ``episode_return`` (N,), ``joint_target`` (N, 23), ``arm_warm`` (N, 7), ``ctrl``
    (N, S, nu), ``obs`` (the blocks), ``num_diverged_total``. ``phys`` is the backend as the kernel set sees it.
    """

    def __init__(self, cfg: SimConfig, references, model=None, index=None, reference_sampler: Callable | None = None,
                 success_fn: Callable | None = None, backend: PhysicsBackend | None = None, description=None,
                 kernels: Callable | None = None):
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
        self.backend.set_sensor_reading(cfg.observation.contact_reading)
        from dsr.robot.description import load_description

        self.description = desc = load_description() if description is None else description
        self.arm = ArmKinematics.wrist(desc, (lay.base_pos, lay.base_quat))
        self.hand = HandKinematics.from_description(desc)
        self.q_home = np.asarray(desc.arm.q_home, dtype=np.float64)
        from dsr.tasks import load_task_config
        from dsr.tasks.success import SuccessTracker

        self.task_config = load_task_config(cfg.task)
        self.q_start = start_configuration(self.arm, self.q_home, self.task_config.arm_start_near)
        self.randomizer = DomainRandomizer(cfg.randomization, self.model, lay, n)
        self.rng = np.random.default_rng(cfg.seed)
        self.refs = ReferenceBank(n, keep_features=cfg.requery.enabled)
        self.reference_sampler = reference_sampler
        self.success_fn = success_fn
        self.success_tracker = SuccessTracker(self.task_config, n)
        self.qpos0 = np.array(self.model.qpos0)
        # the kernel seam: every array below lives in its namespace
        self.kernels = k = (kernels or HostKernels)(self)
        self.ops = ops = k.ops
        self.device, self.dtype = k.device, ops.dtype
        self.phys = k.phys
        self.num_actions = k.num_actions
        self.t = ops.zeros(n, "int64")
        self.latch = ops.zeros(n, "uint8")
        self.episode_return = ops.zeros(n)
        self.joint_target = ops.zeros((n, 23))  # last commanded joint targets (arm 7, hand 16)
        self.arm_warm = ops.zeros((n, 7))
        self.ctrl = ops.zeros((n, self.substeps, self.model.nu))
        self._ring = ops.zeros((n, cfg.observation.history, 67))  # proprioception history, a ring buffer
        self._head = 0  # ring row of the newest entry
        self._pending_fill = np.zeros(0, np.int64)  # instances whose history is filled at the next state
        self.num_diverged_total = ops.count(ops.zeros(n, "bool"))
        self._check_object_options(k)
        self.requeries = np.zeros(n, np.int64)  # re-queries of each instance's current episode
        self.rest_end = np.zeros(n, np.int64)  # last frame at which each reference's object rests (requery)
        self._rest_from = np.zeros(n, np.int64)  # the frame it rests from: 0, or the last re-query's
        self._push_rng = np.random.default_rng([cfg.seed, 1])  # the same pushes with and without re-query
        self._requery_rng = np.random.default_rng([cfg.seed, 2])  # and the same resets
        self.obs: dict = {}
        self.refs.assign(np.arange(n), references)
        self._start(np.arange(n), sample_reference=False)
        self._observe_state(k.frame(self.t + 1))

    # -- public API ------------------------------------------------------------------------------------------
    @property
    def reward_fn(self):
        """The teacher reward in use (its ``params``: a dsr.kernels.RewardParams)."""
        return self.kernels.reward_fn

    def set_reward_params(self, params) -> None:
        """The teacher reward's weights and scales from now on (a dsr.kernels.RewardParams; curricula)."""
        self.kernels.set_reward_params(params)

    def episode_length(self):
        """(N,) int64 policy steps of each instance's episode."""
        return self.kernels.episode_length()

    def reset(self, env_ids=None, references=None) -> dict:
        """Resets env_ids (None: all; indices, host or device) -- with references (M, T, 93) or a list of M
        (T_i, 93) arrays if given -- and returns observe()."""
        ids = self.ops.host_ids(env_ids, self.num_envs)
        if references is not None:
            self.refs.assign(ids, references)
        self._start(ids, sample_reference=references is None)
        self._observe_state(self.kernels.frame(self.t + 1))
        return self.observe()

    def step(self, actions) -> tuple[dict, object, object, dict]:
        """actions (N, dim) in [-1, 1] -> (obs, reward (N,), done (N,) bool, info).

        Done instances are reset automatically; ``obs`` (``observe()``, without the histories: ``history()``)
        is the first observation of their new episode. info:
        time_outs, terminated, success (at the instances' termination, else False), diverged (N,) bool,
        num_diverged, warnings, reward_terms (N, 6), episode_return (of the done ones, else 0), object_pos_err (m)
        and object_rot_err (rad; symmetric objects: the symmetry axes' angle) against the reference frame of this
        step (N,) (NaN for diverged instances), conditions: each condition of the task's criterion (N,) bool
        NumPy (dsr.tasks.success), at the steps where some instance is done and the task's criterion is in use,
        else {}, and any_done (a Python bool). The arrays are in the kernel set's namespace, except
        ``warnings`` (the backend's count, an int) and ``conditions``; ``num_diverged`` is an int on the host and
        a 0-d tensor on a device.

        Raises:
            ValueError: naming ``actions`` for a wrong shape (or, on a device, a non-real dtype); non-finite
                components count as 0.
        """
        k, ops, n = self.kernels, self.ops, self.num_envs
        u = k.actions(actions)
        pushed = self._push()
        t1 = self.t + 1
        fr = k.frame(t1)
        self.arm_warm = k.controls(u, fr, t1, self.ctrl, self.arm_warm, self.joint_target)
        self.joint_target[:, :7] = self.ctrl[:, -1, k.act_arm]  # the targets sent: the last substep's
        self.joint_target[:, 7:] = self.ctrl[:, -1, k.act_hand]
        self.phys.set_controls(self.ctrl)
        self.phys.step(self.substeps)
        self.t += 1
        diverged = self.phys.diverged()
        st = self._observe_state(fr)
        bad = diverged | ~ops.isfinite(st["check"])
        reward, terms, self.latch = k.reward(reward_inputs(st, fr), self.latch, bad)
        self.episode_return += reward
        time_outs, terminated, pos_err = terminations(st, fr, self.t, k.episode_length(), bad, self.cfg.physics, ops)
        done = time_outs | terminated | bad
        obj_vel = ops.where(bad[:, None], 0.0, st["obj_vel"])
        R_obj = k.quat_to_matrix(st["obj_quat"])
        k.update_events(st["obj_pos"], st["obj_quat"], R_obj, obj_vel)
        # the evaluation metrics of this step (OTE, OOE before averaging over the episode), against frame t
        rot_err = k.orientation_error(R_obj, k.quat_to_matrix(fr["object_quat"]))
        ep_ret = ops.where(done, self.episode_return, 0.0)
        num_bad = ops.count(bad)
        self.num_diverged_total += num_bad
        success = ops.zeros(n, "bool")
        conditions: dict = {}
        requeried = self._requery(st, pos_err, rot_err, done)
        episode_requeries = self.requeries.copy()
        any_done = ops.any(done)  # on a device the step's one read; success and resets go through the host
        if any_done:
            success, conditions = self._success(st, obj_vel, time_outs | terminated)
            ids = np.flatnonzero(ops.to_host(done))
            self._start(ids)
            self._observe_state(k.frame(self.t + 1), ids=ids)
        if requeried.size:  # their observation shows the new reference's frame t (the object's part changes)
            self._observe_state(k.frame(self.t), ids=requeried)
        info = step_info(ops, time_outs=time_outs, terminated=terminated, success=success, bad=bad,
                         num_diverged=num_bad, warnings=int(np.sum(getattr(self.backend, "last_warnings", 0))),
                         terms=terms, episode_return=ep_ret, pos_err=pos_err, rot_err=rot_err,
                         conditions=conditions, any_done=any_done)
        info["requeries"] = ops.from_host(episode_requeries)
        info["pushed"] = ops.from_host(pushed)
        return self.observe(), reward, done, info

    def history(self):
        """H_full (N, K, 67): the last K [p_arm, p_hand], oldest first (a new array; H_hand = [..., 23:]).
        A freshly reset instance's history repeats its first proprioception."""
        K = self._ring.shape[1]
        return self._ring[:, (self._head + 1 + self.ops.arange(K)) % K]

    def observe(self, history: bool = False) -> dict:
        """The observation blocks (OBS_DIMS; the environment's own buffers: copy to keep), with
        ``history=True`` also H_full (N, K, 67) and H_hand (N, K, 44) (ordered copies, see history())."""
        out = dict(self.obs)
        if history:
            out["H_full"] = self.history()
            out["H_hand"] = out["H_full"][:, :, 23:]
        return out

    def close(self) -> None:
        self.backend.close()

    # -- episodes (host) ---------------------------------------------------------------------------------------
    def _start(self, ids: np.ndarray, sample_reference: bool = True) -> None:
        """Starts the episodes of ids (M,) int64: references (sampled when ``sample_reference`` and a sampler is
        set), randomization, the start pose (the IK of the reference's frame 0 from ``q_start``, the object at its
        reference pose, at rest) on the host and in the backend, then the step state of those rows."""
        ids = np.asarray(ids, dtype=np.int64).reshape(-1)
        if ids.size == 0:
            return
        if sample_reference and self.reference_sampler is not None:
            self.refs.assign(ids, self.reference_sampler(ids, self.rng))
        self.requeries[ids] = 0
        self._rest_from[ids] = 0
        if self._object_options:
            self._update_rest_end(ids)
        self.randomizer.randomize(self.backend, ids, self.rng)
        m, refs, lay = ids.size, self.refs, self.layout
        wrist_pos, wrist_quat = refs.wrist_pos[ids, 0], refs.wrist_quat[ids, 0]
        tips = refs.tips_wrist[ids, 0]
        arm_q = start_ik(self.arm, self.q_start, self.q_home, _rows(wrist_pos), _rows(wrist_quat))
        hand_q, _ = self.hand.ik(_rows(tips.reshape(m, 4, 3)))
        qpos = np.repeat(self.qpos0[None], m, axis=0)
        qpos[:, lay.arm_qpos_adr] = arm_q
        qpos[:, lay.hand_qpos_adr] = hand_q
        qpos[:, lay.object_qpos_adr[:3]] = refs.object_pos[ids, 0]
        qpos[:, lay.object_qpos_adr[3:]] = refs.object_quat[ids, 0]
        axis = self.task_config.symmetry_axis
        if axis is not None and self.cfg.randomization.enabled and self.cfg.randomization.rest_symmetric_objects:
            qpos[:, lay.object_qpos_adr[3:]] = turn_com_below_axis(refs.object_quat[ids, 0],
                                                                  self.randomizer.object_com(ids), axis)
        self.backend.reset(ids, qpos, np.zeros((m, self.model.nv)))
        mask = np.zeros(self.num_envs, dtype=bool)
        mask[ids] = True
        rest_z = np.zeros(self.num_envs)
        rest_z[ids] = refs.object_pos[ids, 0, 2]
        self.success_tracker.reset(mask, rest_z)
        ops = self.ops
        rows = ops.rows(ids)
        self.t[rows] = 0
        self.latch[rows] = 0
        self.episode_return[rows] = 0.0
        self.joint_target[rows] = ops.asarray(np.concatenate([arm_q, hand_q], axis=1))
        self.arm_warm[rows] = ops.asarray(arm_q)
        self.kernels.start(EpisodeStart(ids, arm_q, hand_q, wrist_pos, wrist_quat, tips), rows)
        self._pending_fill = np.union1d(self._pending_fill, ids)

    # -- the object before the grasp: push and re-query (host) ---------------------------------------------------
    def _check_object_options(self, kernels) -> None:
        """``sim.push`` / ``sim.requery`` need the host kernel set; re-query a sampler with ``sample_at``."""
        cfg = self.cfg
        self._object_options = cfg.requery.enabled or cfg.push.distance_m > 0
        if self._object_options and not isinstance(kernels, HostKernels):
            key = "sim.requery.enabled" if cfg.requery.enabled else "sim.push.distance_m"
            raise ValueError(f"{key}: supported by DexEnv's host kernel set only, not {type(kernels).__name__}")
        if cfg.requery.enabled and not hasattr(self.reference_sampler, "sample_at"):
            raise ValueError("sim.requery.enabled: the reference sampler "
                             f"({type(self.reference_sampler).__name__}) cannot sample for a given object pose; "
                             "re-query needs one with sample_at (references.source bank or prior)")

    def _update_rest_end(self, ids: np.ndarray) -> None:
        """``rest_end`` of the references of ids (M,): the last frame at which their object rests at its pose
        of frame ``_rest_from`` (the episode's start or the last re-query's splice)."""
        from dsr.sim.requery import rest_end

        r = self.refs
        m, T = ids.size, r.max_len
        R = self.kernels.quat_to_matrix(np.ascontiguousarray(r.object_quat[ids].reshape(m * T, 4)))
        self.rest_end[ids] = rest_end(self.cfg.requery, r.object_pos[ids], R.reshape(m, T, 3, 3), r.length[ids],
                                      self._rest_from[ids])

    def before_grasp(self) -> np.ndarray:
        """(N,) bool: the current frame t is before the grasp, the reference's object resting for at least
        ``sim.requery.lead_steps`` more frames (dsr.sim.requery.before_grasp) -- where pushes act and
        re-queries trigger."""
        from dsr.sim.requery import before_grasp

        return before_grasp(self.cfg.requery, self.t, self.rest_end)

    def _push(self) -> np.ndarray:
        """``sim.push``: the instances at step ``push.step`` before the grasp get their object displaced by
        ``push.distance_m`` in a random horizontal direction (world xy); returns (N,) bool, who was pushed."""
        p, n = self.cfg.push, self.num_envs
        pushed = np.zeros(n, dtype=bool)
        if p.distance_m <= 0:
            return pushed
        ids = np.flatnonzero((self.t == p.step) & self.before_grasp())
        if ids.size == 0:
            return pushed
        phi = self._push_rng.uniform(0.0, 2.0 * np.pi, ids.size)
        qpos, qvel = np.array(self.backend.qpos()[ids]), np.array(self.backend.qvel()[ids])
        xy = self.layout.object_qpos_adr[:2]
        qpos[:, xy] += p.distance_m * np.stack([np.cos(phi), np.sin(phi)], axis=1)
        self.backend.reset(ids, qpos, qvel)
        pushed[ids] = True
        return pushed

    def _requery(self, st: dict, pos_err, rot_err, done) -> np.ndarray:
        """``sim.requery`` at the end of a step: the instances (not done) whose object drifted from the
        reference's object of the current frame before the grasp (dsr.sim.requery.requery_mask) get a new
        reference sampled for their object's current pose, spliced in at the current frame t (the clock runs
        on). Returns their ids (M,) int64."""
        from dsr.sim.requery import pose_features, requery_mask, splice_reference

        rq = self.cfg.requery
        if not rq.enabled:
            return np.zeros(0, np.int64)
        due = requery_mask(rq, pos_err, rot_err, self.t, self.rest_end, self.requeries)
        ids = np.flatnonzero(due & ~np.asarray(done))
        if ids.size == 0:
            return ids
        o0 = pose_features(st["obj_pos"][ids], st["obj_quat"][ids])
        new = np.asarray(self.reference_sampler.sample_at(o0, self._requery_rng), dtype=np.float64)
        self.refs.assign(ids, splice_reference(rq, self.refs.features[ids], new, self.t[ids]))
        self._rest_from[ids] = self.t[ids]
        self._update_rest_end(ids)
        self.kernels.references_changed(ids)
        self.requeries[ids] += 1
        return ids

    def _success(self, st: dict, obj_vel, ended):
        """The task's success criterion on the host at a step where some instance is done: (success (N,) bool
        in the namespace, True where an episode ended (``ended``) with the criterion met; conditions)."""
        h, n = self.ops.to_host, self.num_envs
        obj_pos, obj_quat = h(st["obj_pos"]), h(st["obj_quat"])
        last, rows = self.refs.length - 1, np.arange(n)
        ref_pos, ref_quat = self.refs.object_pos[rows, last], self.refs.object_quat[rows, last]
        conditions = {}
        if self.success_fn is not None:
            ok = self.success_fn(obj_pos, obj_quat, ref_pos, ref_quat)
        else:
            self.kernels.sync_events()
            conditions = self.success_tracker.conditions(obj_pos, obj_quat, h(obj_vel)[:, :3], ref_pos, ref_quat)
            ok = np.logical_and.reduce(list(conditions.values()))
        return self.ops.from_host(np.asarray(ok, dtype=bool) & h(ended)), conditions

    # -- state and observations ----------------------------------------------------------------------------------
    def _observe_state(self, fr: dict, ids: np.ndarray | None = None) -> dict:
        """Reads the backend and computes every observation block into ``self.obs`` (the rows ids (M,) host int64,
        or all) and the history; returns the state dict ((N, .) arrays, world frame) the reward, the terminations
        and the success criterion read."""
        k, ops = self.kernels, self.ops
        if hasattr(k, "observe_state"):  # a kernel set's own fused state and blocks (dsr.sim.warp_kernel_set)
            st, blocks = k.observe_state(fr, self.joint_target, self.latch, self.t)
        else:
            st, blocks = self._state_and_blocks(fr)
        if ids is None or not self.obs:
            self.obs = blocks
        else:
            rows = ops.rows(ids)
            for key, v in blocks.items():
                self.obs[key][rows] = v[rows]
        # histories: shift in the current proprioception; freshly started instances are filled with it
        cur = ops.cat([blocks["p_arm"], blocks["p_hand"]])
        if ids is None:
            self._head = (self._head + 1) % self._ring.shape[1]
            self._ring[:, self._head] = cur
        if self._pending_fill.size:
            rows = ops.rows(self._pending_fill)
            self._ring[rows] = cur[rows, None, :]
            self._pending_fill = np.zeros(0, np.int64)
        return st

    def _state_and_blocks(self, fr: dict) -> tuple[dict, dict]:
        """The state dict (see _observe_state) and every observation block of all rows, from the backend's state
        through the kernel set's ops and kernels."""
        k, ops, lay, oc, n = self.kernels, self.ops, self.layout, self.cfg.observation, self.num_envs
        a = k.adr
        qpos, qvel = self.phys.qpos(), self.phys.qvel()
        check = qpos.sum(1) + qvel.sum(1)
        # diverged rows are reset right after; keep them finite
        qpos, qvel = ops.clean(qpos, check), ops.clean(qvel, check)
        st = k.proprioception(qpos, fr["wrist_quat"])
        obj_pos = qpos[:, a.obj_pos]
        obj_quat = qpos[:, a.obj_quat]
        norm = ops.norm(obj_quat, axis=1, keepdims=True)
        obj_quat = ops.where(norm > 1e-9, obj_quat / ops.clamp_min(norm, 1e-12), a.identity_quat)
        R_o = k.quat_to_matrix(obj_quat)
        scale = k.object_scale()
        obj_center = obj_pos + ops.rotate(R_o, a.center_offset) * scale[:, None]
        sens = ops.clean(self.phys.sensordata())
        forces, arm_forces, hand_forces = -sens[:, a.zone_cols], -sens[:, a.arm_force_cols], -sens[:, a.hand_force_cols]
        mag = ops.norm(forces, axis=2)
        b = ops.to_float(mag > oc.contact_threshold)
        f = (forces / ops.clamp_min(mag, oc.force_scale)[..., None]).reshape(n, 33)
        joint_vel = ops.cat([qvel[:, a.arm_qvel], qvel[:, a.hand_qvel]])
        st.update(obj_pos=obj_pos, obj_quat=obj_quat, obj_vel=qvel[:, a.obj_qvel], obj_center=obj_center,
                  obj_radius=lay.object_radius * scale, b=b, f=f, forces=forces, arm_forces=arm_forces,
                  hand_forces=hand_forces, joint_vel=joint_vel, check=check)
        blocks = observation_blocks(ops, st, fr, self.joint_target, self.latch, k.progress(self.t), k.intrinsics(),
                                    k.robot_params())
        return st, blocks
