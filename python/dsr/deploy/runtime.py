"""The 20 Hz policy runtime: reference, histories, policy, action representation -> task-space targets.

``PolicyRuntime.start`` queries the reference provider once at the episode start (optionally again every
``requery_every`` policy steps), ``step`` builds the deployable observation (dsr.deploy.policy.DEPLOY_INPUTS,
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

__all__ = ["ReferenceProvider", "FixedReference", "PriorReference", "PolicyRuntime", "TASK_SPACE_REPRESENTATIONS",
           "pose_to_matrix", "output_problem"]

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
    """Gives the reference tau_hat (T, 93) (dsr.data.features layout, one frame per policy step) for the object's
    current pose. ``requery_every`` > 0: the runtime asks again every that many policy steps (0: once)."""

    requery_every: int = 0

    @abc.abstractmethod
    def reference(self, T_object_to_world: np.ndarray) -> np.ndarray:
        """T_object_to_world (4, 4) -> (T, 93) float64."""


class FixedReference(ReferenceProvider):
    """Always the same array (a bank row, a demonstration), whatever the object pose."""

    def __init__(self, features, requery_every: int = 0):
        self.features = np.asarray(features, dtype=np.float64)
        if self.features.ndim != 2 or self.features.shape[1] != 93 or not np.all(np.isfinite(self.features)):
            raise ValueError(f"features: expected a finite (T, 93) array, got {self.features.shape}")
        self.requery_every = int(requery_every)

    def reference(self, T_object_to_world):
        return self.features


class PriorReference(ReferenceProvider):
    """A trained prior (dsr.prior.api.Prior) sampled for the task text at the object's pose; each query uses the
    next seed."""

    def __init__(self, prior, task_text: str, seed: int = 0, requery_every: int = 0, steps: int | None = None):
        self.prior, self.task_text, self.seed, self.steps = prior, task_text, int(seed), steps
        self.requery_every = int(requery_every)
        self.queries = 0

    def reference(self, T_object_to_world):
        T = np.asarray(T_object_to_world, dtype=np.float64).reshape(1, 4, 4)
        x = self.prior.sample(self.task_text, T, seed=self.seed + self.queries, steps=self.steps)
        self.queries += 1
        return np.asarray(x[0], dtype=np.float64)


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
    """

    #: a trained PPO actor's raw mean saturates well past +/-1 (the shipped bowl student: |u| = 5.5 at its first
    #: step), which the training environment clips; only a far larger output means a broken policy or export
    MAX_ABS_OUTPUT = 1.0e3

    def __init__(self, policy: DeployablePolicy, provider: ReferenceProvider, arm: ArmKinematics | None = None,
                 hand: HandKinematics | None = None, action: ActionConfig | None = None, history: int = 30,
                 dt: float = 0.05, safety=None, desc=None, max_abs_output: float | None = None):
        from dsr.robot.description import load_description

        desc = load_description() if desc is None else desc
        self.policy, self.provider = policy, provider
        self.arm = arm or ArmKinematics.wrist(desc)
        self.hand = hand or HandKinematics.from_description(desc)
        self.kin = BatchedKinematics(self.arm, self.hand, num_threads=1)  # the environment's fused kinematics
        self.q_home = np.asarray(desc.arm.q_home, dtype=np.float64)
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
        self.refs = ReferenceBank(1)
        self.t = 0
        self.rejected = 0
        self.clamped = 0
        self._ring = np.zeros((self.history_len, 67))
        self._filled = False
        self.last_obs: dict | None = None

    # -- episode ---------------------------------------------------------------------------------------------
    def start(self, object_pose) -> dict:
        """Queries the reference for the object pose (7,) [position, quat wxyz] and starts the episode.

        Returns the start: ``q`` (23,) the IK of frame 0 (arm from q_home, hand from the fingertips) and frame 0's
        ``wrist_pos`` (3,), ``wrist_quat`` (4,), ``tips_wrist`` (12,) -- where move-to-start must bring the robot.
        """
        self.refs.assign([0], [self.provider.reference(pose_to_matrix(object_pose))])
        self.t = 0
        self.rejected = 0
        self._filled = False
        self.policy.reset()
        fr = self.refs.frame(np.zeros(1, np.int64))
        arm_q = self.arm.ik(fr["wrist_pos"], fr["wrist_quat"], self.q_home[None]).q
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
        then holds the last safe command and stops smoothly; the reference time does not advance."""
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
        every = self.provider.requery_every
        if every > 0 and self.t % every == 0 and not self.done:
            self.refs.assign([0], [self.provider.reference(pose_to_matrix(object_pose))])
        return targets.wrist_pos[0], targets.wrist_quat[0], targets.tips_wrist[0]
