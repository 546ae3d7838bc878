"""The 20 Hz policy runtime: reference, histories, policy, action representation -> task-space targets.

``PolicyRuntime.start`` queries the reference provider at the episode start (with a ``requery`` config, again
when the object drifts from the reference before the grasp: the training environment's rule and splice,
dsr.sim.requery), ``step`` builds the deployable observation (dsr.deploy.policy.DEPLOY_INPUTS,
with dsr.sim.observations.proprioception_blocks: the training environment's own function), keeps the 30-step
history H_full, runs the policy, rejects non-finite or out-of-range outputs, and maps the action through the
training environment's action representation (dsr.sim.actions, ``task_residual`` by default) to the task-space
targets of the next policy step.

Reference timing mirrors dsr.sim.env.DexEnv: at step t the observation shows reference frame max(t, 1) and the
action targets frame t + 1; the episode lasts max(T - 1, 1) steps.
"""
from __future__ import annotations

import abc
import logging

import numpy as np

from dsr import kernels
from dsr.deploy.policy import DeployablePolicy
from dsr.kernels.arm import ArmKinematics
from dsr.kernels.hand import HandKinematics
from dsr.sim.actions import ReferenceFrame, make_action
from dsr.sim.config import ActionConfig
from dsr.kernels.batched_kinematics import BatchedKinematics
from dsr.sim.observations import proprioception_blocks
from dsr.sim.reference import ReferenceBank
from dsr.sim.start import start_configuration, start_ik

__all__ = ["ReferenceProvider", "FixedReference", "PriorReference", "SamplerReference", "PolicyRuntime",
           "TASK_SPACE_REPRESENTATIONS", "pose_to_matrix", "output_problem"]

log = logging.getLogger("dsr.deploy.runtime")

TASK_SPACE_REPRESENTATIONS = ("task_residual", "task_absolute", "kinematic_retargeting")


def output_problem(u: np.ndarray, num_actions: int, max_abs_output: float) -> str | None:
    """Why a policy output u must be rejected (wrong shape, non-finite, |u| > max_abs_output), or None: then it
    is used, saturated to [-1, 1] as the training environment does."""
    if u.shape != (num_actions,):
        return f"shape {u.shape}, expected ({num_actions},)"
    if not np.all(np.isfinite(u)):
        return "non-finite output"
    if np.any(np.abs(u) > max_abs_output):
        return f"output far outside [-1, 1] (max |u| = {np.max(np.abs(u)):.3g} > {max_abs_output})"
    return None


def pose_to_matrix(pose) -> np.ndarray:
    """pose (7,) [position m, quaternion wxyz] -> T (4, 4)."""
    pose = np.asarray(pose, dtype=np.float64)
    if pose.shape != (7,) or not np.all(np.isfinite(pose)):
        raise ValueError(f"object_pose: expected a finite (7,) [position, quat wxyz], got shape {pose.shape}")
    T = np.eye(4)
    T[:3, :3] = kernels.quat_to_matrix(np.ascontiguousarray(pose[3:] / np.linalg.norm(pose[3:])))
    T[:3, 3] = pose[:3]
    return T


class ReferenceProvider(abc.ABC):
    """Gives the reference tau_hat (T, 93) (dsr.data.features layout, one frame per policy step, its first
    object pose the given one) for the object's current pose: at the episode start, and at a re-query."""

    @abc.abstractmethod
    def reference(self, T_object_to_world: np.ndarray) -> np.ndarray:
        """T_object_to_world (4, 4) -> (T, 93) float64."""


class FixedReference(ReferenceProvider):
    """Always the same array (a bank row, a demonstration), whatever the object pose."""

    def __init__(self, features):
        self.features = np.asarray(features, dtype=np.float64)
        if self.features.ndim != 2 or self.features.shape[1] != 93 or not np.all(np.isfinite(self.features)):
            raise ValueError(f"features: expected a finite (T, 93) array, got {self.features.shape}")

    def reference(self, T_object_to_world):
        return self.features


class PriorReference(ReferenceProvider):
    """A trained prior (dsr.prior.api.Prior) sampled for the task text at the object's pose, resampled from the
    prior's frame rate to the policy rate (``policy_dt``) and refined as the training environment's references
    are (dsr.references.filters.ReferenceRefiner: the first object pose set to the pose asked for; with
    ``anchor_radius`` [m] the re-anchoring, which a re-query's before-grasp rule needs); each query uses the
    next seed."""

    def __init__(self, prior, task_text: str, seed: int = 0, steps: int | None = None, policy_dt: float = 0.05,
                 anchor_radius: float | None = None):
        from dsr.references.filters import ReferenceRefiner

        self.prior, self.task_text, self.seed, self.steps = prior, task_text, int(seed), steps
        self.policy_dt = float(policy_dt)
        self.refiner = ReferenceRefiner(self.policy_dt, anchor_radius=anchor_radius)
        self.queries = 0

    def reference(self, T_object_to_world):
        from dsr.prior.api import o0_from_pose
        from dsr.references.samplers import to_policy_rate

        T = np.asarray(T_object_to_world, dtype=np.float64).reshape(1, 4, 4)
        x = self.prior.sample(self.task_text, T, seed=self.seed + self.queries, steps=self.steps)
        self.queries += 1
        x = to_policy_rate(np.asarray(x, dtype=np.float64), self.prior.fps(self.task_text), self.policy_dt)
        return self.refiner(x, o0_from_pose(T))[0][0]


class SamplerReference(ReferenceProvider):
    """A training reference sampler that samples for given object poses (``sample_at``:
    dsr.references.samplers.BankSampler, PriorSampler), so that the runtime re-queries the environment's own
    reference source."""

    def __init__(self, sampler, seed: int = 0):
        if not hasattr(sampler, "sample_at"):
            raise ValueError(f"sampler: {type(sampler).__name__} cannot sample for a given object pose (sample_at)")
        self.sampler, self.rng = sampler, np.random.default_rng(seed)

    def reference(self, T_object_to_world):
        from dsr.prior.api import o0_from_pose

        T = np.asarray(T_object_to_world, dtype=np.float64).reshape(1, 4, 4)
        return np.asarray(self.sampler.sample_at(o0_from_pose(T), self.rng)[0], dtype=np.float64)


class PolicyRuntime:
    """One robot's 20 Hz loop body.

    Args:
        policy: a DeployablePolicy; provider: a ReferenceProvider.
        arm: ``ArmKinematics.wrist`` with the robot's base pose (default: the description, base at the origin,
            as in the task scenes); hand: HandKinematics (default: the description).
        action: the ActionConfig (``task_residual`` by default; a task-space representation).
        history: K = 30; dt: the policy period [s].
        safety: optional SafetyLayer, where rejected and clamped outputs are counted too.
        max_abs_output: a finite output with |u| <= this is saturated to [-1, 1] (as the training environment
            clips it) and counted; a larger one is rejected (a policy that far off its training range);
            None: MAX_ABS_OUTPUT.
        requery: a dsr.sim.config.RequeryConfig: with ``enabled``, the provider is asked again when the object
            drifts from the reference before the grasp, and the new reference is spliced in at the current frame
            (the training environment's ``sim.requery``; the orientation drift is the full rotation angle);
            None: the reference of the start, for the whole episode. ``requeries`` counts them per episode.
        start_near: the task's ``arm_start_near`` (dsr.tasks.config), the branch of the start configuration the
            policy was trained from; None: the one solved from q_home.
    """

    #: a trained PPO actor's raw mean saturates well past +/-1 (the shipped bowl student: |u| = 5.5 at its first
    #: step), which the training environment clips; only a far larger output means a broken policy or export
    MAX_ABS_OUTPUT = 1.0e3

    def __init__(self, policy: DeployablePolicy, provider: ReferenceProvider, arm: ArmKinematics | None = None,
                 hand: HandKinematics | None = None, action: ActionConfig | None = None, history: int = 30,
                 dt: float = 0.05, safety=None, desc=None, max_abs_output: float | None = None, requery=None,
                 start_near=None):
        from dsr.robot.description import load_description

        desc = load_description() if desc is None else desc
        self.policy, self.provider = policy, provider
        self.arm = arm or ArmKinematics.wrist(desc)
        self.hand = hand or HandKinematics.from_description(desc)
        self.kin = BatchedKinematics(self.arm, self.hand, num_threads=1)  # the environment's fused kinematics
        self.q_home = np.asarray(desc.arm.q_home, dtype=np.float64)
        # the environment's start IK warm start
        self.q_start = start_configuration(self.arm, self.q_home, start_near)
        self.action_cfg = action or ActionConfig()
        if self.action_cfg.representation not in TASK_SPACE_REPRESENTATIONS:
            raise ValueError(f"action.representation: {self.action_cfg.representation!r} is not streamed in task "
                             f"space; deploy supports {TASK_SPACE_REPRESENTATIONS}")
        self.dt, self.history_len, self.safety = float(dt), int(history), safety
        max_abs_output = self.MAX_ABS_OUTPUT if max_abs_output is None else max_abs_output
        if not max_abs_output >= 1.0:
            raise ValueError(f"max_abs_output: expected >= 1, got {max_abs_output}")
        self.max_abs_output = float(max_abs_output)
        self.action = make_action(self.action_cfg, 1, (self.arm.q_min, self.arm.q_max),
                                  (self.hand.q_min, self.hand.q_max), self.dt)
        if policy.num_actions != self.action.dim:
            raise ValueError(f"policy: outputs {policy.num_actions} actions, {self.action_cfg.representation} "
                             f"expects {self.action.dim}")
        from dsr.sim.config import RequeryConfig

        self.requery = requery if requery is not None else RequeryConfig()
        self.refs = ReferenceBank(1, keep_features=True)
        self.rest_end = 0  # the last frame at which the reference's object rests (dsr.sim.requery)
        self._rest_from = 0  # the frame it rests from: 0, or the last re-query's
        self.requeries = 0
        self.t = 0
        self.rejected = 0
        self.clamped = 0
        self._ring = np.zeros((self.history_len, 67))
        self._filled = False
        self.last_obs: dict | None = None

    # -- episode ---------------------------------------------------------------------------------------------
    def start(self, object_pose) -> dict:
        """Queries the reference for the object pose (7,) [position, quat wxyz] and starts the episode.

        Returns the start: ``q`` (23,) the IK of frame 0 (the arm from q_start as in the environment,
        dsr.sim.start; the hand from the fingertips) and frame 0's ``wrist_pos`` (3,), ``wrist_quat`` (4,),
        ``tips_wrist`` (12,) -- where move-to-start must bring the robot.
        """
        self.refs.assign([0], [self.provider.reference(pose_to_matrix(object_pose))])
        self._rest_from = 0
        self._update_rest_end()
        self.t = 0
        self.requeries = 0
        self.rejected = 0
        self._filled = False
        self.policy.reset()
        fr = self.refs.frame(np.zeros(1, np.int64))
        arm_q = start_ik(self.arm, self.q_start, self.q_home, fr["wrist_pos"], fr["wrist_quat"])
        hand_q, _ = self.hand.ik(fr["tips_wrist"].reshape(1, 4, 3))
        self.action.reset([0], ReferenceFrame(fr["wrist_pos"], fr["wrist_quat"], fr["tips_wrist"], arm_q, hand_q),
                          arm_q, hand_q)
        return {"q": np.concatenate([arm_q[0], hand_q[0]]), "wrist_pos": fr["wrist_pos"][0],
                "wrist_quat": fr["wrist_quat"][0], "tips_wrist": fr["tips_wrist"][0]}

    @property
    def episode_length(self) -> int:
        """Policy steps of the episode: max(T - 1, 1)."""
        return max(int(self.refs.length[0]) - 1, 1)

    @property
    def done(self) -> bool:
        return self.t >= self.episode_length

    def final_object_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """The reference's last object position (3,) and quaternion (4,) (the success criterion's target)."""
        last = int(self.refs.length[0]) - 1
        return self.refs.object_pos[0, last].copy(), self.refs.object_quat[0, last].copy()

    def _update_rest_end(self) -> None:
        from dsr.sim.requery import features_rest_end

        x = self.refs.features[:, :int(self.refs.length[0])]
        self.rest_end = int(features_rest_end(self.requery, x, np.array([self._rest_from]))[0])

    def maybe_requery(self, object_pose) -> bool:
        """The re-query of the current frame t for the measured object pose (7,) [position, quat wxyz]: when the
        rule of dsr.sim.requery.requery_mask holds (before the grasp, drift above the thresholds), the
        provider's reference for the pose is spliced in at frame t (splice_reference: the wrist and fingertip
        reference continuous at t, the clock running on). Returns whether it re-queried."""
        from dsr.sim.requery import requery_mask, rotation_angle, splice_reference

        if not self.requery.enabled or self.t < 1:
            return False
        pose = np.asarray(object_pose, dtype=np.float64).reshape(7)
        T_obj = pose_to_matrix(pose)
        fr = self.refs.frame(np.array([self.t]))
        pos_err = np.linalg.norm(pose[:3] - fr["object_pos"][0])
        R_ref = kernels.quat_to_matrix(np.ascontiguousarray(fr["object_quat"]))[0]
        rot_err = rotation_angle(R_ref, T_obj[:3, :3])
        due = requery_mask(self.requery, np.array([pos_err]), np.array([rot_err]), np.array([self.t]),
                           np.array([self.rest_end]), np.array([self.requeries]))
        if not due[0]:
            return False
        new = np.asarray(self.provider.reference(T_obj), dtype=np.float64)[None]
        self.refs.assign([0], splice_reference(self.requery, self.refs.features[:1], new, np.array([self.t])))
        self._rest_from = self.t
        self._update_rest_end()
        self.requeries += 1
        return True

    def observe(self, q_arm, q_hand, joint_target, object_pose) -> dict:
        """The deployable observation (DEPLOY_INPUTS) at the current step; pushes it into the history."""
        fr = self.refs.frame(np.array([max(self.t, 1)]))
        jt = np.asarray(joint_target, dtype=np.float64).reshape(1, 23)
        pro = proprioception_blocks(self.kin, np.reshape(q_arm, (1, 7)), np.reshape(q_hand, (1, 16)), jt, fr)
        cur = np.concatenate([pro["p_arm"][0], pro["p_hand"][0]])
        if not self._filled:
            self._ring[:] = cur
            self._filled = True
        else:
            self._ring[:-1] = self._ring[1:]
            self._ring[-1] = cur
        obs = {"p_arm": pro["p_arm"][0], "p_hand": pro["p_hand"][0], "tau_hat": pro["tau_hat"][0],
               "H_full": self._ring.copy(), "object_pose": np.asarray(object_pose, dtype=np.float64).reshape(7)}
        self.last_obs = obs
        return obs

    def step(self, q_arm, q_hand, joint_target, object_pose):
        """One policy step from the measured q_arm (7,), q_hand (16,), the last joint command (23,) and the
        object pose (7,): the task-space targets (wrist_pos (3,), wrist_quat (4,), tips_wrist (12,)) of the next
        step, or None when the policy output was rejected (non-finite, wrong shape, |u| > max_abs_output): the caller
        then holds the last safe command and stops smoothly; the reference time does not advance. With
        ``requery`` enabled, ``maybe_requery`` runs first (the object pose measured at the current frame t)."""
        self.maybe_requery(object_pose)
        obs = self.observe(q_arm, q_hand, joint_target, object_pose)
        u = np.asarray(self.policy.act(obs), dtype=np.float64)
        reason = output_problem(u, self.action.dim, self.max_abs_output)
        if reason is None and np.any(np.abs(u) > 1.0):
            # saturated like in training (the environment clips actions to [-1, 1]; a Gaussian policy's mean may
            # exceed 1): clamped below, and counted
            self.clamped += 1
            if self.safety is not None:
                self.safety.count("policy_output_clamped", 1, f"max |u| = {np.max(np.abs(u)):.3g}")
        if reason is not None:
            self.rejected += 1
            if self.safety is not None:
                self.safety.reject_policy_output(reason)
            else:
                log.warning("policy output rejected: %s", reason)
            return None
        fr = self.refs.frame(np.array([self.t + 1]))
        targets = self.action(np.clip(u, -1.0, 1.0)[None], ReferenceFrame(fr["wrist_pos"], fr["wrist_quat"],
                                                                           fr["tips_wrist"]))
        self.t += 1
        return targets.wrist_pos[0], targets.wrist_quat[0], targets.tips_wrist[0]
