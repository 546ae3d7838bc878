"""Where the environment finds things in a scene: an adapter from the scene builder's ``SceneIndex`` (and the
compiled model) to the flat integer arrays the hot path indexes with.

The environment reads nothing from MjData but qpos, qvel and sensordata (see backend.py), so the contact zones
must be sensors: each of the 11 zones (distal 4: thumb, index, middle, ring; medial 4; proximal 3) is a MuJoCo
``contact`` sensor whose last three values are the net contact force [N] (data="force" or "found force",
reduce="netforce"), or a ``touch`` sensor (one value, the normal force magnitude, used as the force's z).
Optional arm contact sensors of the same kind give the arm collision forces of the reward's p_col.
"""
from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

__all__ = ["SceneLayout", "NUM_ZONES", "NON_FINGERTIP_ZONES"]

NUM_ZONES = 11
#: Medial 4 + proximal 3: the contact sensors on non-fingertip hand links (the reward's S_fin).
NON_FINGERTIP_ZONES = np.arange(4, 11)


def _get(index, *names, default=None, required=True):
    for n in names:
        if hasattr(index, n):
            v = getattr(index, n)
            if v is not None:
                return v
    if required and default is None:
        raise ValueError(f"index: the scene index has none of the attributes {names}")
    return default


def _sensor_force_columns(model: mujoco.MjModel, sensor_ids) -> np.ndarray:
    """(K, 3) sensordata columns of the force of each sensor; a touch sensor gives (-1, -1, adr) (z only)."""
    cols = np.empty((len(sensor_ids), 3), dtype=np.int64)
    for k, s in enumerate(np.asarray(sensor_ids, dtype=np.int64).reshape(-1)):
        adr, dim = int(model.sensor_adr[s]), int(model.sensor_dim[s])
        if model.sensor_type[s] == mujoco.mjtSensor.mjSENS_TOUCH or dim == 1:
            cols[k] = (-1, -1, adr)
        elif dim >= 3:
            cols[k] = (adr + dim - 3, adr + dim - 2, adr + dim - 1)
        else:
            raise ValueError(f"sensor {s}: a contact zone sensor needs 1 or >= 3 values, has {dim}")
    return cols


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
    zone_force_cols: np.ndarray  # (11, 3) sensordata columns (-1: always 0)
    arm_force_cols: np.ndarray  # (Ka, 3)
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
        i64 = lambda x: np.asarray(x, dtype=np.int64).reshape(-1)  # noqa: E731
        arm_q, hand_q = i64(_get(index, "arm_qpos_adr")), i64(_get(index, "hand_qpos_adr"))
        arm_v, hand_v = i64(_get(index, "arm_qvel_adr", "arm_dof_adr")), i64(_get(index, "hand_qvel_adr", "hand_dof_adr"))
        act = _get(index, "actuator_ids", required=False)
        if act is None:
            act = np.concatenate([i64(_get(index, "arm_actuator_ids")), i64(_get(index, "hand_actuator_ids"))])
        act = i64(act)
        if arm_q.size != 7 or hand_q.size != 16 or act.size != 23:
            raise ValueError(f"index: expected 7 arm, 16 hand joints and 23 actuators, got {arm_q.size}, {hand_q.size}, {act.size}")
        obj_q, obj_v = i64(_get(index, "object_qpos_adr")), i64(_get(index, "object_qvel_adr"))
        if obj_q.size == 1:
            obj_q = obj_q[0] + np.arange(7)
        if obj_v.size == 1:
            obj_v = obj_v[0] + np.arange(6)
        obj_body = int(_get(index, "object_body_id"))
        zones = _get(index, "contact_sensor_ids", "contact_zone_sensor_ids", "contact_zone_ids")
        zones = i64(zones)
        if zones.size != NUM_ZONES:
            raise ValueError(f"index: expected {NUM_ZONES} contact zones, got {zones.size}")
        arm_sensors = i64(_get(index, "arm_contact_sensor_ids", default=np.zeros(0), required=False))
        radius = float(_get(index, "object_radius", "object_bounding_radius"))
        center = np.asarray(_get(index, "object_center_offset", default=np.zeros(3), required=False), dtype=np.float64)
        base = _get(index, "T_base_to_world", "base_pose", default=None, required=False)
        if base is None:
            base_pos = np.asarray(_get(index, "base_pos", default=np.zeros(3), required=False), dtype=np.float64)
            base_quat = np.asarray(_get(index, "base_quat_wxyz", "base_quat", default=np.array([1.0, 0, 0, 0]), required=False), dtype=np.float64)
        elif hasattr(base, "pos"):
            base_pos, base_quat = np.asarray(base.pos, float), np.asarray(base.quat_wxyz, float)
        else:
            base_pos, base_quat = (np.asarray(x, float) for x in base)

        # palm offset from the compiled model at qpos0
        wrist_site = int(_get(index, "wrist_site_id"))
        palm_site = int(_get(index, "palm_site_id"))
        data = mujoco.MjData(model)
        mujoco.mj_kinematics(model, data)
        R_w = data.site_xmat[wrist_site].reshape(3, 3)
        palm_in_wrist = R_w.T @ (data.site_xpos[palm_site] - data.site_xpos[wrist_site])

        jnt_of_dof = model.dof_jntid
        robot_dofs = np.concatenate([arm_v, hand_v])
        robot_joints = jnt_of_dof[robot_dofs]
        robot_bodies = np.unique(model.jnt_bodyid[robot_joints])
        # every descendant body of the robot's joint bodies (the fixed links too)
        parent = model.body_parentid
        is_robot = np.zeros(model.nbody, dtype=bool)
        is_robot[robot_bodies] = True
        for b in range(model.nbody):
            p = b
            while p > 0 and not is_robot[p]:
                p = parent[p]
            if p > 0 and is_robot[p]:
                is_robot[b] = True
        root = robot_bodies.min()
        while parent[root] > 0:
            root = parent[root]
        for b in range(model.nbody):  # the arm's fixed base link(s)
            p = b
            while p > 0 and p != root:
                p = parent[p]
            if p == root and b > 0:
                is_robot[b] = True
        is_robot[obj_body] = False
        obj_geoms = np.flatnonzero(model.geom_bodyid == obj_body)
        desk = _get(index, "desk_geom_ids", "table_geom_ids", default=None, required=False)
        if desk is None:
            desk = np.flatnonzero((model.geom_bodyid == 0) & (model.geom_contype | model.geom_conaffinity > 0)
                                  & (model.geom_type != mujoco.mjtGeom.mjGEOM_PLANE))
        return cls(
            arm_qpos_adr=arm_q, hand_qpos_adr=hand_q, arm_qvel_adr=arm_v, hand_qvel_adr=hand_v, actuator_ids=act,
            object_qpos_adr=obj_q, object_qvel_adr=obj_v, object_body_id=obj_body,
            zone_force_cols=_sensor_force_columns(model, zones),
            arm_force_cols=_sensor_force_columns(model, arm_sensors) if arm_sensors.size else np.zeros((0, 3), np.int64),
            object_radius=radius, object_center_offset=center, base_pos=base_pos, base_quat=base_quat,
            palm_in_wrist=palm_in_wrist, robot_body_ids=np.flatnonzero(is_robot), object_geom_ids=obj_geoms,
            desk_geom_ids=i64(desk), robot_dof_ids=robot_dofs, robot_joint_ids=robot_joints)

    def forces(self, sensordata: np.ndarray, cols: np.ndarray) -> np.ndarray:
        """sensordata (N, S) -> (N, K, 3) forces at the columns ``cols`` (K, 3); -1 columns read as 0."""
        n = sensordata.shape[0]
        padded = np.concatenate([sensordata, np.zeros((n, 1))], axis=1)  # column -1 -> the zero column
        return padded[:, cols]
