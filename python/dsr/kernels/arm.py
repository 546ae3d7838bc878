"""Franka Panda arm kinematics (C++): batched forward kinematics, geometric Jacobian and damped-least-squares IK.

The chain is T_base_to_world * (modified DH joints 1-7) * (flange step) * T_tool_to_flange; every output is in
the world frame, quaternions are wxyz with w >= 0. ``ArmGeometry`` (the constants), ``ArmIkSettings`` and
``ArmIkResult`` are plain data classes, shared with the NumPy reference of the same algorithm used by the tests
(``dsr.reference.arm``).

Example::

    arm = ArmKinematics.from_description()
    pos, quat = arm.fk(q)                    # q (N, 7) -> (N, 3), (N, 4)
    J = arm.jacobian(q)                      # (N, 6, 7), rows [linear; angular]
    res = arm.ik(pos, quat, q_init)          # res.q, res.pos_err, res.rot_err, res.iterations, res.converged
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from dsr import _core
from dsr.kernels._common import as_batch, prepare_out
from dsr.kernels.pose import as_pose, matrix_to_quat

__all__ = ["ArmKinematics", "ArmGeometry", "ArmIkSettings", "ArmIkResult"]

NUM_JOINTS = 7


@dataclass(frozen=True)
class ArmIkSettings:
    """Settings of the damped-least-squares IK; the defaults equal the C++ ``dsr::ArmIkSettings`` defaults.

    Each iteration solves (J J^T + lambda^2 I) y = e, dq = J^T y, with the adaptive damping
    lambda^2 = damping^2 + error_damping * 0.5 |e|^2 (Levenberg-Marquardt style, after Sugihara 2011): strong
    far from the target, vanishing near it so the last steps are Gauss-Newton.
    """

    damping: float = 1e-3  #: floor of lambda, keeps J J^T + lambda^2 I positive definite at singularities [-]
    error_damping: float = 1.0  #: weight of the squared error in lambda^2 [1/m^2 or 1/rad^2]
    max_iterations: int = 50  #: cap on the number of updates per row
    tol_position: float = 1e-5  #: converged when |p_target - p_tool| < tol_position [m] ...
    tol_rotation: float = 1e-4  #: ... and |log(R_target R_tool^T)| < tol_rotation [rad]
    max_step: float = 0.5  #: largest |dq_j| of one update; a longer step is scaled down uniformly [rad]


@dataclass(frozen=True)
class ArmGeometry:
    """The arm's constants as the kernels use them. Arrays (7,) unless stated."""

    a: np.ndarray
    d: np.ndarray
    alpha: np.ndarray
    cos_alpha: np.ndarray
    sin_alpha: np.ndarray
    q_min: np.ndarray
    q_max: np.ndarray
    flange_dh: np.ndarray  # (3,) [a, d, alpha]
    R_base_to_world: np.ndarray  # (3, 3)
    t_base_to_world: np.ndarray  # (3,)
    R_tool_to_flange: np.ndarray  # (3, 3)
    t_tool_to_flange: np.ndarray  # (3,)

    @classmethod
    def from_arrays(cls, a, d, alpha, q_min, q_max, flange_dh, T_base_to_world=None, T_tool_to_flange=None):
        R_b, t_b = as_pose(T_base_to_world, "T_base_to_world")
        R_t, t_t = as_pose(T_tool_to_flange, "T_tool_to_flange")
        f = lambda x: np.array(x, dtype=np.float64)  # noqa: E731
        alpha = f(alpha)
        return cls(a=f(a), d=f(d), alpha=alpha, cos_alpha=np.cos(alpha), sin_alpha=np.sin(alpha), q_min=f(q_min),
                   q_max=f(q_max), flange_dh=f(flange_dh), R_base_to_world=R_b, t_base_to_world=t_b,
                   R_tool_to_flange=R_t, t_tool_to_flange=t_t)

    @classmethod
    def from_description(cls, desc=None, T_base_to_world=None, T_tool_to_flange=None) -> "ArmGeometry":
        """From a ``RobotDescription`` or its ``.arm`` (None: the shipped default)."""
        if desc is None:
            from dsr.robot.description import load_description

            desc = load_description()
        arm = getattr(desc, "arm", desc)
        return cls.from_arrays(arm.a, arm.d, arm.alpha, arm.q_min, arm.q_max, arm.flange_dh, T_base_to_world,
                               T_tool_to_flange)


@dataclass(frozen=True)
class ArmIkResult:
    """q (N, 7); pos_err (N,) [m]; rot_err (N,) [rad]; iterations (N,) int32; converged (N,) uint8."""

    q: np.ndarray
    pos_err: np.ndarray
    rot_err: np.ndarray
    iterations: np.ndarray
    converged: np.ndarray


def _core_settings(settings: ArmIkSettings) -> "_core.ArmIkSettings":
    s = _core.ArmIkSettings()
    for f in dataclasses.fields(ArmIkSettings):
        setattr(s, f.name, getattr(settings, f.name))
    return s


class ArmKinematics:
    """The arm's kinematic model (immutable), wrapping ``dsr._core.ArmModel``.

    Attributes:
        geometry: the constants (``ArmGeometry``; the NumPy reference used by the tests takes the same).
        q_min, q_max: (7,) joint limits [rad] (read-only arrays).
    """

    def __init__(self, geometry: ArmGeometry):
        self.geometry = geometry
        g = geometry
        self._model = _core.ArmModel(
            a=g.a, d=g.d, alpha=g.alpha, q_min=g.q_min, q_max=g.q_max, flange_dh=g.flange_dh,
            base_pos=g.t_base_to_world, base_quat=matrix_to_quat(g.R_base_to_world),
            tool_pos=g.t_tool_to_flange, tool_quat=matrix_to_quat(g.R_tool_to_flange))
        self.q_min = self._model.q_min
        self.q_max = self._model.q_max
        self.q_min.flags.writeable = False
        self.q_max.flags.writeable = False

    @classmethod
    def from_description(cls, desc=None, T_base_to_world=None, T_tool_to_flange=None) -> "ArmKinematics":
        """From a ``RobotDescription`` (or its ``.arm``; None: the shipped default).

        T_base_to_world (the arm base in the world) and T_tool_to_flange (the IK frame, e.g. the wrist, in the
        flange frame) are each None (identity), a (4, 4) matrix, or a pair (pos (3,), quat_wxyz (4,)).
        """
        return cls(ArmGeometry.from_description(desc, T_base_to_world, T_tool_to_flange))

    @classmethod
    def wrist(cls, desc=None, T_base_to_world=None) -> "ArmKinematics":
        """The arm with the wrist (hand root) frame as its IK frame: T_tool_to_flange = the description's
        T_hand_to_flange. Task-space wrist targets (docs/conventions.md) are poses of this frame."""
        from dsr.robot.description import load_description

        desc = load_description() if desc is None else desc
        if getattr(desc, "T_hand_to_flange", None) is None:
            raise ValueError(f"{getattr(desc, 'path', 'description')}: has no hand mount (hand.mount), so no wrist frame")
        mount = desc.T_hand_to_flange
        return cls.from_description(desc, T_base_to_world, (mount.pos, mount.quat_wxyz))

    def fk(self, q, frame: str = "tool", out=None) -> tuple[np.ndarray, np.ndarray]:
        """q (N, 7) or (7,) [rad] -> position (N, 3) [m] and quaternion wxyz (N, 4) of the ``frame`` ("tool" or
        "flange") in the world. ``out``: an optional pair of preallocated (N, 3), (N, 4) arrays."""
        if frame not in ("tool", "flange"):
            raise ValueError(f"frame: expected 'tool' or 'flange', got {frame!r}")
        qb, single = as_batch(q, "q", (NUM_JOINTS,))
        n = qb.shape[0]
        if out is not None and (not isinstance(out, (tuple, list)) or len(out) != 2):
            raise ValueError("out: expected a pair (pos (N, 3), quat (N, 4))")
        o_pos, o_quat = (None, None) if (out is None or single) else out
        pos = prepare_out(o_pos, "out[0]", (n, 3))
        quat = prepare_out(o_quat, "out[1]", (n, 4))
        if frame == "tool":
            self._model.fk(qb, pos, quat)
        else:
            self._model.fk(qb, np.empty((n, 3)), np.empty((n, 4)), pos, quat)
        if single:
            if out is not None:
                out[0][...], out[1][...] = pos[0], quat[0]
                return out[0], out[1]
            return pos[0], quat[0]
        return pos, quat

    def jacobian(self, q, out=None) -> np.ndarray:
        """q (N, 7) -> geometric Jacobian (N, 6, 7) of the tool frame in the world, rows [linear; angular]."""
        qb, single = as_batch(q, "q", (NUM_JOINTS,))
        J = prepare_out(None if single else out, "out", (qb.shape[0], 6, NUM_JOINTS))
        self._model.jacobian(qb, J)
        if single:
            if out is not None:
                out[...] = J[0]
                return out
            return J[0]
        return J

    def ik(self, target_pos, target_quat, q_init, settings: ArmIkSettings | None = None,
           out: ArmIkResult | None = None, **overrides) -> ArmIkResult:
        """Damped-least-squares IK of the tool frame to target_pos (N, 3) [m], target_quat (N, 4) wxyz (world),
        warm-started at q_init (N, 7). ``settings`` (default ArmIkSettings()) may be overridden per field by
        keyword, e.g. ``ik(..., max_iterations=20)``. ``out`` (batched calls): an ArmIkResult of preallocated
        arrays to write into.

        Returns:
            ArmIkResult with q (N, 7) within the joint limits, pos_err (N,) [m], rot_err (N,) [rad],
            iterations (N,) int32, converged (N,) uint8.
        """
        s = settings or ArmIkSettings()
        if overrides:
            s = dataclasses.replace(s, **overrides)
        p, single = as_batch(target_pos, "target_pos", (3,))
        n = p.shape[0]
        qt, _ = as_batch(target_quat, "target_quat", (4,), n=n)
        q0, _ = as_batch(q_init, "q_init", (NUM_JOINTS,), n=n)
        o = None if single else out
        q = prepare_out(o.q if o else None, "out.q", (n, NUM_JOINTS))
        pos_err = prepare_out(o.pos_err if o else None, "out.pos_err", (n,))
        rot_err = prepare_out(o.rot_err if o else None, "out.rot_err", (n,))
        iterations = prepare_out(o.iterations if o else None, "out.iterations", (n,), np.int32)
        converged = prepare_out(o.converged if o else None, "out.converged", (n,), np.uint8)
        self._model.ik(p, qt, q0, _core_settings(s), q, pos_err, rot_err, iterations, converged)
        if single:
            return ArmIkResult(q=q[0], pos_err=pos_err[0], rot_err=rot_err[0], iterations=iterations[0],
                               converged=converged[0])
        if o is not None:
            return o
        return ArmIkResult(q=q, pos_err=pos_err, rot_err=rot_err, iterations=iterations, converged=converged)
