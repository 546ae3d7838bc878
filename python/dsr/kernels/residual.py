"""Task-space residual action integration (C++), paper Sec. 3.4 and Table 6.

Residual layout (18 per env): wrist position (3, world frame, m), wrist rotation vector (3, rad), fingertip
positions 4 x 3 (thumb, index, middle, ring; wrist frame, m).

Per policy step and component: u is first clamped to [-action_clip, action_clip] (non-finite components of u
count as 0 and flag the row), then ``u_f = alpha u + (1 - alpha) u_f`` and
``delta = clip(delta + scale * u_f * dt, lower, upper)``.
"""
from __future__ import annotations

import dataclasses
import math
from typing import NamedTuple

import numpy as np

from dsr import _core
from dsr.kernels._common import as_batch, prepare_out

__all__ = ["RESIDUAL_DIM", "ResidualParams", "ResidualIntegrator", "RefinedTarget"]

RESIDUAL_DIM = 18
_DEG = math.pi / 180.0


def _blocks(wrist_position: float, wrist_rotation: float, fingertip_position: float) -> tuple[float, ...]:
    return (wrist_position,) * 3 + (wrist_rotation,) * 3 + (fingertip_position,) * 12


@dataclasses.dataclass(frozen=True)
class ResidualParams:
    """Residual integration parameters; the defaults are the paper's (Table 6).

    Attributes:
        alpha: EMA coefficient, 0 < alpha <= 1.
        dt: policy time step, s.
        scale: (18,) per-component scale: 0.02 m, 5 deg (in rad), 0.03 m.
        lower, upper: (18,) residual bounds: +-0.10 m, +-40 deg (in rad), +-0.05 m; lower <= 0 <= upper.
        action_clip: the raw action is clamped to [-action_clip, action_clip]; <= 0 disables the clamp.
        rotation_composition: "world" (R = exp(dr) R_ref) or "local" (R = R_ref exp(dr)).
    """

    alpha: float = 0.8
    dt: float = 0.05
    scale: tuple[float, ...] = _blocks(0.02, 5.0 * _DEG, 0.03)
    lower: tuple[float, ...] = _blocks(-0.10, -40.0 * _DEG, -0.05)
    upper: tuple[float, ...] = _blocks(0.10, 40.0 * _DEG, 0.05)
    action_clip: float = 1.0
    rotation_composition: str = "world"

    def to_core(self) -> "_core.ResidualParams":
        """The C++ parameters, validated (ValueError naming the field)."""
        if self.rotation_composition not in ("world", "local"):
            raise ValueError(f"ResidualParams.rotation_composition: expected 'world' or 'local', got {self.rotation_composition!r}")
        p = _core.ResidualParams()
        p.alpha, p.dt, p.action_clip = float(self.alpha), float(self.dt), float(self.action_clip)
        p.scale, p.lower, p.upper = (np.asarray(x, dtype=np.float64) for x in (self.scale, self.lower, self.upper))
        p.rotation_composition = _core.RotationComposition.WORLD if self.rotation_composition == "world" else _core.RotationComposition.LOCAL
        p.validate()
        return p


class RefinedTarget(NamedTuple):
    """Reference plus residual: wrist_pos (N, 3) world, wrist_quat (N, 4) wxyz w >= 0, fingertips (N, 12) wrist frame."""

    wrist_pos: np.ndarray
    wrist_quat: np.ndarray
    fingertips: np.ndarray


class ResidualIntegrator:
    """Holds the per-env state (u_filtered, delta: (N, 18)) and runs the C++ integrator on it.

    ``u_filtered`` and ``delta`` are the live state arrays; ``step`` returns copies.
    """

    def __init__(self, num_envs: int, params: ResidualParams | None = None):
        if int(num_envs) < 0:
            raise ValueError(f"num_envs: expected >= 0, got {num_envs}")
        self.num_envs = int(num_envs)
        self.params = params if params is not None else ResidualParams()
        self._kernel = _core.ResidualIntegrator(self.params.to_core())
        self.u_filtered = np.zeros((self.num_envs, RESIDUAL_DIM))
        self.delta = np.zeros((self.num_envs, RESIDUAL_DIM))
        self.nonfinite = np.zeros(self.num_envs, dtype=np.uint8)

    def step(self, u) -> tuple[np.ndarray, np.ndarray]:
        """u (N, 18) raw policy action -> (delta (N, 18) copy, nonfinite (N,) bool: rows of u with NaN/inf,
        whose non-finite components were treated as 0)."""
        u_arr, _ = as_batch(u, "u", (RESIDUAL_DIM,), n=self.num_envs)
        self._kernel.step(u_arr, self.u_filtered, self.delta, self.nonfinite)
        return self.delta.copy(), self.nonfinite.astype(bool)

    def apply(self, wrist_pos_ref, wrist_quat_ref, fingertips_ref, delta=None, out: RefinedTarget | None = None) -> RefinedTarget:
        """Refined target from the reference (wrist_pos_ref (N, 3) world, wrist_quat_ref (N, 4) wxyz,
        fingertips_ref (N, 12) wrist frame) and delta (N, 18), by default the integrator's current state."""
        pos, _ = as_batch(wrist_pos_ref, "wrist_pos_ref", (3,), n=self.num_envs)
        quat, _ = as_batch(wrist_quat_ref, "wrist_quat_ref", (4,), n=self.num_envs)
        tips, _ = as_batch(fingertips_ref, "fingertips_ref", (12,), n=self.num_envs)
        d = self.delta if delta is None else as_batch(delta, "delta", (RESIDUAL_DIM,), n=self.num_envs)[0]
        n = self.num_envs
        res = RefinedTarget(
            prepare_out(None if out is None else out.wrist_pos, "out.wrist_pos", (n, 3)),
            prepare_out(None if out is None else out.wrist_quat, "out.wrist_quat", (n, 4)),
            prepare_out(None if out is None else out.fingertips, "out.fingertips", (n, 12)),
        )
        self._kernel.apply(pos, quat, tips, d, *res)
        return res

    def reset(self, env_ids=None) -> None:
        """Zeroes the state of the selected envs: None (all), a boolean mask (N,) or integer indices."""
        if env_ids is None:
            ids = np.arange(self.num_envs, dtype=np.int64)
        else:
            arr = np.asarray(env_ids)
            if arr.dtype == bool:
                if arr.shape != (self.num_envs,):
                    raise ValueError(f"env_ids: a boolean mask must have shape ({self.num_envs},), got {arr.shape}")
                ids = np.flatnonzero(arr).astype(np.int64)
            elif arr.dtype.kind in "iu" and arr.ndim <= 1:
                ids = np.ascontiguousarray(arr.reshape(-1), dtype=np.int64)
            else:
                raise ValueError(f"env_ids: expected None, a boolean mask (N,) or integer indices, got {arr.dtype} {arr.shape}")
        _core.ResidualIntegrator.reset(self.u_filtered, self.delta, ids)
