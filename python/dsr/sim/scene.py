"""Task scenes: the robot + a table (+ a partition where the task has one) + the task object on a free joint
(a built-in primitive shape, or mesh geoms whose meshes are assets of the scene: dsr.tasks.objects).

``build_scene(task)`` returns the compiled ``mujoco.MjModel`` and a :class:`SceneIndex` of integer index
arrays, so that the batched environment reads and writes MuJoCo state by fancy indexing (no name look-ups on
the hot path). World frame: z up, the table top is z = 0, the arm base (link0) stands on the table at
``ROBOT_BASE_POS`` (the HOI data's frame: objects near (0.55, 0), the person/robot on the -x side).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from dsr.robot.description import RobotDescription, load_description
from dsr.robot.mjcf import (CONTACT_ZONES, FINGER_LABELS, ActuatorGains, build_robot_mjcf, robot_defaults_xml,
                            site_names)
from dsr.tasks.config import TaskConfig, TaskConfigError, load_task_config
from dsr.tasks.objects import task_object

__all__ = ["ContactSettings", "contact_settings_from_dict", "SceneIndex", "build_scene", "scene_xml", "read_contacts", "ROBOT_BASE_POS",
           "ROBOT_BASE_QUAT", "TABLE_HALF", "CONTACT_FORCE_SCALE", "CONTACT_THRESHOLD"]

#: The arm base (link0) in the world [m] / wxyz: on the table top, facing +x.
ROBOT_BASE_POS = np.array([0.0, 0.0, 0.0])
ROBOT_BASE_QUAT = np.array([1.0, 0.0, 0.0, 0.0])
TABLE_HALF = np.array([0.8, 0.8])  # [m] the visual extent of the table plane (collision: the infinite plane)
#: The normalized contact force is F / max(CONTACT_FORCE_SCALE, |F|): unit-free, at most 1 in norm.
CONTACT_FORCE_SCALE = 10.0  # [N]
#: A zone is in contact (b = 1) when its net contact force exceeds this [N].
CONTACT_THRESHOLD = 0.05

_SOLVERS = ("Newton", "CG", "PGS")
_CONES = ("pyramidal", "elliptic")


@dataclass(frozen=True)
class ContactSettings:
    """MuJoCo solver and contact options of a scene (the contact-settings study: benchmarks/contact_settings.py;
    the defaults are the chosen settings, see README).

    solver: "Newton", "CG" or "PGS"; cone: "pyramidal" or "elliptic"; condim: 1, 3, 4 or 6 (friction dims of
    every robot and object geom); impratio: frictional-to-normal impedance ratio (>= 1; MuJoCo recommends > 1
    only with elliptic cones); iterations / ls_iterations: solver (line-search) iteration caps; timestep [s].
    noslip_iterations: post-solve no-slip iterations (0: off). self_collision: robot geoms collide with each
    other (False: only with the table, partition and object).
    """

    solver: str = "Newton"
    cone: str = "pyramidal"
    condim: int = 3
    impratio: float = 10.0
    iterations: int = 100
    ls_iterations: int = 50
    noslip_iterations: int = 0
    timestep: float = 1.0 / 120.0
    friction: tuple = (1.0, 0.005, 0.0001)  # robot geoms: sliding, torsional, rolling
    self_collision: bool = True

    def __post_init__(self):
        if self.solver not in _SOLVERS:
            raise ValueError(f"contact.solver: expected one of {_SOLVERS}, got {self.solver!r}")
        if self.cone not in _CONES:
            raise ValueError(f"contact.cone: expected one of {_CONES}, got {self.cone!r}")
        if self.condim not in (1, 3, 4, 6):
            raise ValueError(f"contact.condim: expected 1, 3, 4 or 6, got {self.condim!r}")
        if not self.impratio >= 1.0:
            raise ValueError(f"contact.impratio: must be >= 1, got {self.impratio!r}")
        for k in ("iterations", "ls_iterations"):
            if not (isinstance(getattr(self, k), int) and getattr(self, k) >= 1):
                raise ValueError(f"contact.{k}: expected an int >= 1, got {getattr(self, k)!r}")
        if not (isinstance(self.noslip_iterations, int) and self.noslip_iterations >= 0):
            raise ValueError(f"contact.noslip_iterations: expected an int >= 0, got {self.noslip_iterations!r}")
        if not isinstance(self.self_collision, bool):
            raise ValueError(f"contact.self_collision: expected a bool, got {self.self_collision!r}")
        if not (0.0 < self.timestep <= 0.05):
            raise ValueError(f"contact.timestep: expected 0 < timestep <= 0.05 s, got {self.timestep!r}")


def contact_settings_from_dict(d: dict | None, where: str = "contact") -> ContactSettings:
    """ContactSettings from a config mapping (e.g. a YAML ``contact:`` section); unknown keys and bad values raise
    ValueError naming ``<where>.<key>``."""
    from dsr.config_loader import build_kwargs, split_where

    kw = build_kwargs(ContactSettings, {} if d is None else d, *split_where(where))  # unknown keys, types
    try:
        return ContactSettings(**kw)
    except ValueError as e:
        raise ValueError(str(e).replace("contact.", f"{where}.", 1)) from None


@dataclass(frozen=True)
class SceneIndex:
    """Integer indices into a scene's MjModel / MjData (all int64 arrays, read-only).

    qpos/qvel addresses: ``data.qpos[arm_qpos_adr]`` is q_arm (7); ``hand_qpos_adr`` is in the hand joint order
    of docs/conventions.md (thumb 0-3, index 4-7, middle 8-11, ring 12-15). ``actuator_ids`` (23): arm then hand,
    so ``data.ctrl[actuator_ids] = q_target (23)``. ``object_qpos_adr`` (7): the free joint's [x y z qw qx qy qz]
    (world); ``object_qvel_adr`` (6): [linear velocity (world), angular velocity (object frame)] (MuJoCo's
    free-joint convention). Site ids: ``data.site_xpos[site_wrist]`` etc.; ``site_tips`` (4): thumb, index,
    middle, ring.

    Contact zones (11, order of dsr.robot.mjcf.CONTACT_ZONES: distal thumb/index/middle/ring, medial
    thumb/index/middle/ring, proximal index/middle/ring): ``zone_sensor_adr[k]`` is the sensordata address of
    zone k's contact sensor, 4 numbers [number of contacts, Fx, Fy, Fz] (net force, world frame, the force the
    zone exerts: minus the force on it); ``zone_body_ids`` the zone bodies; ``zone_geom_ids`` (11, G) their
    collision geoms (-1 padded). ``hand_penalty_sensor_adr`` / ``arm_penalty_sensor_adr``: sensors of the same
    layout on the palm and the non-zone hand links / arm links 1-7 (for the collision penalty), beside the geom
    ids ``hand_nontip_geom_ids`` (every hand collision geom but the 4 fingertip capsules) and ``arm_geom_ids``.
    """

    arm_qpos_adr: np.ndarray
    hand_qpos_adr: np.ndarray
    arm_qvel_adr: np.ndarray
    hand_qvel_adr: np.ndarray
    actuator_ids: np.ndarray
    object_qpos_adr: np.ndarray
    object_qvel_adr: np.ndarray
    object_body_id: int
    object_geom_ids: np.ndarray
    site_flange: int
    site_wrist: int
    site_palm: int
    site_tips: np.ndarray
    zone_sensor_adr: np.ndarray
    zone_body_ids: np.ndarray
    zone_geom_ids: np.ndarray
    hand_penalty_sensor_adr: np.ndarray
    arm_penalty_sensor_adr: np.ndarray
    fingertip_geom_ids: np.ndarray
    hand_nontip_geom_ids: np.ndarray
    arm_geom_ids: np.ndarray
    table_geom_id: int
    partition_geom_id: int  # -1 when the task has no partition
    object_bounding_radius: float  # [m] a sphere about the object frame origin that contains every object geom
    object_rest_pos: np.ndarray = field(default=None)  # (3,) the object at rest before yaw and xy placement
    object_rest_quat: np.ndarray = field(default=None)  # (4,) wxyz


def _f(x) -> str:
    return " ".join(repr(float(v)) for v in np.atleast_1d(np.asarray(x, float)))


def scene_xml(task: str | TaskConfig, desc: RobotDescription | None = None, contact: ContactSettings = ContactSettings(),
              menagerie_dir: str | Path | None = None, gains: ActuatorGains = ActuatorGains()) -> tuple[str, TaskConfig]:
    """The scene's MJCF text and the task config (see :func:`build_scene`)."""
    cfg = task if isinstance(task, TaskConfig) else load_task_config(task)
    desc = load_description() if desc is None else desc
    robot = build_robot_mjcf(desc, gains, (ROBOT_BASE_POS, ROBOT_BASE_QUAT), menagerie_dir)
    shape = task_object(cfg)
    obj_fr = _f([cfg.object.friction, 0.005, 0.0001])
    geoms = "".join(
        f'<geom name="object_g{k}" class="object" {g} mass="{float(cfg.object.mass * w)!r}"/>'
        for k, (g, w) in enumerate(zip(shape.geoms, shape.mass_fractions)))
    x0 = np.mean(cfg.init.x)
    y0 = np.mean(cfg.init.y)
    obj_pos = shape.rest_pos + np.array([x0, y0, 0.0])
    partition = ""
    if cfg.partition.enabled:
        partition = (f'<geom name="partition" type="box" contype="1" conaffinity="3" pos="{_f(cfg.partition.center)}" size="{_f(cfg.partition.half)}" '
                     f'condim="{contact.condim}" friction="0.8 0.005 0.0001" rgba="0.6 0.5 0.4 1"/>')
    q_hand0 = np.clip(np.zeros(16), desc.hand.q_min, desc.hand.q_max)
    q_robot0 = np.concatenate([desc.arm.q_home, q_hand0])
    key = (f'<keyframe><key name="home" qpos="{_f(np.concatenate([q_robot0, obj_pos, shape.rest_quat]))}" '
           f'ctrl="{_f(q_robot0)}"/></keyframe>')
    target = ""
    if max(cfg.target.region_half) > 0:
        c, h = np.asarray(cfg.target.region_center), np.asarray(cfg.target.region_half)
        target = (f'<site name="target_region" type="box" pos="{_f([c[0], c[1], 0.0005])}" '
                  f'size="{_f([h[0], h[1], 0.0005])}" rgba="0.2 0.8 0.2 0.3"/>')
    options = (f'<option timestep="{float(contact.timestep)!r}" integrator="implicitfast" solver="{contact.solver}" '
               f'cone="{contact.cone}" impratio="{float(contact.impratio)!r}" iterations="{contact.iterations}" '
               f'ls_iterations="{contact.ls_iterations}" noslip_iterations="{contact.noslip_iterations}">'
               '<flag warmstart="enable"/></option>')
    xml = f"""<mujoco model="dsr_{cfg.name}">
<compiler angle="radian" autolimits="true"/>
{options}
<size memory="8M"/>
<default>{robot_defaults_xml(gains, contact.condim, contact.friction, contact.self_collision)}
<default class="object"><geom contype="1" conaffinity="3" condim="{contact.condim}" friction="{obj_fr}" rgba="0.8 0.4 0.1 1"/></default>
</default>
<asset>{robot.assets}{"".join(shape.assets)}</asset>
<worldbody>
<light name="top" pos="0.4 0 2.0" dir="0 0 -1" directional="true"/>
<geom name="table" type="plane" contype="1" conaffinity="3" pos="0 0 0" size="{_f([TABLE_HALF[0], TABLE_HALF[1], 0.01])}" condim="{contact.condim}"
 friction="0.8 0.005 0.0001" rgba="0.45 0.45 0.5 1"/>
{partition}{target}
{robot.worldbody}
<body name="object" pos="{_f(obj_pos)}" quat="{_f(shape.rest_quat)}"><freejoint name="object_free"/>{geoms}</body>
</worldbody>
<contact>{robot.contact}</contact>
<actuator>{robot.actuators}</actuator>
<sensor>{robot.sensors}</sensor>
{key}
</mujoco>"""
    return xml, cfg


def build_scene(task: str | TaskConfig, desc: RobotDescription | None = None,
                contact: ContactSettings = ContactSettings(), menagerie_dir: str | Path | None = None,
                gains: ActuatorGains = ActuatorGains()):
    """Compile the scene of ``task`` (a task name or a TaskConfig).

    Returns:
        (mujoco.MjModel, SceneIndex). Keyframe 0 ("home", ``mujoco.mj_resetDataKeyframe(model, data, 0)``) has
        the arm at the description's q_home, the hand open (joints at 0 clipped into their ranges), the object at
        rest at the centre of the initial region, and ctrl holding that pose. (qpos0 stays all-zero: MuJoCo
        measures hinge angles from qpos0, so it must not be moved.)
    Raises:
        TaskConfigError: unknown task or a bad config key (the message names it).
    """
    import mujoco

    if not isinstance(task, (str, TaskConfig)):
        raise TaskConfigError(f"task: expected a task name or a TaskConfig, got {type(task).__name__}")
    desc = load_description() if desc is None else desc
    xml, cfg = scene_xml(task, desc, contact, menagerie_dir, gains)
    model = mujoco.MjModel.from_xml_string(xml)
    index = _make_index(model, desc, cfg)
    return model, index


def _ids(model, objtype, names) -> np.ndarray:
    import mujoco

    out = np.array([mujoco.mj_name2id(model, objtype, n) for n in names], dtype=np.int64)
    if np.any(out < 0):
        raise RuntimeError(f"scene: missing element {names[int(np.argmin(out))]!r}")
    return out


def _make_index(model, desc: RobotDescription, cfg: TaskConfig) -> SceneIndex:
    import mujoco

    T = mujoco.mjtObj
    arm_j = _ids(model, T.mjOBJ_JOINT, desc.arm.joint_names)
    hand_j = _ids(model, T.mjOBJ_JOINT, desc.hand.joint_names)
    act = _ids(model, T.mjOBJ_ACTUATOR, [f"act_{n}" for n in tuple(desc.arm.joint_names) + tuple(desc.hand.joint_names)])
    obj_body = int(_ids(model, T.mjOBJ_BODY, ["object"])[0])
    obj_joint = int(_ids(model, T.mjOBJ_JOINT, ["object_free"])[0])
    names = site_names()
    sites = {k: int(_ids(model, T.mjOBJ_SITE, [names[k]])[0]) for k in ("flange", "wrist", "palm")}
    tips = _ids(model, T.mjOBJ_SITE, names["tips"])

    def sensor_adr(sensor_names):
        ids = _ids(model, T.mjOBJ_SENSOR, sensor_names)
        return model.sensor_adr[ids].astype(np.int64)

    from dsr.robot.mjcf import SEGMENTS, HAND_ROOT_BODY

    zone_bodies = [f"{desc.hand.finger_names[f]}_{SEGMENTS[s]}" for f, s in CONTACT_ZONES]
    zone_sensors = [f"zone_{SEGMENTS[s]}_{FINGER_LABELS[f]}" for f, s in CONTACT_ZONES]
    zone_body_ids = _ids(model, T.mjOBJ_BODY, zone_bodies)
    zone_geoms = [np.flatnonzero((model.geom_bodyid == b) & ((model.geom_contype | model.geom_conaffinity) > 0))
                  for b in zone_body_ids]
    width = max(len(g) for g in zone_geoms)
    zone_geom_ids = np.full((11, width), -1, dtype=np.int64)
    for k, g in enumerate(zone_geoms):
        zone_geom_ids[k, :len(g)] = g
    zone_set = set(zone_bodies)
    other_hand = [HAND_ROOT_BODY] + [f"{fn}_{seg}" for fn in desc.hand.finger_names for seg in SEGMENTS
                                     if f"{fn}_{seg}" not in zone_set]

    hand_bodies = set(_ids(model, T.mjOBJ_BODY, [HAND_ROOT_BODY] + [f"{fn}_{seg}" for fn in desc.hand.finger_names
                                                                     for seg in SEGMENTS]).tolist())
    arm_bodies = set(_ids(model, T.mjOBJ_BODY, [f"link{i}" for i in range(1, 8)]).tolist())
    colliding = (model.geom_contype | model.geom_conaffinity) > 0
    tip_geoms = _ids(model, T.mjOBJ_GEOM, [f"{fn}_tip_col" for fn in desc.hand.finger_names])
    hand_geoms = np.array([g for g in range(model.ngeom) if colliding[g] and model.geom_bodyid[g] in hand_bodies
                           and g not in set(tip_geoms.tolist())], dtype=np.int64)
    arm_geoms = np.array([g for g in range(model.ngeom) if colliding[g] and model.geom_bodyid[g] in arm_bodies],
                         dtype=np.int64)
    obj_geoms = np.flatnonzero(model.geom_bodyid == obj_body).astype(np.int64)
    # bounding sphere about the object frame origin: |geom centre| + the geom's own bounding radius
    radius = float(np.max(np.linalg.norm(model.geom_pos[obj_geoms], axis=1) + model.geom_rbound[obj_geoms]))
    partition = mujoco.mj_name2id(model, T.mjOBJ_GEOM, "partition")
    shape = task_object(cfg)

    def ro(a):
        a = np.asarray(a)
        a.flags.writeable = False
        return a

    return SceneIndex(
        arm_qpos_adr=ro(model.jnt_qposadr[arm_j].astype(np.int64)),
        hand_qpos_adr=ro(model.jnt_qposadr[hand_j].astype(np.int64)),
        arm_qvel_adr=ro(model.jnt_dofadr[arm_j].astype(np.int64)),
        hand_qvel_adr=ro(model.jnt_dofadr[hand_j].astype(np.int64)),
        actuator_ids=ro(act),
        object_qpos_adr=ro(model.jnt_qposadr[obj_joint] + np.arange(7, dtype=np.int64)),
        object_qvel_adr=ro(model.jnt_dofadr[obj_joint] + np.arange(6, dtype=np.int64)),
        object_body_id=obj_body,
        object_geom_ids=ro(obj_geoms),
        site_flange=sites["flange"], site_wrist=sites["wrist"], site_palm=sites["palm"], site_tips=ro(tips),
        zone_sensor_adr=ro(sensor_adr(zone_sensors)),
        zone_body_ids=ro(zone_body_ids),
        zone_geom_ids=ro(zone_geom_ids),
        hand_penalty_sensor_adr=ro(sensor_adr([f"touch_{b}" for b in other_hand])),
        arm_penalty_sensor_adr=ro(sensor_adr([f"touch_link{i}" for i in range(1, 8)])),
        fingertip_geom_ids=ro(tip_geoms),
        hand_nontip_geom_ids=ro(hand_geoms),
        arm_geom_ids=ro(arm_geoms),
        table_geom_id=int(_ids(model, T.mjOBJ_GEOM, ["table"])[0]),
        partition_geom_id=int(partition),
        object_bounding_radius=radius,
        object_rest_pos=ro(shape.rest_pos.copy()),
        object_rest_quat=ro(shape.rest_quat.copy()),
    )


def read_contacts(sensordata: np.ndarray, index: SceneIndex, force_scale: float = CONTACT_FORCE_SCALE,
                  threshold: float = CONTACT_THRESHOLD) -> tuple[np.ndarray, np.ndarray]:
    """Binary contact b and normalized contact force f of the 11 zones from sensor readings.

    Args:
        sensordata: (..., nsensordata) MuJoCo sensordata rows, e.g. (nsensordata,), (N, nsensordata) or the
            (N, T, nsensordata) sensor output of ``mujoco.rollout``.
    Returns:
        b (..., 11) float64 in {0, 1}: |F_k| > threshold [N]; f (..., 33) float64: per zone the force on the
        zone F_k (world frame) divided by max(force_scale, |F_k|) (norm <= 1), zones in CONTACT_ZONES order.
    """
    s = np.asarray(sensordata, dtype=np.float64)
    cols = index.zone_sensor_adr[:, None] + np.arange(1, 4)  # (11, 3): the force after the contact count
    F = -s[..., cols]  # (..., 11, 3): the force on the zone
    mag = np.linalg.norm(F, axis=-1)
    b = (mag > threshold).astype(np.float64)
    f = (F / np.maximum(force_scale, mag)[..., None]).reshape(*s.shape[:-1], 33)
    return b, f
