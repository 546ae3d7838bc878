"""Quintic task-space interpolation over one policy step (C++): 20 Hz policy -> 120 Hz physics, S = 6 substeps.

Boundary rule of a segment of duration T: p(0) = p0, p'(0) = v0 (the previous segment's end velocity),
p''(0) = 0; p(T) = p1, p'(T) = v1 = (p1 - p0) / T (secant rule), p''(T) = 0. Feeding v1 back as the next v0
makes position, velocity and acceleration continuous across policy steps. Rotations: R(t) = R0 exp(phi(t)), phi
the same quintic in R^3 from 0 to log(R0^T R1) with phi'(0) = w0 (body angular velocity); the body angular
velocity at T is exactly log(R0^T R1) / T in the frame R1, fed back as the next w0 (C1 on SO(3)).
Samples are at t_k = k T / S, k = 1..S (the last one is the target).
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np

from dsr import _core
from dsr.kernels._common import as_batch, prepare_out

__all__ = ["QuinticPositions", "QuinticRotations", "QuinticSamples", "quintic_positions", "quintic_rotations", "QuinticInterpolator"]


class QuinticPositions(NamedTuple):
    """pos, vel, acc (N, S, D) at t_k; v1 (N, D) end velocity."""

    pos: np.ndarray
    vel: np.ndarray
    acc: np.ndarray
    v1: np.ndarray


class QuinticRotations(NamedTuple):
    """quat_wxyz (N, S, 4) (w >= 0), ang_vel (N, S, 3) body frame, w1 (N, 3) end body angular velocity (frame R1)."""

    quat_wxyz: np.ndarray
    ang_vel: np.ndarray
    w1: np.ndarray


def _positive_int(x, name: str) -> int:
    if int(x) != x or int(x) < 1:
        raise ValueError(f"{name}: expected an integer >= 1, got {x!r}")
    return int(x)


def quintic_positions(p0, v0, p1, duration: float = 0.05, substeps: int = 6,
                      out: QuinticPositions | None = None) -> QuinticPositions:
    """p0 (N, D) start, v0 (N, D) start velocity, p1 (N, D) target -> QuinticPositions (written into ``out`` when
    given: preallocated arrays of the documented shapes)."""
    substeps = _positive_int(substeps, "substeps")
    a = np.asarray(p0)
    if a.ndim != 2:
        raise ValueError(f"p0: expected shape (N, D), got {a.shape}")
    n, dim = a.shape
    a, _ = as_batch(a, "p0", (dim,))
    v, _ = as_batch(v0, "v0", (dim,), n=n)
    b, _ = as_batch(p1, "p1", (dim,), n=n)
    o = out if out is not None else QuinticPositions(None, None, None, None)
    pos, vel, acc = (prepare_out(x, f"out.{name}", (n, substeps, dim)) for x, name in zip(o[:3], ("pos", "vel", "acc")))
    v1 = prepare_out(o.v1, "out.v1", (n, dim))
    _core.quintic_positions(a, v, b, float(duration), substeps, pos, vel, v1, acc)
    return QuinticPositions(pos, vel, acc, v1)


def quintic_rotations(q0_wxyz, w0, q1_wxyz, duration: float = 0.05, substeps: int = 6,
                      out: QuinticRotations | None = None) -> QuinticRotations:
    """q0_wxyz (N, 4) start, w0 (N, 3) start body angular velocity (rad/s), q1_wxyz (N, 4) target ->
    QuinticRotations (written into ``out`` when given)."""
    substeps = _positive_int(substeps, "substeps")
    q0, _ = as_batch(q0_wxyz, "q0_wxyz", (4,))
    n = q0.shape[0]
    w, _ = as_batch(w0, "w0", (3,), n=n)
    q1, _ = as_batch(q1_wxyz, "q1_wxyz", (4,), n=n)
    o = out if out is not None else QuinticRotations(None, None, None)
    quat = prepare_out(o.quat_wxyz, "out.quat_wxyz", (n, substeps, 4))
    ang_vel = prepare_out(o.ang_vel, "out.ang_vel", (n, substeps, 3))
    w1 = prepare_out(o.w1, "out.w1", (n, 3))
    _core.quintic_rotations(q0, w, q1, float(duration), substeps, quat, ang_vel, w1)
    return QuinticRotations(quat, ang_vel, w1)


class QuinticSamples(NamedTuple):
    """One interpolated policy step: positions (QuinticPositions) and wrist rotations (QuinticRotations)."""

    positions: QuinticPositions
    rotations: QuinticRotations


class QuinticInterpolator:
    """Per-env interpolation state across policy steps: the last targets (positions (N, D), wrist quaternion
    (N, 4) wxyz) and the end velocities v0 (N, D), w0 (N, 3) fed into the next segment.

    Call ``reset`` with the current task-space pose before the first ``step`` (velocities become zero).
    """

    def __init__(self, num_envs: int, position_dim: int = 15, duration: float = 0.05, substeps: int = 6):
        self.num_envs = int(num_envs)
        self.position_dim = _positive_int(position_dim, "position_dim")
        self.duration = float(duration)
        self.substeps = _positive_int(substeps, "substeps")
        if not (self.duration > 0 and np.isfinite(self.duration)):
            raise ValueError(f"duration: expected a finite value > 0, got {duration!r}")
        self.positions = np.zeros((self.num_envs, self.position_dim))
        self.quat_wxyz = np.tile(np.array([1.0, 0.0, 0.0, 0.0]), (self.num_envs, 1))
        self.v0 = np.zeros((self.num_envs, self.position_dim))
        self.w0 = np.zeros((self.num_envs, 3))

    def reset(self, env_ids=None, positions=None, quat_wxyz=None) -> None:
        """Sets the start pose of the selected envs (None: all; boolean mask or indices) and zeroes their
        velocities. positions (M, D) and quat_wxyz (M, 4) give the new start pose of those M envs (None: keep)."""
        ids = np.arange(self.num_envs) if env_ids is None else np.asarray(env_ids)
        if ids.dtype == bool:
            if ids.shape != (self.num_envs,):
                raise ValueError(f"env_ids: a boolean mask must have shape ({self.num_envs},), got {ids.shape}")
            ids = np.flatnonzero(ids)
        if ids.dtype.kind not in "iu" or ids.ndim > 1 or (ids.size and (ids.min() < 0 or ids.max() >= self.num_envs)):
            raise ValueError(f"env_ids: expected indices in [0, {self.num_envs}) or a boolean mask")
        ids = ids.reshape(-1)
        if positions is not None:
            self.positions[ids] = as_batch(positions, "positions", (self.position_dim,), n=ids.size)[0]
        if quat_wxyz is not None:
            q = as_batch(quat_wxyz, "quat_wxyz", (4,), n=ids.size)[0]
            norm = np.linalg.norm(q, axis=1, keepdims=True)
            if not np.all(norm > 1e-12):
                raise ValueError("quat_wxyz: zero-norm quaternion")
            self.quat_wxyz[ids] = q / norm
        self.v0[ids] = 0.0
        self.w0[ids] = 0.0

    def step(self, positions, quat_wxyz) -> QuinticSamples:
        """New targets positions (N, D) and quat_wxyz (N, 4) -> samples of this policy step; advances the state."""
        p1, _ = as_batch(positions, "positions", (self.position_dim,), n=self.num_envs)
        q1, _ = as_batch(quat_wxyz, "quat_wxyz", (4,), n=self.num_envs)
        pos = quintic_positions(self.positions, self.v0, p1, self.duration, self.substeps)
        rot = quintic_rotations(self.quat_wxyz, self.w0, q1, self.duration, self.substeps)
        # The targets themselves (not the last samples) start the next segment: w1 is expressed in frame R1.
        self.positions[...] = p1
        self.quat_wxyz[...] = q1 / np.linalg.norm(q1, axis=1, keepdims=True)
        self.v0[...] = pos.v1
        self.w0[...] = rot.w1
        return QuinticSamples(pos, rot)
