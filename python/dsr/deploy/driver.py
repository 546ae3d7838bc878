"""The robot driver interface: what a libfranka or ROS 2 bridge implements (there is no real driver here).

The runtime talks to the robot only through ``RobotDriver`` (23 joints: the Panda's 7, then the hand's 16 in
docs/conventions.md order) and to the object pose estimator through ``ObjectPoseEstimator``.

A libfranka bridge: ``franka::Robot::control`` with a ``JointPositions`` callback runs at 1 kHz; the bridge's
callback returns the latest command handed to ``send_joint_command`` (libfranka aborts on a command that breaks
a position/velocity/acceleration/jerk limit, which is why every command first goes through the SafetyLayer),
``read_state`` copies ``RobotState.q`` / ``dq`` and the hand's joint state; the hand's own driver (e.g. its CAN
or ROS 2 joint-trajectory interface) receives the last 16 entries. A ROS 2 bridge: publish the command on a
``ros2_control`` forward position controller at 1 kHz and read ``/joint_states``. ``send_joint_command`` must
return within the control period; a driver blocks there until the next tick (the simulator steps the physics).
"""
from __future__ import annotations

import abc
from typing import NamedTuple

import numpy as np

__all__ = ["RobotState", "RobotDriver", "ObjectPoseEstimator", "NUM_JOINTS"]

NUM_JOINTS = 23


class RobotState(NamedTuple):
    """q (23,) joint positions [rad], dq (23,) joint velocities [rad/s], time [s] since the driver started."""

    q: np.ndarray
    dq: np.ndarray
    time: float


class RobotDriver(abc.ABC):
    """A 1 kHz joint-position-controlled robot (arm 7 + hand 16)."""

    control_period: float = 0.001  #: s between commands
    num_joints: int = NUM_JOINTS

    @abc.abstractmethod
    def read_state(self) -> RobotState:
        """The latest measured state."""

    @abc.abstractmethod
    def send_joint_command(self, q: np.ndarray) -> None:
        """q (23,) [rad]: the next joint position command (already through the SafetyLayer); blocks until the
        next control tick."""

    def close(self) -> None:  # noqa: B027 - optional
        """Stops the control loop and releases the robot."""


class ObjectPoseEstimator(abc.ABC):
    """An external object pose estimate (e.g. FoundationPose)."""

    @abc.abstractmethod
    def object_pose(self) -> np.ndarray:
        """(7,) [position (3) m world, quaternion wxyz (4)]."""
