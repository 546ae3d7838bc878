"""Hand kinematics (C++): batched fingertip FK and closed-form IK in the wrist frame (docs/hand_ik.md).

Layouts: q (N, 16) thumb 0-3, index 4-7, middle 8-11, ring 12-15, base to tip [rad]; fingertips (N, 4, 3)
thumb, index, middle, ring, points in the wrist (hand root) frame [m]; reach error (N, 4) [m].
"""
from __future__ import annotations

import numpy as np

from dsr import _core
from dsr.kernels._common import as_batch, prepare_out
from dsr.kernels.pose import quat_to_matrix
from dsr.robot.description import HandDescription, RobotDescription, load_description

__all__ = ["HandKinematics", "HandConstants"]

NUM_JOINTS = 16
NUM_FINGERS = 4
JOINTS_PER_FINGER = 4


class HandConstants:
    """The constants of a :class:`HandDescription`'s hand (default: the shipped description's) in the form the
    kernels use, NumPy float64: per finger (4, ...) the base rotation ``R_base`` (4, 3, 3) and translation
    ``t_base`` (4, 3) (the joint-0 offset folded in), joint positions ``pos`` (4, 4, 3) (joint 0 at the origin)
    and unit axes ``axis`` (4, 4, 3), fingertip points ``tip`` (4, 3), limits ``q_min``, ``q_max`` (16,); the
    closed-form IK's index/middle/ring constants (rows 1-3 of (4,) arrays) ``d1``, ``L1``, ``L2``, ``L3``,
    ``coupled_lo``, ``coupled_hi`` (the range of q2 = q3 >= 0), and the thumb's ``o1`` (3,), ``a``, ``b``, ``c``
    and ``q3_lo``. The torch kernel and the NumPy reference used by the tests build from these."""

    def __init__(self, desc: HandDescription | None = None):
        desc = load_description().hand if desc is None else desc
        self.desc = desc
        R_base = quat_to_matrix(desc.base_quat_wxyz)  # (4, 3, 3)
        jp = desc.joint_pos.reshape(NUM_FINGERS, JOINTS_PER_FINGER, 3)
        self.R_base = R_base
        self.t_base = desc.base_pos + np.einsum("fij,fj->fi", R_base, jp[:, 0])  # joint-0 offset folded in
        self.pos = jp.copy()
        self.pos[:, 0] = 0.0
        self.axis = desc.joint_axis.reshape(NUM_FINGERS, JOINTS_PER_FINGER, 3) / np.linalg.norm(
            desc.joint_axis.reshape(NUM_FINGERS, JOINTS_PER_FINGER, 3), axis=-1, keepdims=True)
        self.tip = desc.tip
        self.q_min, self.q_max = desc.q_min, desc.q_max
        # index/middle/ring constants (rows 1..3)
        self.d1 = self.pos[:, 1, 2]
        self.L1, self.L2, self.L3 = self.pos[:, 2, 2], self.pos[:, 3, 2], self.tip[:, 2]
        lo, hi = self.q_min.reshape(4, 4), self.q_max.reshape(4, 4)
        self.coupled_lo = np.maximum(0.0, np.maximum(lo[:, 2], lo[:, 3]))
        self.coupled_hi = np.minimum(hi[:, 2], hi[:, 3])
        # thumb constants
        self.o1 = self.pos[0, 1]
        self.a, self.b, self.c = self.pos[0, 2, 2], self.pos[0, 3, 2], self.tip[0, 2]
        self.q3_lo = max(0.0, lo[0, 3])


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
