"""The safety layer: every joint command passes through it before it leaves the runtime (docs/deploy.md).

``SafetyLayer.step`` is a per-tick (1 kHz) jerk-limited tracking filter over B robots x n joints. Its output
stream q_k (the command) has, by construction, finite differences

    v_k = (q_k - q_{k-1}) / dt,   a_k = (v_k - v_{k-1}) / dt,   j_k = (a_k - a_{k-1}) / dt

inside the (soft) limits |j| <= J, |a| <= A, |v| <= V and q_min <= q <= q_max, for ANY input (NaN, Inf, jumps,
alternating extremes). Each tick it picks one jerk j per joint and integrates a_k = a + j dt, v_k = v + a_k dt,
q_k = q + v_k dt (the finite-difference semantic above, so the guarantee is about the emitted numbers):

1. desired jerk: a cascade tracking the input (position error -> velocity -> acceleration), with the input's own
   finite differences as feed-forward; when the filter is in sync with a feasible input it reproduces it exactly;
2. jerk box: j in [max(-J, (-A - a)/dt), min(J, (A - a)/dt)] keeps |j| <= J and |a_k| <= A (the box contains 0
   since |a| <= A, so it is never empty);
3. velocity braking: the next state must satisfy v_k + a_k^2 / (2 J) + a_k dt <= V for a_k > 0 (the velocity
   still gained while the acceleration is ramped down at -J) and the mirror bound, a closed-form jerk interval;
   the most negative jerk of the box decreases this bound (exact discrete identity, docs/deploy.md), so the set
   is invariant and, where the interval misses the box, that extreme is used;
4. position braking: the next state must satisfy q_k + D_up(v_k, a_k) + pad <= q_max, D_up the displacement of
   the time-optimal stop (jerk J, acceleration A), pad = 2 |v_k| dt + 2 |a_k| dt^2 absorbing the discretization (0 at rest),
   and the mirror bound for q_min. Where the desired jerk fails 4, the filter bisects toward the box's braking
   jerk and, if nothing passes, brakes at the box's limit (the stop maneuver itself).

Soft limits sit below the hard ones (Franka Panda: the robot description, docs/deploy.md): position 0.02 rad
(arm) / 0.01 rad (hand) inside, velocity, acceleration and jerk at 95 %. Every limit hit is counted
(``counters``) and logged (python logging: the onset of a run of hits at INFO, each hit at DEBUG; ``summary()`` for a WARNING per
episode).

Implementation: the arithmetic runs in the C++ kernel dsr._core.safety_filter_step (cpp/src/safety_filter.cpp: a
const SafetyFilterModel, a preallocated SafetyFilterState, no allocation per tick, ~1 us for 23 joints) by
default; its NumPy backend, operation for operation the same, is dsr.deploy.safety_numpy (``backend="numpy"``;
the NumPy reference the tests compare the kernel with). Both return per-tick hit counts (robots per event and
joint); the counters and the logging stay here.
"""
from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from dsr.deploy.safety_numpy import JOINT_EVENTS, ROW_EVENTS, FilterState, initial_state, stop_displacement
from dsr.deploy.safety_numpy import step as numpy_step

__all__ = ["JointLimits", "TrackerGains", "SafetyLayer", "Watchdog", "HAND_LIMITS", "MARGINS", "COUNTER_NAMES",
           "BACKENDS", "stop_displacement"]

log = logging.getLogger("dsr.deploy.safety")

# The Allegro-style hand has no published velocity/acceleration/jerk limits: conservative values for its
# position-controlled servos (documented in docs/deploy.md); positions come from the robot description.
HAND_LIMITS = {"v_max": 6.0, "a_max": 200.0, "j_max": 20000.0}  # rad/s, rad/s^2, rad/s^3

# Soft limits = hard limits less these margins (positions) or times these factors (derivatives).
MARGINS = {"arm_position": 0.02, "hand_position": 0.01, "velocity_factor": 0.95, "acceleration_factor": 0.95,
           "jerk_factor": 0.95}

COUNTER_NAMES = ("policy_output_clamped", "nonfinite_command", "position_target_clipped", "jerk_limited", "acceleration_limited",
                 "velocity_braking", "position_braking", "braking_conflict", "stop_ticks", "rejected_policy_output",
                 "watchdog_trips", "limit_violation")


@dataclass(frozen=True)
class JointLimits:
    """Per-joint limits, (n,) arrays: q_min, q_max [rad], v_max [rad/s], a_max [rad/s^2], j_max [rad/s^3]."""

    q_min: np.ndarray
    q_max: np.ndarray
    v_max: np.ndarray
    a_max: np.ndarray
    j_max: np.ndarray
    names: tuple = ()

    def __post_init__(self):
        n = np.asarray(self.q_min).shape
        for k in ("q_min", "q_max", "v_max", "a_max", "j_max"):
            a = np.asarray(getattr(self, k), dtype=np.float64)
            if a.shape != n or a.ndim != 1 or not np.all(np.isfinite(a)):
                raise ValueError(f"JointLimits.{k}: expected a finite ({n[0] if n else '?'},) array, got {a.shape}")
            object.__setattr__(self, k, a)
        if np.any(self.q_min >= self.q_max):
            raise ValueError("JointLimits: q_min must be < q_max")
        for k in ("v_max", "a_max", "j_max"):
            if np.any(getattr(self, k) <= 0):
                raise ValueError(f"JointLimits.{k}: must be > 0")

    @property
    def n(self) -> int:
        return self.q_min.shape[0]

    @classmethod
    def hard(cls, desc=None) -> "JointLimits":
        """The 23 hard limits: the arm's from the robot description (the Franka Panda values), the hand's
        positions from the description and HAND_LIMITS for its derivatives."""
        from dsr.robot.description import load_description

        desc = load_description() if desc is None else desc
        arm, hand = desc.arm, desc.hand
        if hand is None:
            raise ValueError(f"{desc.path}: has no hand section")
        h = lambda k: np.full(16, HAND_LIMITS[k])  # noqa: E731
        return cls(q_min=np.concatenate([arm.q_min, hand.q_min]), q_max=np.concatenate([arm.q_max, hand.q_max]),
                   v_max=np.concatenate([arm.dq_max, h("v_max")]), a_max=np.concatenate([arm.ddq_max, h("a_max")]),
                   j_max=np.concatenate([arm.dddq_max, h("j_max")]),
                   names=tuple(arm.joint_names) + tuple(hand.joint_names))

    @classmethod
    def soft(cls, desc=None, margins: dict | None = None) -> "JointLimits":
        """``hard()`` less ``MARGINS`` (or the given margins): what the filter enforces."""
        m = dict(MARGINS, **(margins or {}))
        unknown = set(m) - set(MARGINS)
        if unknown:
            raise ValueError(f"margins: unknown keys {sorted(unknown)}; known: {sorted(MARGINS)}")
        hard = cls.hard(desc)
        pos = np.concatenate([np.full(7, m["arm_position"]), np.full(16, m["hand_position"])])
        return cls(q_min=hard.q_min + pos, q_max=hard.q_max - pos, v_max=hard.v_max * m["velocity_factor"],
                   a_max=hard.a_max * m["acceleration_factor"], j_max=hard.j_max * m["jerk_factor"], names=hard.names)

    def scaled(self, factor: float) -> "JointLimits":
        """The same positions, derivatives times ``factor`` (e.g. the move-to-start planner's limits)."""
        return JointLimits(self.q_min, self.q_max, self.v_max * factor, self.a_max * factor, self.j_max * factor,
                           self.names)


@dataclass(frozen=True)
class TrackerGains:
    """The cascade producing the desired jerk (not part of the guarantee, only of the tracking quality).

    kq [1/s]: position error -> velocity correction (the sqrt law of a double integrator caps it far from the
    target); kv [1/s]: velocity error -> acceleration; sqrt_acc_fraction: the deceleration the sqrt law assumes,
    as a fraction of a_max. stop_kv [1/s], stop_fraction: the watchdog's smooth stop (velocity -> 0 with
    acceleration and jerk at stop_fraction of the limits).
    """

    kq: float = 20.0
    kv: float = 100.0
    sqrt_acc_fraction: float = 0.5
    stop_kv: float = 50.0
    stop_fraction: float = 0.5
    bisection_steps: int = 6


class Watchdog:
    """Counts 1 kHz ticks since the last policy step; expired after ``deadline_ticks`` ticks without one
    (a policy step is due every 50 ticks at 20 Hz; the default deadline allows 1 tick of slack)."""

    def __init__(self, deadline_ticks: int = 51):
        if int(deadline_ticks) < 1:
            raise ValueError(f"deadline_ticks: expected >= 1, got {deadline_ticks}")
        self.deadline_ticks = int(deadline_ticks)
        self.ticks_since_feed = 0
        self.tripped = False

    def feed(self) -> None:
        """A policy step arrived in time."""
        self.ticks_since_feed = 0

    def tick(self) -> bool:
        """One control tick; returns whether the deadline has passed (latched in ``tripped`` until reset)."""
        self.ticks_since_feed += 1
        if self.ticks_since_feed > self.deadline_ticks and not self.tripped:
            self.tripped = True
            log.warning("watchdog: no policy step for %d ticks: smooth stop", self.ticks_since_feed)
        return self.tripped

    def reset(self) -> None:
        self.ticks_since_feed = 0
        self.tripped = False


# Names whose "run of hits" flag is cleared by a tick without a hit (the others latch until reset()): the onset of
# a run is logged at INFO, the rest of the run at DEBUG.
_CLEARED_EVENTS = frozenset(JOINT_EVENTS[:-1])
BACKENDS = ("cpp", "numpy")


class SafetyLayer:
    """Jerk-limited tracking filter with braking checks for B robots x n joints (see the module docstring).

    Args:
        limits: the enforced (soft) limits, ``JointLimits.soft()`` by default.
        batch: B, the number of independent command streams (1 on a robot; many in tests).
        dt: the control period [s] (0.001: 1 kHz).
        gains: the tracking cascade.
        hard_limits: checked on every emitted command (a hit counts ``limit_violation`` and is logged at
            ERROR; by the construction above it never happens). Default ``JointLimits.hard()``.
        backend: "cpp" (the C++ kernel dsr._core.safety_filter_step, the default) or "numpy"
            (dsr.deploy.safety_numpy.step); both emit the same numbers and count the same hits.
    """

    def __init__(self, limits: JointLimits | None = None, batch: int = 1, dt: float = 0.001,
                 gains: TrackerGains = TrackerGains(), hard_limits: JointLimits | None = None,
                 backend: str = "cpp"):
        self.limits = limits or JointLimits.soft()
        self.hard = hard_limits or (JointLimits.hard() if limits is None else limits)
        self.batch, self.n, self.dt = int(batch), self.limits.n, float(dt)
        if not (self.dt > 0 and np.isfinite(self.dt)):
            raise ValueError(f"dt: expected a finite value > 0, got {dt!r}")
        if self.batch < 1:
            raise ValueError(f"batch: expected >= 1, got {batch!r}")
        if backend not in BACKENDS:
            raise ValueError(f"backend: expected one of {BACKENDS}, got {backend!r}")
        self.backend = backend
        self.gains = gains
        L = self.limits
        self.J, self.A, self.V = L.j_max, L.a_max, L.v_max
        self.counters = {k: 0 for k in COUNTER_NAMES}
        self._names = L.names or tuple(f"joint{i}" for i in range(self.n))
        self._ref: FilterState | None = None  # the numpy backend's state
        self._kernel_state = None  # the cpp backend's state (dsr._core.SafetyFilterState)
        self._hitting: dict | None = None  # per counter: inside a run of hits (None before reset)
        self._hitting_cleared = False  # whether any _CLEARED_EVENTS flag is set
        self._all_stop = np.ones(self.batch, bool)
        if backend == "cpp":
            from dsr import _core

            H = self.hard
            c = np.ascontiguousarray
            self._model = _core.SafetyFilterModel(
                c(L.q_min), c(L.q_max), c(L.v_max), c(L.a_max), c(L.j_max), c(H.q_min), c(H.q_max), c(H.v_max),
                c(H.a_max), dt=self.dt, kq=gains.kq, kv=gains.kv, sqrt_acc_fraction=gains.sqrt_acc_fraction,
                stop_kv=gains.stop_kv, stop_fraction=gains.stop_fraction, bisection_steps=gains.bisection_steps)
            self._kernel_step = _core.safety_filter_step
            self._kernel_state = _core.SafetyFilterState(self._model, self.batch)
            self._row_hits = self._kernel_state.row_hits[0]  # read-only views, updated by every tick
            self._joint_hits = self._kernel_state.joint_hits

    # -- state ----------------------------------------------------------------------------------------------
    def reset(self, q0) -> None:
        """Start at rest at q0 (B, n) or (n,). Raises ValueError outside the hard limits; between the soft and
        the hard limit, that row's soft limit is widened to q0 (logged), so the state starts inside its set."""
        q0 = np.array(np.broadcast_to(np.asarray(q0, dtype=np.float64), (self.batch, self.n)))
        if not np.all(np.isfinite(q0)):
            raise ValueError("q0: contains non-finite values")
        if np.any(q0 < self.hard.q_min) or np.any(q0 > self.hard.q_max):
            raise ValueError("q0: outside the hard joint limits")
        if np.any(q0 < self.limits.q_min) or np.any(q0 > self.limits.q_max):
            log.warning("q0: outside the soft limits (inside the hard ones): soft limits widened to q0 there")
        if self._kernel_state is not None:
            self._kernel_state.reset(self._model, np.ascontiguousarray(q0))
        else:
            self._ref = initial_state(q0, self.limits.q_min, self.limits.q_max)
        self._hitting = {}
        self._hitting_cleared = False

    def _state_array(self, name: str) -> np.ndarray:
        if self._hitting is None:
            raise RuntimeError("SafetyLayer: call reset(q0) first")
        if self._kernel_state is not None:
            return np.array(getattr(self._kernel_state, name))  # a snapshot, as the reference's arrays are
        return getattr(self._ref, name)

    def effective_limits(self, row: int = 0) -> JointLimits:
        """The soft limits of a row with its position limits as widened by reset()."""
        return JointLimits(self._state_array("q_min")[row].copy(), self._state_array("q_max")[row].copy(), self.V,
                           self.A, self.J, self._names)

    @property
    def q(self) -> np.ndarray:
        """(B, n) the last emitted command (a snapshot: the next step does not change it)."""
        return self._state_array("q")

    @property
    def v(self) -> np.ndarray:
        """(B, n) the emitted stream's last velocity (its finite difference) [rad/s]."""
        return self._state_array("v")

    @property
    def a(self) -> np.ndarray:
        """(B, n) the emitted stream's last acceleration (its second finite difference) [rad/s^2]."""
        return self._state_array("a")

    def count(self, name: str, hits: int = 1, detail: str = "") -> None:
        """Counts (and logs) an event of ``name`` (one of COUNTER_NAMES)."""
        if hits <= 0:
            return
        self.counters[name] += int(hits)
        first = self._hitting is None or not self._hitting.get(name, False)
        if self._hitting is not None:
            self._hitting[name] = True
            if name in _CLEARED_EVENTS:
                self._hitting_cleared = True
        (log.info if first else log.debug)("safety: %s x%d %s", name, hits, detail)

    def _record(self, row_hits, joint_hits) -> None:
        """Counters and log records of one tick's hit counts (the layout of dsr.deploy.safety_numpy.step):
        row_hits (2,) robots, joint_hits (7, n) robots per joint."""
        for e, name in enumerate(ROW_EVENTS):
            if row_hits[e]:
                self.count(name, int(row_hits[e]))
        totals = joint_hits.sum(axis=1).tolist()
        for e, name in enumerate(JOINT_EVENTS):
            if totals[e]:
                if name == "limit_violation":
                    log.error("safety: emitted a command beyond a hard limit (a bug)")
                self._count_joints(name, totals[e], joint_hits[e])
            elif name != "limit_violation":  # its flag latches (it is only ever looked at when it fires)
                self._hitting[name] = False
        self._hitting_cleared = any(self._hitting.get(k, False) for k in _CLEARED_EVENTS)

    def _count_joints(self, name: str, hits: int, per_joint: np.ndarray) -> None:
        """``count`` of ``hits`` joint-ticks, per_joint (n,) the robots hitting at each joint; the joints' names
        are formatted only when the record is emitted."""
        self.counters[name] += hits
        level = logging.DEBUG if self._hitting.get(name, False) else logging.INFO
        self._hitting[name] = True
        if log.isEnabledFor(level):
            joints = sorted({self._names[i] for i in np.flatnonzero(per_joint)})
            log.log(level, "safety: %s x%d %s", name, hits,
                    f"({', '.join(joints[:6])}{'...' if len(joints) > 6 else ''})")

    # -- the filter -----------------------------------------------------------------------------------------
    def step(self, q_cmd, stop=None) -> np.ndarray:
        """One control tick: the commanded joint positions q_cmd (B, n) or (n,) [rad] (NaN/Inf allowed: that
        row holds its last safe command and stops smoothly; None: hold the last command) and ``stop`` (B,) bool
        or a bool (the watchdog's or a rejected policy output's smooth stop) -> the safe command (B, n) or (n,)
        (a new array)."""
        if self._hitting is None:
            raise RuntimeError("SafetyLayer.step: call reset(q0) first")
        B, n = self.batch, self.n
        single = self.batch == 1 and (q_cmd is None or np.ndim(q_cmd) == 1)
        if self._kernel_state is None:
            out, row_hits, joint_hits = numpy_step(self._ref, q_cmd, stop, self.limits, self.hard, self.gains,
                                                   self.dt)
            self._record(row_hits, joint_hits)
            return out[0] if single else out
        if q_cmd is not None:
            if not (type(q_cmd) is np.ndarray and q_cmd.dtype == np.float64 and q_cmd.flags.c_contiguous and
                    (q_cmd.shape == (B, n) or (single and q_cmd.shape == (n,)))):
                q_cmd = np.ascontiguousarray(np.broadcast_to(np.asarray(q_cmd, dtype=np.float64), (B, n)))
        if stop is not None:
            if type(stop) is bool or isinstance(stop, np.bool_):
                stop = self._all_stop if stop else None
            else:
                stop = np.ascontiguousarray(np.broadcast_to(stop, (B,)), dtype=bool)
        out = np.empty((B, n))
        if self._kernel_step(self._model, self._kernel_state, q_cmd, stop, out) or self._hitting_cleared:
            self._record(self._row_hits, self._joint_hits)
        return out[0] if single else out

    def summary(self, what: str = "episode") -> dict:
        """The non-zero counters, logged at WARNING when there are any (INFO otherwise)."""
        hits = {k: v for k, v in self.counters.items() if v}
        (log.warning if hits else log.info)("safety: %s limit hits (joint-ticks): %s", what, hits or "none")
        return hits

    def reject_policy_output(self, reason: str) -> None:
        """Counts and logs a rejected policy output (the runtime then holds and stops smoothly)."""
        self.count("rejected_policy_output", 1, reason)
        log.warning("safety: policy output rejected (%s): holding the last safe command", reason)
