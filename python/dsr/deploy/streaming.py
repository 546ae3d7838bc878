"""Streaming: the 20 Hz task-space targets to 1 kHz joint position commands (before the safety layer).

Per policy step, ``push`` runs the C++ quintic interpolator (dsr.kernels.QuinticInterpolator, the same boundary
rule as the training environment, here with 50 substeps of 1 ms) over the wrist position + fingertips (15) and the
wrist rotation; each 1 kHz ``tick`` then solves the C++ damped-least-squares arm IK of that sample (warm-started
from the previous tick's solution) and the C++ closed-form hand IK, and returns the joint command (23: arm 7,
hand 16) [rad]. Frames: wrist pose in the world, fingertips in the wrist frame (docs/conventions.md).
"""
from __future__ import annotations

import numpy as np

from dsr.kernels.arm import ArmIkSettings, ArmKinematics, _core_settings
from dsr.kernels.hand import HandKinematics
from dsr.kernels.quintic import QuinticInterpolator

__all__ = ["TaskSpaceStreamer"]


class TaskSpaceStreamer:
    """One robot's task-space -> joint stream.

    Args:
        arm: ``ArmKinematics.wrist(desc, T_base_to_world)``; hand: ``HandKinematics``.
        substeps: ticks per policy step (50: 20 Hz -> 1 kHz); policy_dt [s].
        ik_max_iterations: DLS iterations per tick (warm-started, so few are needed).
    """

    def __init__(self, arm: ArmKinematics, hand: HandKinematics, substeps: int = 50, policy_dt: float = 0.05,
                 ik_max_iterations: int = 20):
        self.arm, self.hand = arm, hand
        self.substeps = int(substeps)
        self.interp = QuinticInterpolator(1, 15, policy_dt, self.substeps)
        self._settings = _core_settings(ArmIkSettings(max_iterations=ik_max_iterations))
        S = self.substeps
        # this policy step's samples, one contiguous (1, ...) view per tick, passed to the bindings as they are
        # (the tick copies nothing but the arm solution, its next warm start)
        self._wrist_pos, self._wrist_quat, self._tips = np.empty((S, 3)), np.empty((S, 4)), np.empty((S, 4, 3))
        self._samples = [(self._wrist_pos[k:k + 1], self._wrist_quat[k:k + 1], self._tips[k:k + 1]) for k in range(S)]
        self._k = S  # next sample; == substeps: exhausted
        self._q_arm = np.empty((1, 7))  # the warm start: the previous tick's arm solution
        self.command = np.empty(23)
        # the IK solutions are written straight into the command (arm 7, hand 16)
        self._command_arm, self._command_hand = self.command[:7].reshape(1, 7), self.command[7:].reshape(1, 16)
        self._pos_err, self._rot_err = np.empty(1), np.empty(1)
        self._iterations, self._converged = np.empty(1, np.int32), np.empty(1, np.uint8)
        self._reach = np.empty((1, 4))
        self._arm_ik, self._hand_ik = self.arm._model.ik, self.hand._model.ik
        self.ik_not_converged = 0

    def reset(self, q_arm, wrist_pos, wrist_quat, tips_wrist) -> None:
        """Start at rest at the task-space pose wrist_pos (3,), wrist_quat (4,) wxyz, tips_wrist (12,), with the
        arm IK warm-started at q_arm (7,) (the robot's configuration there)."""
        self.interp.reset(None, np.concatenate([wrist_pos, tips_wrist])[None], np.asarray(wrist_quat)[None])
        self._q_arm[0] = q_arm
        self._k = self.substeps

    def push(self, wrist_pos, wrist_quat, tips_wrist) -> None:
        """The next policy step's targets: wrist_pos (3,) world, wrist_quat (4,) wxyz, tips_wrist (12,) wrist
        frame -> the 50 quintic samples of this step (consumed by ``tick``)."""
        smp = self.interp.step(np.concatenate([np.reshape(wrist_pos, 3), np.reshape(tips_wrist, 12)])[None],
                               np.reshape(wrist_quat, (1, 4)))
        pos = smp.positions.pos[0]
        self._wrist_pos[...] = pos[:, :3]
        self._tips[...] = pos[:, 3:].reshape(self.substeps, 4, 3)
        self._wrist_quat[...] = smp.rotations.quat_wxyz[0]
        self._k = 0

    @property
    def remaining(self) -> int:
        """Samples of the current policy step not yet streamed."""
        return self.substeps - self._k

    def tick(self) -> np.ndarray | None:
        """The next 1 kHz joint command (23,) [rad] (a view, overwritten next tick), or None when this policy
        step's samples are exhausted (the policy missed its deadline: the watchdog's case)."""
        if self._k >= self.substeps:
            return None
        pos, quat, tips = self._samples[self._k]
        self._arm_ik(pos, quat, self._q_arm, self._settings, self._command_arm, self._pos_err, self._rot_err,
                     self._iterations, self._converged)
        if not self._converged[0]:
            self.ik_not_converged += 1
        np.copyto(self._q_arm, self._command_arm)
        self._hand_ik(tips, self._command_hand, self._reach)
        self._k += 1
        return self.command
