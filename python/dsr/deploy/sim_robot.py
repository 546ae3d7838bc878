"""A simulated robot at 1 kHz behind the RobotDriver interface: the task's MuJoCo scene (dsr.sim.scene.build_scene,
the same robot model as training) with the object, stepped once per command. It is also the object pose
estimator (the true pose: a perfect estimator) and exposes the object's velocity for the success criterion."""
from __future__ import annotations

import copy

import mujoco
import numpy as np

from dsr.deploy.driver import ObjectPoseEstimator, RobotDriver, RobotState
from dsr.sim.layout import SceneLayout

__all__ = ["SimulatedRobot"]


class SimulatedRobot(RobotDriver, ObjectPoseEstimator):
    """Args: task (a task name), control_period [s] (the physics timestep; 0.001), model/index (a compiled scene
    from build_scene; None: build it)."""

    def __init__(self, task: str, control_period: float = 0.001, model=None, index=None):
        if model is None:
            from dsr.sim.scene import build_scene

            model, index = build_scene(task)
        self.model = copy.copy(model)
        self.model.opt.timestep = float(control_period)
        self.control_period = float(control_period)
        self.index = index
        self.layout = SceneLayout.from_index(self.model, index)
        self.data = mujoco.MjData(self.model)
        lay = self.layout
        self._qpos_adr = np.concatenate([lay.arm_qpos_adr, lay.hand_qpos_adr])
        self._qvel_adr = np.concatenate([lay.arm_qvel_adr, lay.hand_qvel_adr])
        self.ticks = 0
        self.reset()

    def reset(self, q=None, object_pos=None, object_quat=None) -> None:
        """The home keyframe, then the robot at q (23,) (default: the keyframe's) at rest holding it, the object at
        object_pos (3,), object_quat (4,) wxyz (default: the keyframe's rest pose)."""
        d, lay = self.data, self.layout
        mujoco.mj_resetDataKeyframe(self.model, d, 0)
        if q is not None:
            d.qpos[self._qpos_adr] = np.asarray(q, dtype=np.float64)
        if object_pos is not None:
            d.qpos[lay.object_qpos_adr[:3]] = object_pos
        if object_quat is not None:
            d.qpos[lay.object_qpos_adr[3:]] = np.asarray(object_quat) / np.linalg.norm(object_quat)
        d.qvel[:] = 0.0
        d.ctrl[lay.actuator_ids] = d.qpos[self._qpos_adr]
        mujoco.mj_forward(self.model, d)
        self.ticks = 0

    def read_state(self) -> RobotState:
        d = self.data
        return RobotState(d.qpos[self._qpos_adr].copy(), d.qvel[self._qvel_adr].copy(), float(d.time))

    def send_joint_command(self, q) -> None:
        q = np.asarray(q, dtype=np.float64)
        if q.shape != (23,) or not np.all(np.isfinite(q)):
            raise ValueError(f"q: expected a finite (23,) command, got shape {q.shape}")
        self.data.ctrl[self.layout.actuator_ids] = q
        mujoco.mj_step(self.model, self.data)
        self.ticks += 1

    def object_pose(self) -> np.ndarray:
        return self.data.qpos[self.layout.object_qpos_adr].copy()

    def object_velocity(self) -> np.ndarray:
        """(6,) linear (world) [m/s], angular (object frame) [rad/s] (MuJoCo's free-joint layout)."""
        return self.data.qvel[self.layout.object_qvel_adr].copy()
