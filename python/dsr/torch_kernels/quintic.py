"""Quintic task-space interpolation over one policy step in torch (mirror of ``cpp/src/quintic.cpp``).

Segment of duration T sampled at t_k = k T / S, k = 1..S (the last sample is the target). Positions: p(0) = p0,
p'(0) = v0, p''(0) = 0, p(T) = p1, p'(T) = v1 = (p1 - p0) / T (secant rule), p''(T) = 0; with s = t / T,
e = p1 - p0, b(s) = 6 s^3 - 8 s^4 + 3 s^5: p(t) = p0 + e b(s) + v0 T (s - b(s)). Feeding v1 back as the next v0
makes positions C2 across policy steps. Rotations: R(t) = R0 exp(phi(t)), phi the same quintic from 0 to
log(R0^T R1) (the log of the relative quaternion, shortest arc) with phi'(0) = w0 (body angular velocity); the
body angular velocity w = J_r(phi) phi' at T is exactly log(R0^T R1) / T in the frame R1, fed back as the next w0
(C1 on SO(3)). Operations are in the C++ kernel's order so that float64 results agree to rounding.
"""
from __future__ import annotations

from typing import NamedTuple

import torch

from dsr.torch_kernels._common import as_env_selection, check
from dsr.torch_kernels.rotation import SMALL_ANGLE, quat_multiply

__all__ = ["QuinticPositions", "QuinticRotations", "QuinticSamples", "quintic_positions", "quintic_rotations",
           "TorchQuinticInterpolator"]


class QuinticPositions(NamedTuple):
    """pos, vel, acc (N, S, D) at t_k; v1 (N, D) end velocity."""

    pos: torch.Tensor
    vel: torch.Tensor
    acc: torch.Tensor
    v1: torch.Tensor


class QuinticRotations(NamedTuple):
    """quat_wxyz (N, S, 4) (w >= 0), ang_vel (N, S, 3) body frame, w1 (N, 3) end body angular velocity (frame R1)."""

    quat_wxyz: torch.Tensor
    ang_vel: torch.Tensor
    w1: torch.Tensor


class QuinticSamples(NamedTuple):
    """One interpolated policy step: positions (QuinticPositions) and wrist rotations (QuinticRotations)."""

    positions: QuinticPositions
    rotations: QuinticRotations


def _timing(duration, substeps) -> tuple[float, int]:
    if isinstance(substeps, bool) or int(substeps) != substeps or int(substeps) < 1:
        raise ValueError(f"substeps: expected an integer >= 1, got {substeps!r}")
    T = float(duration)
    if not (T > 0.0 and T < float("inf")):
        raise ValueError(f"duration: expected a finite value > 0, got {duration!r}")
    return T, int(substeps)


_BLEND_CACHE: dict[tuple, dict[str, torch.Tensor]] = {}


def _blend(substeps: int, T: float, like: torch.Tensor) -> dict[str, torch.Tensor]:
    """Blend coefficients per sample, (1, S, 1) each, computed in double as the C++ BlendTable, then cast; cached
    per device and dtype, so that a step uploads nothing."""
    key = (substeps, T, like.device, like.dtype)
    if key not in _BLEND_CACHE:
        _BLEND_CACHE[key] = _blend_table(substeps, T, like)
    return _BLEND_CACHE[key]


def _blend_table(substeps: int, T: float, like: torch.Tensor) -> dict[str, torch.Tensor]:
    rows = {k: [] for k in ("b", "s_minus_b", "T_s_minus_b", "db", "one_minus_db", "ddb")}
    for k in range(1, substeps + 1):
        s = k / substeps
        b = s * s * s * (6.0 + s * (-8.0 + 3.0 * s))
        db = s * s * (18.0 + s * (-32.0 + 15.0 * s))
        rows["b"].append(b)
        rows["db"].append(db)
        rows["ddb"].append(s * (36.0 + s * (-96.0 + 60.0 * s)))
        rows["s_minus_b"].append(s - b)
        rows["T_s_minus_b"].append(T * (s - b))
        rows["one_minus_db"].append(1.0 - db)
    return {k: torch.tensor(v, dtype=like.dtype, device=like.device)[None, :, None] for k, v in rows.items()}


def quintic_positions(p0: torch.Tensor, v0: torch.Tensor, p1: torch.Tensor, duration: float = 0.05,
                      substeps: int = 6) -> QuinticPositions:
    """p0 (N, D) start, v0 (N, D) start velocity, p1 (N, D) target -> QuinticPositions."""
    T, S = _timing(duration, substeps)
    p0 = check(p0, "p0", (None,))
    n, dim = p0.shape
    v0 = check(v0, "v0", (dim,), n=n, like=p0)
    p1 = check(p1, "p1", (dim,), n=n, like=p0)
    bl = _blend(S, T, p0)
    e = p1 - p0
    v_T = v0 * T
    e_over_T = e / T
    a, v, e3, vT3, eT3 = p0[:, None], v0[:, None], e[:, None], v_T[:, None], e_over_T[:, None]
    pos = a + e3 * bl["b"] + vT3 * bl["s_minus_b"]
    vel = eT3 * bl["db"] + v * bl["one_minus_db"]
    acc = (eT3 - v) * bl["ddb"] / T
    return QuinticPositions(pos, vel, acc, e_over_T)


def _quat_log(q: torch.Tensor) -> torch.Tensor:
    """Rotation vector of the unit quaternion q (..., 4), shortest arc (the sign with w >= 0 is used)."""
    q = torch.where(q[..., :1] < 0.0, -q, q)
    w, v = q[..., 0], q[..., 1:]
    vnorm2 = torch.sum(v * v, -1)
    small = vnorm2 < 0.25 * SMALL_ANGLE * SMALL_ANGLE
    r2 = vnorm2 / (w * w)
    vnorm = torch.sqrt(torch.where(small, torch.ones_like(vnorm2), vnorm2))
    scale = torch.where(small, (2.0 / w) * (1.0 - r2 / 3.0 + r2 * r2 / 5.0), 2.0 * torch.atan2(vnorm, w) / vnorm)
    return scale[..., None] * v


def _cross(a, b):
    ax, ay, az = a.unbind(-1)
    bx, by, bz = b.unbind(-1)
    return torch.stack([ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx], dim=-1)


def quintic_rotations(q0_wxyz: torch.Tensor, w0: torch.Tensor, q1_wxyz: torch.Tensor, duration: float = 0.05,
                      substeps: int = 6) -> QuinticRotations:
    """q0_wxyz (N, 4) start, w0 (N, 3) start body angular velocity [rad/s], q1_wxyz (N, 4) target ->
    QuinticRotations. Quaternions are normalized here."""
    T, S = _timing(duration, substeps)
    q0 = check(q0_wxyz, "q0_wxyz", (4,))
    n = q0.shape[0]
    w0 = check(w0, "w0", (3,), n=n, like=q0)
    q1 = check(q1_wxyz, "q1_wxyz", (4,), n=n, like=q0)
    q0 = q0 / torch.sqrt(torch.sum(q0 * q0, -1, keepdim=True))
    q1 = q1 / torch.sqrt(torch.sum(q1 * q1, -1, keepdim=True))
    q0_conj = torch.cat([q0[:, :1], -q0[:, 1:]], dim=-1)
    phi_end = _quat_log(quat_multiply(q0_conj, q1))
    phi_end_over_T = phi_end / T
    bl = _blend(S, T, q0)
    pe, peT, om = phi_end[:, None], phi_end_over_T[:, None], w0[:, None]
    phi = pe * bl["b"] + om * bl["T_s_minus_b"]
    phi_dot = peT * bl["db"] + om * bl["one_minus_db"]
    theta2 = torch.sum(phi * phi, -1)
    small = theta2 < SMALL_ANGLE * SMALL_ANGLE
    theta = torch.sqrt(torch.where(small, torch.ones_like(theta2), theta2))
    sin_half, cos_half_big = torch.sin(0.5 * theta), torch.cos(0.5 * theta)
    cos_half = torch.where(small, 1.0 - theta2 / 8.0 + theta2 * theta2 / 384.0, cos_half_big)
    sin_half_over_theta = torch.where(small, 0.5 - theta2 / 48.0 + theta2 * theta2 / 3840.0, sin_half / theta)
    jb = torch.where(small, 0.5 - theta2 / 24.0, 2.0 * sin_half_over_theta * sin_half_over_theta)
    jc = torch.where(small, 1.0 / 6.0 - theta2 / 120.0,
                     (theta - 2.0 * sin_half * cos_half_big) / (theta2 * theta))
    q_exp = torch.cat([cos_half[..., None], sin_half_over_theta[..., None] * phi], dim=-1)
    q = quat_multiply(q0[:, None], q_exp)
    q = torch.where(q[..., :1] < 0.0, -q, q)
    c1 = _cross(phi, phi_dot)
    c2 = _cross(phi, c1)
    ang_vel = phi_dot - jb[..., None] * c1 + jc[..., None] * c2
    return QuinticRotations(q, ang_vel, phi_end_over_T)


class TorchQuinticInterpolator:
    """Per-env interpolation state on a device, with the semantics of ``dsr.kernels.QuinticInterpolator``: the
    last targets ``positions`` (N, D), ``quat_wxyz`` (N, 4) and the end velocities ``v0`` (N, D), ``w0`` (N, 3)
    fed into the next segment. Call ``reset`` with the current task-space pose before the first ``step``.
    """

    def __init__(self, num_envs: int, position_dim: int = 15, duration: float = 0.05, substeps: int = 6,
                 device=None, dtype: torch.dtype = torch.float64):
        self.duration, self.substeps = _timing(duration, substeps)
        if isinstance(position_dim, bool) or int(position_dim) != position_dim or int(position_dim) < 1:
            raise ValueError(f"position_dim: expected an integer >= 1, got {position_dim!r}")
        self.num_envs, self.position_dim = int(num_envs), int(position_dim)
        self.positions = torch.zeros((self.num_envs, self.position_dim), dtype=dtype, device=device)
        self.quat_wxyz = torch.zeros((self.num_envs, 4), dtype=dtype, device=self.positions.device)
        self.quat_wxyz[:, 0] = 1.0
        self.v0 = torch.zeros_like(self.positions)
        self.w0 = torch.zeros((self.num_envs, 3), dtype=dtype, device=self.positions.device)

    def reset(self, env_ids=None, positions=None, quat_wxyz=None) -> None:
        """Sets the start pose of the selected envs and zeroes their velocities.

        env_ids: None (all), integer indices (M,) or a boolean mask (N,). positions (M, D) and quat_wxyz (M, 4)
        (None: keep) give the new start pose of those M envs; with a mask they may also be full (N, ...) tensors,
        of which the masked rows are taken (no host sync).
        """
        sel = as_env_selection(env_ids, self.num_envs, self.positions.device)
        for name, state, value, width in (("positions", self.positions, positions, self.position_dim),
                                          ("quat_wxyz", self.quat_wxyz, quat_wxyz, 4)):
            if value is None:
                continue
            value = check(value, name, (width,), like=state)
            if name == "quat_wxyz":
                norm = torch.sqrt(torch.sum(value * value, -1, keepdim=True))
                if value.device.type == "cpu" and not bool(torch.all(norm > 1e-12)):
                    raise ValueError("quat_wxyz: zero-norm quaternion")
                value = value / norm
            self._assign(sel, state, value, name)
        for state in (self.v0, self.w0):
            if sel is None:
                state.zero_()
            elif sel.dtype == torch.bool:
                state.masked_fill_(sel[:, None], 0.0)
            else:
                state.index_fill_(0, sel, 0.0)

    def _assign(self, sel, state: torch.Tensor, value: torch.Tensor, name: str) -> None:
        if sel is None:
            if value.shape[0] != self.num_envs:
                raise ValueError(f"{name}: expected batch size N = {self.num_envs}, got {value.shape[0]}")
            state.copy_(value)
        elif sel.dtype == torch.bool:
            if value.shape[0] == self.num_envs:
                state.copy_(torch.where(sel[:, None], value, state))
            else:
                if value.device.type == "cpu" and value.shape[0] != int(sel.sum()):
                    raise ValueError(f"{name}: expected one row per selected env ({int(sel.sum())}) or N = "
                                     f"{self.num_envs} rows, got {value.shape[0]}")
                state.masked_scatter_(sel[:, None].expand_as(state), value)
        else:
            if value.shape[0] != sel.numel():
                raise ValueError(f"{name}: expected batch size M = {sel.numel()} (from env_ids), got {value.shape[0]}")
            state.index_copy_(0, sel, value)

    def step(self, positions: torch.Tensor, quat_wxyz: torch.Tensor) -> QuinticSamples:
        """New targets positions (N, D) and quat_wxyz (N, 4) -> samples of this policy step; advances the state."""
        p1 = check(positions, "positions", (self.position_dim,), n=self.num_envs, like=self.positions)
        q1 = check(quat_wxyz, "quat_wxyz", (4,), n=self.num_envs, like=self.positions)
        pos = quintic_positions(self.positions, self.v0, p1, self.duration, self.substeps)
        rot = quintic_rotations(self.quat_wxyz, self.w0, q1, self.duration, self.substeps)
        # The targets themselves (not the last samples) start the next segment: w1 is expressed in frame R1.
        self.positions.copy_(p1)
        self.quat_wxyz.copy_(q1 / torch.sqrt(torch.sum(q1 * q1, -1, keepdim=True)))
        self.v0.copy_(pos.v1)
        self.w0.copy_(rot.w1)
        return QuinticSamples(pos, rot)
