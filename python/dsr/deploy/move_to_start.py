"""Move-to-start (App. E: the robot is brought to the reference's initial pose before each episode).

Ruckig plans a time-optimal, jerk-limited, time-synchronized rest-to-rest joint move from the current
configuration to the start configuration (IK of the reference's first wrist pose + hand IK of its fingertips,
clamped into the safety layer's soft limits) within ``speed_fraction`` of the soft limits; the plan's duration is
rounded up to whole control periods so that it is sampled exactly at 1 kHz, and every sample goes through the
same SafetyLayer as the policy's commands (in sync with a feasible plan the layer reproduces it exactly).
"""
from __future__ import annotations

import logging
from typing import NamedTuple

import numpy as np

from dsr.deploy.safety import JointLimits

__all__ = ["MovePlan", "plan_move_to_start", "clamp_start", "START_INSET"]

log = logging.getLogger("dsr.deploy.move_to_start")


class MovePlan(NamedTuple):
    """samples (K, n) [rad] at t = dt, 2 dt, ..., duration (the last is the target exactly); duration [s]."""

    samples: np.ndarray
    duration: float
    target: np.ndarray


START_INSET = 1e-3  # rad: the start configuration keeps this far inside the soft limits


def clamp_start(q_target, limits: JointLimits) -> np.ndarray:
    """The start configuration clamped into the soft position limits less START_INSET (logged when it moves)."""
    q = np.asarray(q_target, dtype=np.float64)
    c = np.clip(q, limits.q_min + START_INSET, limits.q_max - START_INSET)
    if np.any(c != q):
        log.warning("move-to-start: target clamped into the soft limits by up to %.4f rad", np.max(np.abs(c - q)))
    return c


def plan_move_to_start(q_current, q_target, limits: JointLimits | None = None, speed_fraction: float = 0.5,
                       dt: float = 0.001) -> MovePlan:
    """q_current, q_target (n,) [rad], the robot at rest at q_current -> the sampled jerk-limited move.

    limits: the soft limits (default JointLimits.soft()); the plan uses speed_fraction of their velocity,
    acceleration and jerk. Raises ValueError if either configuration is outside the position limits.
    """
    from ruckig import InputParameter, Result, Ruckig, Trajectory

    L = limits or JointLimits.soft()
    if not 0 < speed_fraction <= 1:
        raise ValueError(f"speed_fraction: expected in (0, 1], got {speed_fraction}")
    q0, q1 = (np.asarray(x, dtype=np.float64).reshape(-1) for x in (q_current, q_target))
    n = L.n
    for name, q in (("q_current", q0), ("q_target", q1)):
        if q.shape != (n,) or not np.all(np.isfinite(q)):
            raise ValueError(f"{name}: expected a finite ({n},) array, got {q.shape}")
        if np.any(q < L.q_min - 1e-12) or np.any(q > L.q_max + 1e-12):
            raise ValueError(f"{name}: outside the position limits")
    P = L.scaled(speed_fraction)
    inp = InputParameter(n)
    inp.current_position, inp.target_position = q0.tolist(), q1.tolist()
    inp.current_velocity = inp.current_acceleration = inp.target_velocity = inp.target_acceleration = [0.0] * n
    inp.max_velocity, inp.max_acceleration, inp.max_jerk = P.v_max.tolist(), P.a_max.tolist(), P.j_max.tolist()
    otg, traj = Ruckig(n), Trajectory(n)
    res = otg.calculate(inp, traj)
    if res not in (Result.Working, Result.Finished):
        raise ValueError(f"move-to-start: ruckig failed ({res})")
    steps = max(int(np.ceil(traj.duration / dt - 1e-9)), 1)
    if abs(steps * dt - traj.duration) > 1e-12:  # whole control periods: exact 1 kHz samples, the last at the target
        inp.minimum_duration = steps * dt
        res = otg.calculate(inp, traj)
        if res not in (Result.Working, Result.Finished):
            raise ValueError(f"move-to-start: ruckig failed ({res})")
    samples = np.array([traj.at_time(k * dt)[0] for k in range(1, steps + 1)])
    samples[-1] = q1
    return MovePlan(samples, steps * dt, q1)
