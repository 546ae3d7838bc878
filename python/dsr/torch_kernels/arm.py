"""Franka Panda arm kinematics in torch (mirror of ``cpp/src/arm_kinematics.cpp``): batched forward kinematics,
geometric Jacobian and damped-least-squares IK, with the same modified-DH chain, tool (hand) mount, adaptive
damping, step cap, joint-limit clamping and locking, convergence test and iteration count.

Chain: T_tool_to_world = T_base_to_world * prod_i [RotX(alpha_i) TransX(a_i) RotZ(q_i) TransZ(d_i)]
* (flange step, q = 0) * T_tool_to_flange. Every output is in the world frame; quaternions are wxyz, w >= 0.

The constants come from the same ``ArmGeometry`` as the C++ model and are cast, once per device and dtype, to
those of the inputs. The IK loops in Python over iterations only, never over rows: by default on the rows still
iterating (``early_exit``), or sync-free on all rows with converged ones frozen; either way its results equal the
per-row C++ loop (same iteration counts).
"""
from __future__ import annotations

import dataclasses
import math
from typing import NamedTuple

import torch

from dsr.kernels.arm import NUM_JOINTS, ArmGeometry, ArmIkSettings
from dsr.torch_kernels._common import check
from dsr.torch_kernels.rotation import matrix_to_axis_angle, matrix_to_quat, quat_to_matrix

__all__ = ["ArmIkSettings", "TorchArmIkResult", "TorchArmKinematics"]


class TorchArmIkResult(NamedTuple):
    """q (N, 7) within the limits [rad]; pos_err (N,) [m]; rot_err (N,) [rad] at q; iterations (N,) int32
    (updates applied); converged (N,) bool."""

    q: torch.Tensor
    pos_err: torch.Tensor
    rot_err: torch.Tensor
    iterations: torch.Tensor
    converged: torch.Tensor


class _Frames(NamedTuple):
    axes: torch.Tensor  # (N, 7, 3) joint z axes, world
    origins: torch.Tensor  # (N, 7, 3) joint frame origins, world [m]
    R_flange: torch.Tensor  # (N, 3, 3)
    p_flange: torch.Tensor  # (N, 3)
    R_tool: torch.Tensor  # (N, 3, 3)
    p_tool: torch.Tensor  # (N, 3)


class TorchArmKinematics:
    """The arm's kinematic model for torch tensors on any device.

    Build it from an ``ArmGeometry`` (``dsr.kernels.arm``), from a C++ ``dsr.kernels.ArmKinematics``
    (:meth:`from_kinematics`, the same constants), or like ``ArmKinematics`` with :meth:`from_description` and
    :meth:`wrist` (the IK frame is the hand's wrist frame).
    """

    def __init__(self, geometry: ArmGeometry):
        self.geometry = geometry
        self._cache: dict[tuple, dict[str, torch.Tensor]] = {}

    @classmethod
    def from_kinematics(cls, kinematics) -> "TorchArmKinematics":
        """Same model as a ``dsr.kernels.ArmKinematics`` (its ``.geometry``)."""
        return cls(kinematics.geometry)

    @classmethod
    def from_description(cls, desc=None, T_base_to_world=None, T_tool_to_flange=None) -> "TorchArmKinematics":
        """See ``dsr.kernels.ArmKinematics.from_description``."""
        return cls(ArmGeometry.from_description(desc, T_base_to_world, T_tool_to_flange))

    @classmethod
    def wrist(cls, desc=None, T_base_to_world=None) -> "TorchArmKinematics":
        """The arm with the wrist (hand root) frame as its IK frame, see ``dsr.kernels.ArmKinematics.wrist``."""
        from dsr.kernels.arm import ArmKinematics

        return cls.from_kinematics(ArmKinematics.wrist(desc, T_base_to_world))

    def constants(self, like: torch.Tensor) -> dict[str, torch.Tensor]:
        """The geometry as tensors on ``like``'s device and dtype (cached)."""
        key = (like.device, like.dtype)
        if key not in self._cache:
            g = self.geometry
            t = lambda x: torch.as_tensor(x, dtype=like.dtype, device=like.device)  # noqa: E731
            fa, fd, falpha = (float(x) for x in g.flange_dh)
            self._cache[key] = dict(
                a=[float(x) for x in g.a], d=[float(x) for x in g.d], ca=[float(x) for x in g.cos_alpha],
                sa=[float(x) for x in g.sin_alpha], flange=(fa, fd, math.cos(falpha), math.sin(falpha)),
                q_min=t(g.q_min), q_max=t(g.q_max), R_base=t(g.R_base_to_world), t_base=t(g.t_base_to_world),
                R_tool=t(g.R_tool_to_flange), t_tool=t(g.t_tool_to_flange))
        return self._cache[key]

    @property
    def q_min(self) -> torch.Tensor:
        """(7,) lower joint limits [rad], float64 CPU."""
        return torch.as_tensor(self.geometry.q_min)

    @property
    def q_max(self) -> torch.Tensor:
        """(7,) upper joint limits [rad], float64 CPU."""
        return torch.as_tensor(self.geometry.q_max)

    # ---- forward ------------------------------------------------------------------------------------------
    def _frames(self, q: torch.Tensor) -> _Frames:
        c = self.constants(q)
        n = q.shape[0]
        R = c["R_base"].expand(n, 3, 3)
        p = c["t_base"].expand(n, 3)
        cq, sq = torch.cos(q), torch.sin(q)
        axes, origins = [], []
        c0, c1, c2 = R[..., 0], R[..., 1], R[..., 2]
        for i in range(NUM_JOINTS):
            c0, c1, c2, p = _dh_step(c0, c1, c2, p, c["a"][i], c["d"][i], c["ca"][i], c["sa"][i],
                                     cq[:, i:i + 1], sq[:, i:i + 1])
            axes.append(c2)
            origins.append(p)
        fa, fd, fca, fsa = c["flange"]
        c0, c1, c2, p = _dh_step(c0, c1, c2, p, fa, fd, fca, fsa, 1.0, 0.0)
        R_f = torch.stack([c0, c1, c2], dim=-1)
        R_t = R_f @ c["R_tool"]
        p_t = p + (R_f @ c["t_tool"][:, None])[..., 0]
        return _Frames(torch.stack(axes, 1), torch.stack(origins, 1), R_f, p, R_t, p_t)

    def fk(self, q: torch.Tensor, frame: str = "tool") -> tuple[torch.Tensor, torch.Tensor]:
        """q (N, 7) [rad] -> position (N, 3) [m] and quaternion wxyz (N, 4) of ``frame`` ("tool" or "flange") in
        the world."""
        if frame not in ("tool", "flange"):
            raise ValueError(f"frame: expected 'tool' or 'flange', got {frame!r}")
        q = check(q, "q", (NUM_JOINTS,))
        fr = self._frames(q)
        if frame == "tool":
            return fr.p_tool, matrix_to_quat(fr.R_tool)
        return fr.p_flange, matrix_to_quat(fr.R_flange)

    def jacobian(self, q: torch.Tensor) -> torch.Tensor:
        """q (N, 7) -> geometric Jacobian (N, 6, 7) of the tool frame in the world, rows [linear; angular]."""
        q = check(q, "q", (NUM_JOINTS,))
        fr = self._frames(q)
        return _jacobian(fr.axes, fr.origins, fr.p_tool)

    # ---- inverse ------------------------------------------------------------------------------------------
    def ik(self, target_pos: torch.Tensor, target_quat: torch.Tensor, q_init: torch.Tensor,
           settings: ArmIkSettings | None = None, early_exit: bool = True, **overrides) -> TorchArmIkResult:
        """Damped-least-squares IK of the tool frame to target_pos (N, 3) [m], target_quat (N, 4) wxyz (world),
        warm-started at q_init (N, 7) (clamped to the limits first); the rules of ``ArmKinematics.ik``.

        ``settings`` (default ArmIkSettings()) may be overridden per field by keyword.

        ``early_exit`` (default True) works on the rows still iterating only, stops once every row has
        converged and skips the joint-locking re-solves when no row needs them. It reads a few flags and the
        active-row count from the device per iteration (host syncs; no tensor data leaves the device). False
        runs every row through all ``max_iterations`` and all locking passes with converged rows frozen: no host
        sync at all (CUDA-graph capturable), much more arithmetic. The results are the same either way.
        """
        s = settings or ArmIkSettings()
        if overrides:
            s = dataclasses.replace(s, **overrides)
        if int(s.max_iterations) < 0:
            raise ValueError(f"max_iterations: expected >= 0, got {s.max_iterations}")
        p_target = check(target_pos, "target_pos", (3,))
        n = p_target.shape[0]
        quat = check(target_quat, "target_quat", (4,), n=n, like=p_target)
        q = check(q_init, "q_init", (NUM_JOINTS,), n=n, like=p_target)
        c = self.constants(p_target)
        R_target = quat_to_matrix(quat)
        q = torch.clamp(q, c["q_min"], c["q_max"])
        pos_err = torch.zeros(n, dtype=q.dtype, device=q.device)
        rot_err = torch.zeros_like(pos_err)
        iterations = torch.zeros(n, dtype=torch.int32, device=q.device)
        converged = torch.zeros(n, dtype=torch.bool, device=q.device)
        active = torch.ones(n, dtype=torch.bool, device=q.device)
        max_it = int(s.max_iterations)
        for it in range(max_it + 1):
            last = it == max_it
            if early_exit:
                idx = torch.nonzero(active)[:, 0]
                if idx.numel() == 0:
                    break
                pe, re, done, q_new = self._iteration(q[idx], p_target[idx], R_target[idx], s, c, last, True)
                pos_err[idx], rot_err[idx], converged[idx] = pe, re, done
                q[idx] = q_new
                iterations[idx] += (~done).to(torch.int32) if not last else 0
                active[idx] = ~done
            else:
                pe, re, done, q_new = self._iteration(q, p_target, R_target, s, c, last, False)
                pos_err = torch.where(active, pe, pos_err)
                rot_err = torch.where(active, re, rot_err)
                step = active & ~done
                converged = converged | (active & done)
                if not last:
                    q = torch.where(step[:, None], q_new, q)
                    iterations = iterations + step.to(torch.int32)
                active = step
        return TorchArmIkResult(q, pos_err, rot_err, iterations, converged)

    def _iteration(self, q, p_target, R_target, s: ArmIkSettings, c: dict, last: bool, early: bool):
        """One IK update of the rows given: errors at q (N,), (N,), converged (N,) bool, and the updated q (N, 7)
        (equal to q where converged or when ``last``)."""
        fr = self._frames(q)
        e_pos = p_target - fr.p_tool
        e_rot = matrix_to_axis_angle(R_target @ fr.R_tool.transpose(1, 2))
        pos_err2 = torch.sum(e_pos * e_pos, -1)
        rot_err2 = torch.sum(e_rot * e_rot, -1)
        pos_err, rot_err = torch.sqrt(pos_err2), torch.sqrt(rot_err2)
        done = (pos_err < s.tol_position) & (rot_err < s.tol_rotation)
        if last:
            return pos_err, rot_err, done, q
        q_min, q_max = c["q_min"], c["q_max"]
        J = _jacobian(fr.axes, fr.origins, fr.p_tool)
        e = torch.cat([e_pos, e_rot], dim=-1)
        lambda2 = s.damping * s.damping + s.error_damping * 0.5 * (pos_err2 + rot_err2)
        A_damping = lambda2[:, None, None] * torch.eye(6, dtype=q.dtype, device=q.device)
        at_min, at_max = q <= q_min, q >= q_max
        dq = _damped_step(J, e, A_damping)
        # Lock the joints on a limit that the step would push further out and re-solve without them; the C++
        # kernel re-solves at most 6 times per update and keeps the last dq.
        if not early or bool((at_min | at_max).any()):
            locked = torch.zeros_like(at_min)
            for _ in range(NUM_JOINTS - 1):
                pushing = ~locked & ((at_min & (dq < 0.0)) | (at_max & (dq > 0.0)))
                any_new = pushing.any(dim=-1)
                if early and not bool(any_new.any()):
                    break
                locked = locked | pushing
                J_free = torch.where(locked[:, None, :], torch.zeros_like(J), J)
                dq = torch.where(any_new[:, None], _damped_step(J_free, e, A_damping), dq)
        largest = torch.amax(torch.abs(dq), dim=-1)
        over = largest > s.max_step
        dq = torch.where(over[:, None], dq * (s.max_step / torch.where(over, largest, 1.0))[:, None], dq)
        q_new = torch.where(done[:, None], q, torch.clamp(q + dq, q_min, q_max))
        return pos_err, rot_err, done, q_new


def _dh_step(c0, c1, c2, p, a, d, ca, sa, cq, sq):
    """Right-multiplies (R = [c0 c1 c2], p) by RotX(alpha) TransX(a) RotZ(q) TransZ(d), column by column and in
    the C++ operation order."""
    p = p + a * c0
    y = ca * c1 + sa * c2
    z = ca * c2 - sa * c1
    x_new = cq * c0 + sq * y
    y_new = cq * y - sq * c0
    return x_new, y_new, z, p + d * z


def _jacobian(axes, origins, p_tool):
    lever = p_tool[:, None, :] - origins
    ax, ay, az = axes.unbind(-1)
    lx, ly, lz = lever.unbind(-1)
    linear = torch.stack([ay * lz - az * ly, az * lx - ax * lz, ax * ly - ay * lx], dim=1)  # (N, 3, 7)
    return torch.cat([linear, axes.transpose(1, 2)], dim=1)


def _damped_step(J, e, A_damping):
    """dq = J^T (J J^T + lambda^2 I)^{-1} e by a batched Cholesky (no error check: no host sync)."""
    L, _ = torch.linalg.cholesky_ex(J @ J.transpose(1, 2) + A_damping)
    y = torch.cholesky_solve(e[..., None], L)
    return (J.transpose(1, 2) @ y)[..., 0]
