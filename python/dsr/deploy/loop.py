"""The whole deployment loop for one episode: move-to-start, then the 20 Hz policy and the 1 kHz stream, every
command through the SafetyLayer, into a RobotDriver (the SimulatedRobot in ``dsr deploy sim``)."""
from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field

import numpy as np

from dsr.deploy.driver import ObjectPoseEstimator, RobotDriver
from dsr.deploy.move_to_start import clamp_start, plan_move_to_start
from dsr.deploy.runtime import PolicyRuntime
from dsr.deploy.safety import SafetyLayer, Watchdog
from dsr.deploy.streaming import TaskSpaceStreamer

__all__ = ["EpisodeResult", "run_episode"]

log = logging.getLogger("dsr.deploy.loop")


@dataclass
class EpisodeResult:
    """One episode: the commands sent (K, 23) when recorded, the move-to-start's final command error [rad],
    the policy steps run, rejected outputs, wall time [s], and the object's final state (for the criterion)."""

    commands: np.ndarray | None
    move_error: float
    steps: int
    rejected: int
    wall_s: float
    object_pose: np.ndarray
    object_velocity: np.ndarray | None
    policy_step_s: list = field(default_factory=list)


def run_episode(driver: RobotDriver, estimator: ObjectPoseEstimator, runtime: PolicyRuntime,
                streamer: TaskSpaceStreamer, safety: SafetyLayer, watchdog: Watchdog | None = None,
                settle_s: float = 0.3, speed_fraction: float = 0.5, record: bool = False, on_policy_step=None,
                skip_policy_steps=()) -> EpisodeResult:
    """Runs one episode. ``on_policy_step(runtime, driver)`` is called after each policy step (e.g. the success
    tracker's update); ``skip_policy_steps``: policy steps (indices) whose output never arrives (a test of the
    watchdog: the stream runs dry and the arm stops smoothly)."""
    t0 = time.perf_counter()
    watchdog = watchdog or Watchdog()
    watchdog.reset()
    cmds = [] if record else None
    dt = driver.control_period

    def send(q_cmd, stop=False):
        q = safety.step(q_cmd, stop)
        driver.send_joint_command(q)
        if record:
            cmds.append(q.copy())

    state = driver.read_state()
    start = runtime.start(estimator.object_pose())
    safety.reset(state.q)
    q_start = clamp_start(start["q"], safety.effective_limits(0))
    plan = plan_move_to_start(safety.q[0], q_start, safety.effective_limits(0), speed_fraction=speed_fraction, dt=dt)
    for q in plan.samples:
        send(q)
    for _ in range(int(round(settle_s / dt))):
        send(q_start)
    move_error = float(np.max(np.abs(safety.q[0] - q_start)))
    streamer.reset(q_start[:7], start["wrist_pos"], start["wrist_quat"], start["tips_wrist"])
    step_times = []
    k = 0
    skip = set(skip_policy_steps)
    while not runtime.done:
        st = driver.read_state()
        held = False
        if k in skip:
            targets = "late"
        else:
            tp = time.perf_counter()
            targets = runtime.step(st.q[:7], st.q[7:], safety.q[0], estimator.object_pose())
            step_times.append(time.perf_counter() - tp)
            if targets is None:
                held = True
            else:
                streamer.push(*targets)
                watchdog.feed()
        for _ in range(streamer.substeps):
            q_ik = None if held else streamer.tick()
            expired = watchdog.tick()
            send(q_ik, stop=held or expired or q_ik is None)
        if targets == "late":  # the late step is skipped: the reference does not advance, the arm is stopped
            runtime.t += 1
        k += 1
        if on_policy_step is not None:
            on_policy_step(runtime, driver)
        if watchdog.tripped:
            safety.counters["watchdog_trips"] += 1
            for _ in range(int(round(settle_s / dt))):  # finish the smooth stop, then end the episode
                send(None, stop=True)
            break
    safety.summary()
    vel = driver.object_velocity() if hasattr(driver, "object_velocity") else None
    return EpisodeResult(np.array(cmds) if record else None, move_error, k, runtime.rejected,
                         time.perf_counter() - t0, estimator.object_pose(), vel, step_times)
