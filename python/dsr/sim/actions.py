"""The six action representations of App. D, selected by ``ActionConfig.representation``.

Each maps the normalized policy action u (N, dim) in [-1, 1] and the reference frame of this policy step to the
targets of the step: task-space targets (wrist pose in the world, fingertips in the wrist frame; the environment
interpolates them with the quintic and solves IK) and/or joint targets (interpolated in joint space).

| name                    | dim | wrist / arm                                | fingers / hand                        |
|-------------------------|-----|--------------------------------------------|---------------------------------------|
| task_residual (ours)    | 18  | ref + EMA-integrated residual (Table 6)     | ref tips + residual (wrist frame)     |
| task_absolute           | 18  | integrated velocity from the last target    | integrated tip velocity (wrist frame) |
| joint_residual          | 23  | IK(ref) + EMA-integrated joint residual     | IK(ref) + joint residual              |
| joint_absolute          | 23  | integrated arm joint velocity               | absolute: scale(u, q_min, q_max)      |
| object_centric          | 22  | ref + EMA-integrated wrist residual         | absolute: scale(u, q_min, q_max)      |
| kinematic_retargeting   | 0   | ref                                         | ref tips                              |

Every target is clipped to its limits (joint limits, the workspace box, the residual bounds). Non-finite action
components count as 0.
"""
from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from dsr import kernels
from dsr.kernels.residual import ResidualIntegrator, ResidualParams
from dsr.sim.config import ActionConfig

__all__ = ["ReferenceFrame", "ActionTargets", "ActionRepresentation", "make_action", "residual_params", "ACTION_DIMS"]

ACTION_DIMS = {"task_residual": 18, "task_absolute": 18, "joint_residual": 23, "joint_absolute": 23,
               "object_centric": 22, "kinematic_retargeting": 0}


class ReferenceFrame(NamedTuple):
    """The reference at the current policy step of every instance.

    wrist_pos (N, 3) world, wrist_quat (N, 4) wxyz world, tips_wrist (N, 12) wrist frame (thumb, index, middle,
    ring); arm_q (N, 7), hand_q (N, 16): IK of the reference (None unless the representation needs it).
    """

    wrist_pos: np.ndarray
    wrist_quat: np.ndarray
    tips_wrist: np.ndarray
    arm_q: np.ndarray | None = None
    hand_q: np.ndarray | None = None


class ActionTargets(NamedTuple):
    """Targets of one policy step; None where the representation does not set that part.

    Exactly one of (wrist_pos + wrist_quat, arm_q) and one of (tips_wrist, hand_q) is set.
    """

    wrist_pos: np.ndarray | None
    wrist_quat: np.ndarray | None
    tips_wrist: np.ndarray | None
    arm_q: np.ndarray | None
    hand_q: np.ndarray | None


def _clean(u: np.ndarray, dim: int, n: int) -> np.ndarray:
    u = np.asarray(u, dtype=np.float64)
    if u.shape != (n, dim):
        raise ValueError(f"actions: expected shape ({n}, {dim}), got {u.shape}")
    return np.clip(np.nan_to_num(u, nan=0.0, posinf=0.0, neginf=0.0), -1.0, 1.0)


def _ids(env_ids, n):
    return np.arange(n) if env_ids is None else np.asarray(env_ids, dtype=np.int64).reshape(-1)


def _scale_to_limits(u, lo, hi):
    return lo + 0.5 * (u + 1.0) * (hi - lo)


def _rotate_world(quat, rotvec):
    """quat (N, 4) wxyz, rotvec (N, 3) world -> exp(rotvec) R(quat) as (N, 4)."""
    R = kernels.axis_angle_to_matrix(np.ascontiguousarray(rotvec)) @ kernels.quat_to_matrix(np.ascontiguousarray(quat))
    return kernels.matrix_to_quat(np.ascontiguousarray(R))


class ActionRepresentation:
    """Base class. ``needs_reference_joints``: the environment must fill ReferenceFrame.arm_q / hand_q."""

    name = ""
    needs_reference_joints = False

    def __init__(self, cfg: ActionConfig, num_envs: int, arm_limits, hand_limits, dt: float):
        self.cfg = cfg
        self.num_envs = int(num_envs)
        self.arm_min, self.arm_max = (np.asarray(x, dtype=np.float64) for x in arm_limits)
        self.hand_min, self.hand_max = (np.asarray(x, dtype=np.float64) for x in hand_limits)
        self.dt = float(dt)
        self.dim = ACTION_DIMS[self.name]

    def reset(self, env_ids, ref: ReferenceFrame, arm_q: np.ndarray, hand_q: np.ndarray) -> None:
        """Starts the episodes of env_ids (M,): ref, arm_q (M, 7), hand_q (M, 16) are those instances' rows."""

    def __call__(self, u, ref: ReferenceFrame) -> ActionTargets:
        raise NotImplementedError

    def _residual_params(self) -> ResidualParams:
        return residual_params(self.cfg, self.dt)


def residual_params(cfg: ActionConfig, dt: float) -> ResidualParams:
    """The residual integrator's parameters (Table 6) of an action config: EMA alpha, policy dt [s], and per
    component (wrist position 3 [m], wrist rotation 3 [rad], fingertips 12 [m, wrist frame]) the scale and the
    bounds. The host representations (TaskResidual, ObjectCentric) and the torch integrator of the device
    kernel set use the same numbers."""
    c, deg = cfg, math.pi / 180.0
    blocks = lambda a, b, f: (a,) * 3 + (b,) * 3 + (f,) * 12  # noqa: E731
    return ResidualParams(
        alpha=c.alpha, dt=float(dt),
        scale=blocks(c.wrist_pos_scale, c.wrist_rot_scale_deg * deg, c.fingertip_scale),
        lower=blocks(-c.wrist_pos_limit, -c.wrist_rot_limit_deg * deg, -c.fingertip_limit),
        upper=blocks(c.wrist_pos_limit, c.wrist_rot_limit_deg * deg, c.fingertip_limit))


class TaskResidual(ActionRepresentation):
    """Ours (Sec. 3.4, Table 6): the C++ ResidualIntegrator around the reference's wrist pose and fingertips."""

    name = "task_residual"

    def __init__(self, *args):
        super().__init__(*args)
        self.integrator = ResidualIntegrator(self.num_envs, self._residual_params())
        self._u = np.zeros((self.num_envs, 18))

    def reset(self, env_ids, ref, arm_q, hand_q):
        self.integrator.reset(_ids(env_ids, self.num_envs))

    def _step(self, u18, ref):
        self.integrator.step(u18)
        t = self.integrator.apply(ref.wrist_pos, ref.wrist_quat, ref.tips_wrist)
        return t

    def __call__(self, u, ref):
        t = self._step(_clean(u, self.dim, self.num_envs), ref)
        return ActionTargets(t.wrist_pos, t.wrist_quat, t.fingertips, None, None)


class KinematicRetargeting(ActionRepresentation):
    """No policy: the reference itself goes through IK (the zero residual)."""

    name = "kinematic_retargeting"

    def __call__(self, u, ref):
        return ActionTargets(np.array(ref.wrist_pos), np.array(ref.wrist_quat), np.array(ref.tips_wrist), None, None)


class TaskAbsolute(ActionRepresentation):
    """Integrated task-space velocities from the previous target (not the reference); starts at the reference."""

    name = "task_absolute"

    def __init__(self, *args):
        super().__init__(*args)
        n = self.num_envs
        self.wrist_pos = np.zeros((n, 3))
        self.wrist_quat = np.tile([1.0, 0.0, 0.0, 0.0], (n, 1))
        self.tips = np.zeros((n, 12))
        self.low = np.asarray(self.cfg.workspace_low)
        self.high = np.asarray(self.cfg.workspace_high)

    def reset(self, env_ids, ref, arm_q, hand_q):
        ids = _ids(env_ids, self.num_envs)
        self.wrist_pos[ids] = ref.wrist_pos
        self.wrist_quat[ids] = ref.wrist_quat
        self.tips[ids] = ref.tips_wrist

    def __call__(self, u, ref):
        u = _clean(u, self.dim, self.num_envs)
        c = self.cfg
        self.wrist_pos = np.clip(self.wrist_pos + c.task_wrist_pos_scale * u[:, :3] * self.dt, self.low, self.high)
        self.wrist_quat = _rotate_world(self.wrist_quat, c.task_wrist_rot_scale * u[:, 3:6] * self.dt)
        self.tips = np.clip(self.tips + c.task_fingertip_scale * u[:, 6:] * self.dt, -c.fingertip_box, c.fingertip_box)
        return ActionTargets(self.wrist_pos.copy(), self.wrist_quat.copy(), self.tips.copy(), None, None)


class JointResidual(ActionRepresentation):
    """IK(reference) + clip(EMA-integrated joint residual), then the joint limits (App. D)."""

    name = "joint_residual"
    needs_reference_joints = True

    def __init__(self, *args):
        super().__init__(*args)
        self.u_filtered = np.zeros((self.num_envs, 23))
        self.delta = np.zeros((self.num_envs, 23))
        self.q_min = np.concatenate([self.arm_min, self.hand_min])
        self.q_max = np.concatenate([self.arm_max, self.hand_max])

    def reset(self, env_ids, ref, arm_q, hand_q):
        ids = _ids(env_ids, self.num_envs)
        self.u_filtered[ids] = 0.0
        self.delta[ids] = 0.0

    def __call__(self, u, ref):
        u = _clean(u, self.dim, self.num_envs)
        c = self.cfg
        self.u_filtered = c.alpha * u + (1.0 - c.alpha) * self.u_filtered
        self.delta = np.clip(self.delta + c.joint_scale * self.u_filtered * self.dt,
                             -c.joint_residual_limit, c.joint_residual_limit)
        q = np.clip(np.concatenate([ref.arm_q, ref.hand_q], axis=1) + self.delta, self.q_min, self.q_max)
        return ActionTargets(None, None, None, q[:, :7].copy(), q[:, 7:].copy())


class JointAbsolute(ActionRepresentation):
    """Arm: integrated joint velocity from the previous target; hand: absolute targets over the joint range."""

    name = "joint_absolute"

    def __init__(self, *args):
        super().__init__(*args)
        self.arm_q = np.zeros((self.num_envs, 7))

    def reset(self, env_ids, ref, arm_q, hand_q):
        self.arm_q[_ids(env_ids, self.num_envs)] = arm_q

    def __call__(self, u, ref):
        u = _clean(u, self.dim, self.num_envs)
        self.arm_q = np.clip(self.arm_q + self.cfg.joint_scale * u[:, :7] * self.dt, self.arm_min, self.arm_max)
        hand = _scale_to_limits(u[:, 7:], self.hand_min, self.hand_max)
        return ActionTargets(None, None, None, self.arm_q.copy(), hand)


class ObjectCentric(TaskResidual):
    """Wrist residual (6, the Table 6 wrist scales and bounds) around the reference; absolute hand joints (16)."""

    name = "object_centric"

    def __call__(self, u, ref):
        u = _clean(u, self.dim, self.num_envs)
        self._u[:, :6] = u[:, :6]
        t = self._step(self._u, ref)
        hand = _scale_to_limits(u[:, 6:], self.hand_min, self.hand_max)
        return ActionTargets(t.wrist_pos, t.wrist_quat, None, None, hand)


_CLASSES = {c.name: c for c in (TaskResidual, KinematicRetargeting, TaskAbsolute, JointResidual, JointAbsolute,
                                ObjectCentric)}


def make_action(cfg: ActionConfig, num_envs: int, arm_limits, hand_limits, dt: float = 0.05) -> ActionRepresentation:
    """The representation named by ``cfg.representation`` (ValueError naming the key if unknown)."""
    if cfg.representation not in _CLASSES:
        raise ValueError(f"action.representation: unknown {cfg.representation!r}; known: {sorted(_CLASSES)}")
    return _CLASSES[cfg.representation](cfg, num_envs, arm_limits, hand_limits, dt)
