"""Hand kinematics (C++): batched fingertip FK and closed-form IK in the wrist frame (docs/hand_ik.md).

Layouts: q (N, 16) thumb 0-3, index 4-7, middle 8-11, ring 12-15, base to tip [rad]; fingertips (N, 4, 3)
thumb, index, middle, ring, points in the wrist (hand root) frame [m]; reach error (N, 4) [m].
"""
from __future__ import annotations

import numpy as np

from dsr import _core
from dsr.kernels._common import as_batch, prepare_out
from dsr.robot.description import RobotDescription, load_description

__all__ = ["HandKinematics"]

NUM_JOINTS = 16
NUM_FINGERS = 4


class HandKinematics:
    """A const C++ hand model; build it with :meth:`from_description` (or :meth:`compiled_default`)."""

    def __init__(self, model: "_core.HandModel"):
        self._model = model

    @classmethod
    def from_description(cls, desc: RobotDescription | None = None) -> "HandKinematics":
        """Model of ``desc.hand`` (default: the shipped description file, parsed at run time).

        Raises:
            ValueError: the description has no hand, or its structure does not admit the analytic IK.
        """
        desc = load_description() if desc is None else desc
        hand = desc.hand
        if hand is None:
            raise ValueError(f"desc: {desc.path} has no 'hand' section")
        mount = desc.T_hand_to_flange.as_array() if desc.T_hand_to_flange is not None else np.array([0, 0, 0, 1.0, 0, 0, 0])
        c = np.ascontiguousarray
        return cls(_core.HandModel(c(hand.base_pose), c(hand.joint_pos), c(hand.joint_axis), c(hand.q_min),
                                   c(hand.q_max), c(hand.tip), c(mount, dtype=np.float64)))

    @classmethod
    def compiled_default(cls) -> "HandKinematics":
        """Model of the description compiled into the C++ core by CMake."""
        return cls(_core.HandModel.compiled_default())

    @property
    def q_min(self) -> np.ndarray:
        """(16,) lower joint limits [rad]."""
        return self._model.q_min

    @property
    def q_max(self) -> np.ndarray:
        """(16,) upper joint limits [rad]."""
        return self._model.q_max

    @property
    def thumb_polar_angle(self) -> float:
        """psi0 [rad] of the thumb rule (atan2(z, y) of the tip in the thj0 link frame)."""
        return self._model.thumb_polar_angle

    def fk(self, q, out=None) -> np.ndarray:
        """q (N, 16) or (16,) [rad] -> fingertips (N, 4, 3) or (4, 3) in the wrist frame [m]."""
        arr, single = as_batch(q, "q", (NUM_JOINTS,))
        res = prepare_out(None if single else out, "out", (arr.shape[0], NUM_FINGERS, 3))
        self._model.fk(arr, res)
        if single:
            if out is not None:
                prepare_out(out, "out", (NUM_FINGERS, 3))[...] = res[0]
                return out
            return res[0]
        return res

    def ik(self, tips_wrist, out=None) -> tuple[np.ndarray, np.ndarray]:
        """Closed-form IK under the redundancy rule (index/middle/ring: q3 = q2 >= 0; thumb: fixed polar angle
        of the tip about the thj0 axis).

        Args:
            tips_wrist: (N, 4, 3) or (4, 3) fingertip targets in the wrist frame [m].
            out: optional (q_out (N, 16), reach_error_out (N, 4)) preallocated float64 arrays.
        Returns:
            q (N, 16) within the joint limits [rad], and the reach error (N, 4) = |FK(q) - target| [m].
        """
        arr, single = as_batch(tips_wrist, "tips_wrist", (NUM_FINGERS, 3))
        n = arr.shape[0]
        if out is not None and (not isinstance(out, (tuple, list)) or len(out) != 2):
            raise ValueError("out: expected a tuple (q_out, reach_error_out)")
        q_out, err_out = (None, None) if out is None or single else out
        q = prepare_out(q_out, "out[0]", (n, NUM_JOINTS))
        err = prepare_out(err_out, "out[1]", (n, NUM_FINGERS))
        self._model.ik(arr, q, err)
        if single:
            if out is not None:
                prepare_out(out[0], "out[0]", (NUM_JOINTS,))[...] = q[0]
                prepare_out(out[1], "out[1]", (NUM_FINGERS,))[...] = err[0]
                return out[0], out[1]
            return q[0], err[0]
        return q, err
