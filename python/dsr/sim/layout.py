"""Where the environment finds things in a scene: an adapter from the scene builder's ``SceneIndex``
(dsr.sim.scene) and the compiled model to the flat integer arrays the hot path indexes with.

The environment reads nothing from MjData but qpos, qvel and sensordata (see backend.py), so contacts come from
the scene's contact sensors: each zone (distal 4: thumb, index, middle, ring; medial 4; proximal 3) and each
collision-penalty link has a ``contact`` sensor of 4 numbers [number of contacts, Fx, Fy, Fz] (net force in the
world frame, the force the sensor's body exerts; the force *on* it is the negative).
"""
from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

__all__ = ["SceneLayout", "NUM_ZONES"]

NUM_ZONES = 11


@dataclass
class SceneLayout:
    """Integer addresses into qpos / qvel / ctrl / sensordata, and the scene constants the environment needs."""

    arm_qpos_adr: np.ndarray  # (7,)
    hand_qpos_adr: np.ndarray  # (16,), hand joint order of docs/conventions.md
    arm_qvel_adr: np.ndarray  # (7,)
    hand_qvel_adr: np.ndarray  # (16,)
    actuator_ids: np.ndarray  # (23,), arm then hand
    object_qpos_adr: np.ndarray  # (7,) free joint: pos 3, quat wxyz 4
    object_qvel_adr: np.ndarray  # (6,) linear 3 (world), angular 3
    object_body_id: int
    zone_force_cols: np.ndarray  # (11, 3) sensordata columns of the zone forces
    hand_force_cols: np.ndarray  # (Kh, 3) palm and non-zone hand links (the reward's S_fin)
    arm_force_cols: np.ndarray  # (Ka, 3) arm links 1-7 (S_bod)
    object_radius: float  # m, bounding sphere
    object_center_offset: np.ndarray  # (3,) sphere centre in the object frame
    base_pos: np.ndarray  # (3,) arm base in the world
    base_quat: np.ndarray  # (4,) wxyz
    palm_in_wrist: np.ndarray  # (3,) palm site position in the wrist (hand root) frame
    robot_body_ids: np.ndarray  # bodies of the arm and hand
    object_geom_ids: np.ndarray
    desk_geom_ids: np.ndarray  # table (and partition)
    robot_dof_ids: np.ndarray  # (23,) dofs of the arm and hand joints
    robot_joint_ids: np.ndarray  # (23,)

    @classmethod
    def from_index(cls, model: mujoco.MjModel, index) -> "SceneLayout":
        """From a dsr.sim.scene.SceneIndex (or any object with the same attributes)."""
        i64 = lambda x: np.asarray(x, dtype=np.int64).reshape(-1)  # noqa: E731
        arm_q, hand_q = i64(index.arm_qpos_adr), i64(index.hand_qpos_adr)
        arm_v, hand_v = i64(index.arm_qvel_adr), i64(index.hand_qvel_adr)
        act = i64(index.actuator_ids)
        if arm_q.size != 7 or hand_q.size != 16 or act.size != 23:
            raise ValueError(f"index: expected 7 arm, 16 hand joints and 23 actuators, got {arm_q.size}, {hand_q.size}, {act.size}")
        zones = i64(index.zone_sensor_adr)
        if zones.size != NUM_ZONES:
            raise ValueError(f"index.zone_sensor_adr: expected {NUM_ZONES} contact zones, got {zones.size}")
        cols = lambda adr: (i64(adr)[:, None] + np.arange(1, 4)).astype(np.int64)  # noqa: E731
        base = getattr(index, "T_base_to_world", None)
        if base is None:
            from dsr.sim.scene import ROBOT_BASE_POS, ROBOT_BASE_QUAT

            base = (ROBOT_BASE_POS, ROBOT_BASE_QUAT)
        base_pos, base_quat = (np.asarray(x, dtype=np.float64) for x in base)

        data = mujoco.MjData(model)
        mujoco.mj_kinematics(model, data)
        R_w = data.site_xmat[index.site_wrist].reshape(3, 3)
        palm_in_wrist = R_w.T @ (data.site_xpos[index.site_palm] - data.site_xpos[index.site_wrist])

        robot_dofs = np.concatenate([arm_v, hand_v])
        robot_joints = model.dof_jntid[robot_dofs].astype(np.int64)
        geoms = [i64(index.arm_geom_ids), i64(index.hand_nontip_geom_ids), i64(index.fingertip_geom_ids)]
        robot_bodies = np.unique(np.concatenate([model.geom_bodyid[g] for g in geoms] +
                                                [model.jnt_bodyid[robot_joints]])).astype(np.int64)
        desk = [int(index.table_geom_id)] + ([int(index.partition_geom_id)] if index.partition_geom_id >= 0 else [])
        return cls(
            arm_qpos_adr=arm_q, hand_qpos_adr=hand_q, arm_qvel_adr=arm_v, hand_qvel_adr=hand_v, actuator_ids=act,
            object_qpos_adr=i64(index.object_qpos_adr), object_qvel_adr=i64(index.object_qvel_adr),
            object_body_id=int(index.object_body_id), zone_force_cols=cols(zones),
            hand_force_cols=cols(index.hand_penalty_sensor_adr), arm_force_cols=cols(index.arm_penalty_sensor_adr),
            object_radius=float(index.object_bounding_radius),
            object_center_offset=np.zeros(3), base_pos=base_pos, base_quat=base_quat, palm_in_wrist=palm_in_wrist,
            robot_body_ids=robot_bodies, object_geom_ids=i64(index.object_geom_ids), desk_geom_ids=i64(desk),
            robot_dof_ids=robot_dofs, robot_joint_ids=robot_joints)

    def forces(self, sensordata: np.ndarray, cols: np.ndarray) -> np.ndarray:
        """sensordata (N, S) -> (N, K, 3) the forces on the sensors' bodies [N, world] at columns cols (K, 3)."""
        return -sensordata[:, cols]
