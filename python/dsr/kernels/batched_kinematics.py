"""Multi-threaded batched arm and hand kinematics (C++), and the environment's task-space control kernel.

``BatchedKinematics`` owns a persistent pool of ``num_threads`` threads (the caller included) and splits the rows
of every batched call across it; each row runs exactly the single-threaded kernel, so the results are
bit-identical to ``ArmKinematics`` / ``HandKinematics`` for any thread count. ``task_space_controls`` turns the
quintic interpolator's S substep targets into joint targets in one call (arm IK per substep warm-started from the
previous one, hand IK), written into the actuators' control array. Its NumPy reference, used by the tests, is
``dsr.reference.batched_kinematics``.

Example::

    bk = BatchedKinematics(ArmKinematics.wrist(), HandKinematics.from_description(), num_threads=2)
    res = bk.arm_ik(pos, quat, q_init)                       # as ArmKinematics.ik
    out = bk.task_space_controls(positions, quats, q_init, arm_cols, hand_cols, ctrl=ctrl)
"""
from __future__ import annotations

import dataclasses
from typing import NamedTuple

import numpy as np

from dsr import _core
from dsr.kernels._common import as_batch, prepare_out
from dsr.kernels.arm import ArmIkResult, ArmIkSettings, ArmKinematics, _core_settings
from dsr.kernels.hand import HandKinematics

__all__ = ["BatchedKinematics", "Proprioception", "TaskSpaceControls", "TASK_POSITION_DIM"]

TASK_POSITION_DIM = 15  #: wrist position (3) + 4 fingertips (12) per substep


class Proprioception(NamedTuple):
    """The robot part of the observations (all in the world frame): q_arm (N, 7), q_hand (N, 16) [rad];
    wrist_pos (N, 3) [m], wrist_quat (N, 4) wxyz, R_wrist_to_world (N, 3, 3), wrist_rot6d (N, 6); tips_world
    (N, 4, 3), palm_world (N, 3) [m]; wrist_angle_error (N,) [rad] to the reference (None without one)."""

    q_arm: np.ndarray
    q_hand: np.ndarray
    wrist_pos: np.ndarray
    wrist_quat: np.ndarray
    R_wrist_to_world: np.ndarray
    wrist_rot6d: np.ndarray
    tips_world: np.ndarray
    palm_world: np.ndarray
    wrist_angle_error: np.ndarray | None


class TaskSpaceControls(NamedTuple):
    """ctrl (N, S, nu) with the joint targets scattered in; q_last (N, 7) the last substep's arm joints [rad];
    max_pos_err (N,) [m], max_rot_err (N,) [rad] the largest arm IK errors over the substeps."""

    ctrl: np.ndarray
    q_last: np.ndarray
    max_pos_err: np.ndarray
    max_rot_err: np.ndarray


def _columns(cols, name: str, count: int) -> np.ndarray:
    arr = np.asarray(cols)
    if arr.dtype.kind not in "iu" or arr.shape != (count,):
        raise ValueError(f"{name}: expected {count} integer actuator columns, got dtype {arr.dtype}, shape {arr.shape}")
    return np.ascontiguousarray(arr, dtype=np.int64)


class BatchedKinematics:
    """Arm (``arm``) and hand (``hand``) kinematics over a pool of ``num_threads`` threads (>= 1, the caller
    included; 1 runs inline). Every array argument follows the single-threaded kernels' shapes and frames."""

    def __init__(self, arm: ArmKinematics, hand: HandKinematics, num_threads: int = 1):
        if isinstance(num_threads, bool) or int(num_threads) != num_threads or not 1 <= int(num_threads) <= 256:
            raise ValueError(f"num_threads: expected an integer in [1, 256], got {num_threads!r}")
        self.arm, self.hand = arm, hand
        self._model = _core.BatchedKinematics(arm._model, hand._model, int(num_threads))

    @property
    def num_threads(self) -> int:
        return self._model.num_threads

    def arm_fk(self, q, out=None) -> tuple[np.ndarray, np.ndarray]:
        """q (N, 7) [rad] -> wrist/tool position (N, 3) [m] and quaternion wxyz (N, 4) in the world."""
        qb, _ = as_batch(q, "q", (7,), allow_single=False)
        n = qb.shape[0]
        o_pos, o_quat = (None, None) if out is None else out
        pos, quat = prepare_out(o_pos, "out[0]", (n, 3)), prepare_out(o_quat, "out[1]", (n, 4))
        self._model.arm_fk(qb, pos, quat)
        return pos, quat

    def arm_ik(self, target_pos, target_quat, q_init, settings: ArmIkSettings | None = None,
               out: ArmIkResult | None = None, **overrides) -> ArmIkResult:
        """As ``ArmKinematics.ik`` (batched input only): target_pos (N, 3), target_quat (N, 4), q_init (N, 7)."""
        s = settings or ArmIkSettings()
        if overrides:
            s = dataclasses.replace(s, **overrides)
        p, _ = as_batch(target_pos, "target_pos", (3,), allow_single=False)
        n = p.shape[0]
        qt, _ = as_batch(target_quat, "target_quat", (4,), n=n, allow_single=False)
        q0, _ = as_batch(q_init, "q_init", (7,), n=n, allow_single=False)
        o = out
        res = ArmIkResult(q=prepare_out(o.q if o else None, "out.q", (n, 7)),
                          pos_err=prepare_out(o.pos_err if o else None, "out.pos_err", (n,)),
                          rot_err=prepare_out(o.rot_err if o else None, "out.rot_err", (n,)),
                          iterations=prepare_out(o.iterations if o else None, "out.iterations", (n,), np.int32),
                          converged=prepare_out(o.converged if o else None, "out.converged", (n,), np.uint8))
        self._model.arm_ik(p, qt, q0, _core_settings(s), res.q, res.pos_err, res.rot_err, res.iterations,
                           res.converged)
        return res

    def hand_fk(self, q, out=None) -> np.ndarray:
        """q (N, 16) [rad] -> fingertips (N, 4, 3) in the wrist frame [m]."""
        qb, _ = as_batch(q, "q", (16,), allow_single=False)
        tips = prepare_out(out, "out", (qb.shape[0], 4, 3))
        self._model.hand_fk(qb, tips)
        return tips

    def hand_ik(self, tips_wrist, out=None) -> tuple[np.ndarray, np.ndarray]:
        """tips_wrist (N, 4, 3) wrist frame [m] -> q (N, 16) within the limits [rad], reach error (N, 4) [m]."""
        tb, _ = as_batch(tips_wrist, "tips_wrist", (4, 3), allow_single=False)
        n = tb.shape[0]
        o_q, o_e = (None, None) if out is None else out
        q, err = prepare_out(o_q, "out[0]", (n, 16)), prepare_out(o_e, "out[1]", (n, 4))
        self._model.hand_ik(tb, q, err)
        return q, err

    def proprioception(self, qpos, arm_qpos, hand_qpos, palm_in_wrist, ref_wrist_quat=None) -> Proprioception:
        """The robot part of the observations from joint positions, in the world frame.

        Args:
            qpos: (N, nq) float64 joint positions; rows may be strided (a column slice of a state array), each
                row's entries contiguous; other layouts are copied first.
            arm_qpos, hand_qpos: (7,), (16,) integer addresses of the arm and hand joints in a qpos row.
            palm_in_wrist: (3,) palm point in the wrist frame [m].
            ref_wrist_quat: optional (N, 4) wxyz reference wrist orientations (world).
        Returns:
            Proprioception (above): joints, wrist pose (the rotation is the matrix
            of the FK's quaternion), fingertips (N, 4, 3) and palm (N, 3) in the world, angle error to the
            reference or None.
        """
        qp = np.asarray(qpos)
        if qp.dtype != np.float64 or qp.ndim != 2 or (qp.shape[1] > 1 and qp.strides[1] != 8):
            qp = np.ascontiguousarray(qp, dtype=np.float64)
        if qp.ndim != 2:
            raise ValueError(f"qpos: expected shape (N, nq), got {qp.shape}")
        n = qp.shape[0]
        ref = None if ref_wrist_quat is None else as_batch(ref_wrist_quat, "ref_wrist_quat", (4,), n=n, allow_single=False)[0]
        out = Proprioception(np.empty((n, 7)), np.empty((n, 16)), np.empty((n, 3)), np.empty((n, 4)),
                             np.empty((n, 3, 3)), np.empty((n, 6)), np.empty((n, 4, 3)), np.empty((n, 3)),
                             None if ref is None else np.empty(n))
        self._model.proprioception(qp, _columns(arm_qpos, "arm_qpos", 7), _columns(hand_qpos, "hand_qpos", 16),
                                   np.ascontiguousarray(palm_in_wrist, dtype=np.float64), ref, *out)
        return out

    def task_space_controls(self, positions, quats, q_init, arm_cols, hand_cols, ctrl=None, nu: int | None = None,
                            settings: ArmIkSettings | None = None, solve_hand: bool = True,
                            out_q_last: np.ndarray | None = None) -> TaskSpaceControls:
        """Joint targets of S substeps, scattered into the control array.

        Args:
            positions: (N, S, 15) per substep the wrist target position (world) [m], then the 4 fingertip targets
                (wrist frame) [m].
            quats: (N, S, 4) wxyz wrist target orientations (world).
            q_init: (N, 7) warm start of substep 0's arm IK [rad]; substep k > 0 starts from substep k - 1.
            arm_cols, hand_cols: (7,), (16,) actuator columns of the arm and hand joints in a ctrl row.
            ctrl: (N, S, nu) float64 C-contiguous, written in place (other columns untouched); None: a new
                zero array of width ``nu``.
            settings: the arm IK settings (default ArmIkSettings()).
            solve_hand: False leaves the hand columns untouched (the fingertip targets are not read).
            out_q_last: optional preallocated (N, 7) for the last substep's arm joints.
        Returns:
            TaskSpaceControls(ctrl, q_last (N, 7), max_pos_err (N,) [m], max_rot_err (N,) [rad]).
        """
        pos = np.asarray(positions)
        if pos.ndim != 3:
            raise ValueError(f"positions: expected shape (N, S, {TASK_POSITION_DIM}), got {pos.shape}")
        n, S = pos.shape[:2]
        pos, _ = as_batch(pos, "positions", (S, TASK_POSITION_DIM), allow_single=False)
        qt, _ = as_batch(quats, "quats", (S, 4), n=n, allow_single=False)
        q0, _ = as_batch(q_init, "q_init", (7,), n=n, allow_single=False)
        if ctrl is None:
            if nu is None:
                raise ValueError("nu: give ctrl or the control width nu")
            ctrl = np.zeros((n, S, int(nu)))
        elif not isinstance(ctrl, np.ndarray) or ctrl.ndim != 3:
            raise ValueError("ctrl: expected a float64 array of shape (N, S, nu)")
        ctrl = prepare_out(ctrl, "ctrl", (n, S, ctrl.shape[2]))
        q_last = prepare_out(out_q_last, "out_q_last", (n, 7))
        max_pos, max_rot = np.empty(n), np.empty(n)
        self._model.task_space_controls(pos, qt, q0, _core_settings(settings or ArmIkSettings()), bool(solve_hand),
                                        _columns(arm_cols, "arm_cols", 7), _columns(hand_cols, "hand_cols", 16),
                                        ctrl, q_last, max_pos, max_rot)
        return TaskSpaceControls(ctrl, q_last, max_pos, max_rot)
