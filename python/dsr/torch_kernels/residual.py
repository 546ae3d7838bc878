"""Task-space residual integration in torch (mirror of ``cpp/src/residual.cpp``, paper Sec. 3.4, Table 6).

Residual layout (18 per env, docs/conventions.md): wrist position (3, world frame, m), wrist rotation vector
(3, rad; world or reference-wrist frame by ``rotation_composition``), fingertip positions 4 x 3 (thumb, index,
middle, ring; wrist frame, m). Per policy step and component j:

    u_c   = clamp(u_j, -action_clip, action_clip)   (non-finite u_j -> 0 and the row flagged; action_clip <= 0:
                                                     no clamp)
    u_f_j = alpha u_c + (1 - alpha) u_f_j            (EMA)
    d_j   = clamp(d_j + scale_j u_f_j dt, lower_j, upper_j)

Parameters are the same frozen dataclass as the C++ wrapper's (``dsr.kernels.residual.ResidualParams``).
"""
from __future__ import annotations

from typing import NamedTuple

import torch

from dsr.kernels.residual import RESIDUAL_DIM, ResidualParams
from dsr.torch_kernels._common import as_env_selection, check
from dsr.torch_kernels.rotation import axis_angle_to_matrix, matrix_to_quat, quat_to_matrix

__all__ = ["ResidualParams", "RefinedTarget", "residual_step", "residual_apply", "TorchResidualIntegrator"]


class RefinedTarget(NamedTuple):
    """wrist_pos (N, 3) world, wrist_quat (N, 4) wxyz w >= 0, fingertips (N, 12) wrist frame."""

    wrist_pos: torch.Tensor
    wrist_quat: torch.Tensor
    fingertips: torch.Tensor


def _validated(params: ResidualParams | None) -> ResidualParams:
    params = ResidualParams() if params is None else params
    params.to_core()  # the C++ validation: ValueError naming the field
    return params


_ROWS: dict[tuple, tuple[torch.Tensor, torch.Tensor, torch.Tensor]] = {}


def _rows(p: ResidualParams, like: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """(scale, lower, upper) as (18,) tensors on like's device and dtype, cached: a step uploads nothing."""
    key = (p.scale, p.lower, p.upper, like.device, like.dtype)
    if key not in _ROWS:
        _ROWS[key] = tuple(torch.as_tensor(x, dtype=like.dtype, device=like.device) for x in (p.scale, p.lower, p.upper))
    return _ROWS[key]


def residual_step(u: torch.Tensor, u_filtered: torch.Tensor, delta: torch.Tensor,
                  params: ResidualParams | None = None) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """One policy step, functional. u (N, 18) raw action; u_filtered, delta (N, 18) state (not modified).

    Returns:
        new u_filtered (N, 18), new delta (N, 18) within [lower, upper], nonfinite (N,) bool: rows of u with a NaN
        or infinite component (those components counted as 0).
    """
    p = _validated(params)
    u = check(u, "u", (RESIDUAL_DIM,))
    n = u.shape[0]
    u_filtered = check(u_filtered, "u_filtered", (RESIDUAL_DIM,), n=n, like=u)
    delta = check(delta, "delta", (RESIDUAL_DIM,), n=n, like=u)
    return _step(u, u_filtered, delta, p)


def _step(u, u_filtered, delta, p: ResidualParams):
    finite = torch.isfinite(u)
    a = torch.where(finite, u, torch.zeros_like(u))
    if p.action_clip > 0.0:
        a = torch.clamp(a, -p.action_clip, p.action_clip)
    big = torch.finfo(u.dtype).max
    # Capping the EMA keeps the state finite when the action clamp is off and two values near the dtype's max
    # would round to infinity (the C++ kernel does the same with DBL_MAX).
    f = torch.clamp(p.alpha * a + (1.0 - p.alpha) * u_filtered, -big, big)
    scale, lower, upper = _rows(p, u)
    d = torch.clamp(delta + scale * f * p.dt, lower, upper)
    return f, d, ~finite.all(dim=1)


def residual_apply(wrist_pos_ref: torch.Tensor, wrist_quat_ref: torch.Tensor, fingertips_ref: torch.Tensor,
                   delta: torch.Tensor, params: ResidualParams | None = None) -> RefinedTarget:
    """Reference plus residual. wrist_pos_ref (N, 3) world, wrist_quat_ref (N, 4) wxyz (normalized here),
    fingertips_ref (N, 12) wrist frame, delta (N, 18) -> RefinedTarget: wrist_pos_ref + delta[0:3],
    exp(dr) R_ref ("world") or R_ref exp(dr) ("local") as wxyz with w >= 0, fingertips_ref + delta[6:18]."""
    p = _validated(params)
    pos = check(wrist_pos_ref, "wrist_pos_ref", (3,))
    n = pos.shape[0]
    quat = check(wrist_quat_ref, "wrist_quat_ref", (4,), n=n, like=pos)
    tips = check(fingertips_ref, "fingertips_ref", (12,), n=n, like=pos)
    delta = check(delta, "delta", (RESIDUAL_DIM,), n=n, like=pos)
    return _apply(pos, quat, tips, delta, p)


def _apply(pos, quat, tips, delta, p: ResidualParams) -> RefinedTarget:
    R_ref = quat_to_matrix(quat)
    dR = axis_angle_to_matrix(delta[:, 3:6])
    R = dR @ R_ref if p.rotation_composition == "world" else R_ref @ dR
    return RefinedTarget(pos + delta[:, 0:3], matrix_to_quat(R), tips + delta[:, 6:18])


class TorchResidualIntegrator:
    """Per-env residual state on a device: ``u_filtered`` and ``delta`` (N, 18), ``nonfinite`` (N,) bool, with
    the semantics of ``dsr.kernels.ResidualIntegrator``; ``step`` updates the state in place and returns copies.

    Args:
        num_envs: N.
        params: ResidualParams (default: Table 6), validated.
        device, dtype: where the state lives (default CPU, float64).
    """

    def __init__(self, num_envs: int, params: ResidualParams | None = None, device=None,
                 dtype: torch.dtype = torch.float64):
        if int(num_envs) < 0:
            raise ValueError(f"num_envs: expected >= 0, got {num_envs}")
        self.num_envs = int(num_envs)
        self.params = _validated(params)
        self.u_filtered = torch.zeros((self.num_envs, RESIDUAL_DIM), dtype=dtype, device=device)
        self.delta = torch.zeros_like(self.u_filtered)
        self.nonfinite = torch.zeros(self.num_envs, dtype=torch.bool, device=self.u_filtered.device)

    def step(self, u: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """u (N, 18) raw policy action -> (delta (N, 18) copy, nonfinite (N,) bool copy)."""
        u = check(u, "u", (RESIDUAL_DIM,), n=self.num_envs, like=self.delta)
        f, d, flags = _step(u, self.u_filtered, self.delta, self.params)
        self.u_filtered.copy_(f)
        self.delta.copy_(d)
        self.nonfinite.copy_(flags)
        return d, flags.clone()

    def apply(self, wrist_pos_ref, wrist_quat_ref, fingertips_ref, delta=None) -> RefinedTarget:
        """Refined target from the reference and ``delta`` (N, 18), by default the current state."""
        pos = check(wrist_pos_ref, "wrist_pos_ref", (3,), n=self.num_envs, like=self.delta)
        quat = check(wrist_quat_ref, "wrist_quat_ref", (4,), n=self.num_envs, like=self.delta)
        tips = check(fingertips_ref, "fingertips_ref", (12,), n=self.num_envs, like=self.delta)
        d = self.delta if delta is None else check(delta, "delta", (RESIDUAL_DIM,), n=self.num_envs, like=self.delta)
        return _apply(pos, quat, tips, d, self.params)

    def reset(self, env_ids=None) -> None:
        """Zeroes the state of the selected envs: None (all), a boolean mask (N,) or integer indices."""
        sel = as_env_selection(env_ids, self.num_envs, self.delta.device)
        if sel is None:
            self.u_filtered.zero_()
            self.delta.zero_()
        elif sel.dtype == torch.bool:
            self.u_filtered.masked_fill_(sel[:, None], 0.0)
            self.delta.masked_fill_(sel[:, None], 0.0)
        else:
            self.u_filtered.index_fill_(0, sel, 0.0)
            self.delta.index_fill_(0, sel, 0.0)
