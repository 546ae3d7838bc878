"""MJCF builder for the Panda arm + 16-DoF hand, generated from the robot description (docs/sim_model.md).

Everything kinematic comes from ``panda_allegro.json`` via :func:`dsr.robot.description.load_description`:

- the arm chain is written in the modified (Craig) DH convention: link i is a body at
  ``pos = (a, -sin(alpha) d, cos(alpha) d)``, ``quat = RotX(alpha)`` in link i-1, with its hinge about the body z;
  the flange step (0, 0, d_flange) is the ``flange`` site on link7;
- the hand root (wrist) body sits on link7 at ``flange step * T_hand_to_flange``; each finger is the chain of
  the description (base pose, per-joint body offsets and axes, the tip point), so the built model's frames equal
  the C++ forward kinematics (``dsr.kernels.ArmKinematics.wrist()``, ``HandKinematics``) to rounding.

Collision geometry is primitive (capsules and boxes), sized after the link extents of the Panda and Allegro
meshes (measured once, not copied). All 23 joints get position actuators with PD gains (:class:`ActuatorGains`).

Contact zones (Table 8 of the paper): 11 finger links, each with one MuJoCo ``contact`` sensor
(``data="found force"``, ``reduce="netforce"``: 4 numbers, the number of contacts and the net contact force in
the world frame, summed over every contact of the zone's body). Zone order (:data:`CONTACT_ZONES`): distal
thumb/index/middle/ring, medial thumb/index/middle/ring, proximal index/middle/ring. The three proximal zones are
the index, middle and ring proximal links (the joint-1 bodies, 5.4 cm long, the first phalanx that touches a held
object); the thumb's joint-1 body is a 1.8 cm knuckle inside the palm's outline that an object rarely reaches, so
the thumb's zones are its medial (joint-2, 5.1 cm) and distal links. Sign: MuJoCo reports the force the zone
exerts on what it touches, so the force *on* the zone is minus the reading (see ``dsr.sim.scene.read_contacts``).
Extra sensors of the same kind on the palm, the finger base links, the thumb knuckle and arm links 1-7 feed the
collision penalty.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from dsr.robot.description import RobotDescription, load_description

__all__ = [
    "ActuatorGains",
    "RobotMjcf",
    "build_robot_mjcf",
    "CONTACT_ZONES",
    "FINGER_LABELS",
    "SEGMENTS",
    "ARM_LINK_NAMES",
    "HAND_ROOT_BODY",
    "PALM_SITE_POS",
    "site_names",
]

#: Finger labels of the site names, in the description's finger order (thumb, index, middle, ring).
FINGER_LABELS = ("thumb", "index", "middle", "ring")
#: The body of hand joint k of a finger is named ``f"{finger}_{SEGMENTS[k]}"`` (finger = description name).
SEGMENTS = ("base", "proximal", "medial", "distal")
ARM_LINK_NAMES = tuple(f"link{i}" for i in range(8))
HAND_ROOT_BODY = "hand_root"
#: (finger index, segment index) of the 11 contact zones: distal 4, medial 4, proximal 3 (index, middle, ring).
CONTACT_ZONES = tuple([(f, 3) for f in range(4)] + [(f, 2) for f in range(4)] + [(f, 1) for f in (1, 2, 3)])

# Palm: the box of the Allegro palm in the root (wrist) frame [m]; the root is at the wrist end of this box.
PALM_BOX_POS = np.array([-0.0093, 0.0, 0.0475])
PALM_BOX_HALF = np.array([0.0204, 0.0565, 0.0475])
#: The ``palm`` site: the centre of the palm's front (+x, grasping) face, in the wrist frame [m].
PALM_SITE_POS = np.array([PALM_BOX_POS[0] + PALM_BOX_HALF[0], 0.0, PALM_BOX_POS[2]])

FINGER_LINK_RADIUS = 0.0105  # [m] capsule radius of the finger links (the Allegro links are ~2.0 x 2.75 cm)
FINGERTIP_RADIUS = 0.012  # [m] the fingertip hemisphere (the description's tip point is its centre)
FINGERTIP_HALF_LENGTH = 0.009  # [m] half-length of the fingertip capsule's straight part

# Arm collision primitives per link, in the link's DH frame: ("capsule", p0, p1, radius) or
# ("box", centre, half extents). Sized to the link mesh extents (capsule radius 0.055 m = the housings).
_ARM_COLLISION = {
    "link0": [("box", (-0.041, 0.0, 0.07), (0.113, 0.095, 0.07))],
    "link1": [("capsule", (0, 0, -0.137), (0, 0, 0.0), 0.055), ("capsule", (0, -0.074, 0), (0, 0, 0), 0.055)],
    "link2": [("capsule", (0, 0, 0), (0, 0, 0.074), 0.055), ("capsule", (0, 0, 0), (0, -0.139, 0), 0.055)],
    "link3": [("capsule", (0, 0, -0.066), (0, 0, 0), 0.055), ("capsule", (0, 0, 0), (0.083, 0, 0), 0.055)],
    "link4": [("capsule", (0, 0, 0), (0, 0, 0.056), 0.055), ("capsule", (0, 0, 0), (-0.083, 0, 0), 0.055),
              ("capsule", (-0.083, 0, 0), (-0.083, 0.069, 0), 0.055)],
    "link5": [("capsule", (0, 0, -0.05), (0, 0, 0), 0.05), ("capsule", (0, 0.075, -0.21), (0, 0.02, -0.05), 0.05)],
    "link6": [("capsule", (0, 0, 0), (0.085, 0.02, 0), 0.05)],
    "link7": [("box", (0.0, 0.0, 0.0795), (0.044, 0.044, 0.0275))],
}
# Link masses [kg] (rounded published Panda identification values; the hand adds its own).
_ARM_MASS = {"link0": 0.63, "link1": 4.97, "link2": 0.65, "link3": 3.23, "link4": 3.59, "link5": 1.23,
             "link6": 1.67, "link7": 0.74}
_PALM_MASS = 0.40
_SEGMENT_MASS = (0.010, 0.045, 0.030, 0.025)  # base, proximal, medial, distal (with tip) [kg]


@dataclass(frozen=True)
class ActuatorGains:
    """PD gains of the 23 position actuators (arm 7, then hand 16 in the hand joint order).

    The actuator force is ``kp (target - q) - kv qdot``, clamped to ``force_limit``. kv is integrated implicitly
    (``implicitfast``), so these gains are stable at the 1/120 s physics step. Arm force limits default to the
    description's tau_max; the hand's to 0.7 N m (the Allegro's rated joint torque).
    """

    arm_kp: tuple = (600.0, 600.0, 500.0, 500.0, 250.0, 200.0, 150.0)  # [N m / rad]
    arm_kv: tuple = (60.0, 60.0, 50.0, 50.0, 20.0, 15.0, 10.0)  # [N m s / rad]
    hand_kp: float | tuple = 3.0
    hand_kv: float | tuple = 0.1
    hand_force_limit: float = 0.7
    arm_armature: float = 0.1  # [kg m^2] reflected rotor inertia
    hand_armature: float = 0.003
    arm_damping: float = 1.0  # passive joint damping [N m s / rad]
    hand_damping: float = 0.05

    def arrays(self) -> tuple[np.ndarray, np.ndarray]:
        """(kp (23,), kv (23,))."""
        kp = np.concatenate([np.broadcast_to(np.asarray(self.arm_kp, float), (7,)),
                             np.broadcast_to(np.asarray(self.hand_kp, float), (16,))])
        kv = np.concatenate([np.broadcast_to(np.asarray(self.arm_kv, float), (7,)),
                             np.broadcast_to(np.asarray(self.hand_kv, float), (16,))])
        if np.any(kp <= 0) or np.any(kv < 0) or not np.all(np.isfinite(kp)) or not np.all(np.isfinite(kv)):
            raise ValueError("gains: kp must be > 0 and kv >= 0 (finite)")
        return kp, kv


@dataclass(frozen=True)
class RobotMjcf:
    """XML fragments of the robot, to be placed in a ``<mujoco>`` document (see dsr.sim.scene)."""

    assets: str
    worldbody: str  # the link0 body tree
    actuators: str
    sensors: str
    contact: str  # <exclude> pairs
    joint_names: tuple[str, ...]  # (23,) arm then hand
    zone_bodies: tuple[str, ...]  # (11,) body names of the contact zones
    zone_sensors: tuple[str, ...]  # (11,) sensor names
    hand_penalty_sensors: tuple[str, ...]  # sensors on the palm and the non-zone hand links
    arm_penalty_sensors: tuple[str, ...]  # sensors on arm links 1-7
    fingertip_geoms: tuple[str, ...]  # (4,) fingertip capsule geom names
    hand_geoms: tuple[str, ...] = field(default=())  # every hand collision geom name
    arm_geoms: tuple[str, ...] = field(default=())  # every arm collision geom name (link1-7)


def site_names() -> dict:
    """Names of the frame sites: flange, wrist, palm and the 4 fingertips (thumb, index, middle, ring)."""
    return {"flange": "flange", "wrist": "wrist", "palm": "palm",
            "tips": tuple(f"tip_{f}" for f in FINGER_LABELS)}


def _f(x) -> str:
    """Full-precision number list for MJCF (repr keeps every bit of a float64)."""
    return " ".join(repr(float(v)) for v in np.atleast_1d(np.asarray(x, dtype=float)))


def _quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    w1, x1, y1, z1 = a
    w2, x2, y2, z2 = b
    return np.array([w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2, w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
                     w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2, w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2])


def _quat_rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    w, u = q[0], q[1:]
    return v + 2.0 * np.cross(u, np.cross(u, v) + w * v)


def _dh_body(a: float, d: float, alpha: float) -> tuple[np.ndarray, np.ndarray]:
    """Body pose in its parent for one modified-DH joint: RotX(alpha) TransX(a) TransZ(d), the hinge about z."""
    pos = np.array([a, -np.sin(alpha) * d, np.cos(alpha) * d])
    quat = np.array([np.cos(alpha / 2.0), np.sin(alpha / 2.0), 0.0, 0.0])
    return pos, quat


def _geom_xml(name: str, spec, cls: str, mass: float | None = None, rgba: str | None = None) -> str:
    kind = spec[0]
    extra = (f' mass="{float(mass)!r}"' if mass is not None else "") + (f' rgba="{rgba}"' if rgba else "")
    if kind == "capsule":
        _, p0, p1, r = spec
        return f'<geom name="{name}" class="{cls}" type="capsule" fromto="{_f(p0)} {_f(p1)}" size="{float(r)!r}"{extra}/>'
    _, c, h = spec
    return f'<geom name="{name}" class="{cls}" type="box" pos="{_f(c)}" size="{_f(h)}"{extra}/>'


def _menagerie_visuals(menagerie_dir: Path | None, T_palm_to_root=None):
    """Visual meshes from a MuJoCo Menagerie checkout, read at run time: ({body: [(mesh, pos, quat)]}, assets).
    T_palm_to_root: the description's (pos, quat) of the Menagerie palm frame in the hand root frame."""
    if menagerie_dir is None:
        return {}, ""
    import mujoco

    root = Path(menagerie_dir)
    sources = {"panda": (root / "franka_emika_panda" / "panda_nohand.xml", {}),
               "allegro": (root / "wonik_allegro" / "right_hand.xml", None)}
    for key, (path, _) in sources.items():
        if not path.is_file():
            raise FileNotFoundError(f"menagerie_dir: {path} not found (expected a MuJoCo Menagerie checkout)")
    visuals: dict[str, list] = {}
    assets = []
    allegro_body = {"palm": HAND_ROOT_BODY}
    for fname in ("ff", "mf", "rf", "th"):
        for seg in SEGMENTS:
            allegro_body[f"{fname}_{seg}"] = f"{fname}_{seg}"
        allegro_body[f"{fname}_tip"] = f"{fname}_distal"
    for key, (path, _) in sources.items():
        spec = mujoco.MjSpec.from_file(str(path))
        mesh_files = {m.name: str((path.parent / spec.meshdir / m.file).resolve()) for m in spec.meshes}
        for body in spec.bodies:
            if key == "panda":
                target = body.name if body.name in ARM_LINK_NAMES else None
            else:
                target = allegro_body.get(body.name)
            if target is None:
                continue
            palm = key == "allegro" and body.name == "palm" and T_palm_to_root is not None
            for g in body.geoms:
                if g.type != mujoco.mjtGeom.mjGEOM_MESH or g.contype != 0 or not g.meshname:
                    continue
                mesh_name = f"{key}_{g.meshname}"
                if mesh_name not in {a[0] for a in assets}:
                    assets.append((mesh_name, mesh_files[g.meshname]))
                pos, quat = np.asarray(g.pos, float), np.asarray(g.quat, float)
                if palm:  # palm-frame geom pose -> root frame
                    pos = T_palm_to_root[0] + _quat_rotate(T_palm_to_root[1], pos)
                    quat = _quat_mul(T_palm_to_root[1], quat)
                visuals.setdefault(target, []).append((mesh_name, pos, quat))
    xml = "".join(f'<mesh name="{n}" file="{f}"/>' for n, f in assets)
    return visuals, xml


def build_robot_mjcf(desc: RobotDescription | None = None, gains: ActuatorGains = ActuatorGains(),
                     T_base_to_world: tuple | None = None, menagerie_dir: str | Path | None = None,
                     gravity_compensation: bool = True) -> RobotMjcf:
    """Build the robot's MJCF fragments from a robot description.

    Args:
        desc: the robot description (None: the shipped default); it must have a hand.
        gains: PD gains and joint dynamics of the 23 actuated joints.
        T_base_to_world: (pos (3,), quat_wxyz (4,)) of the arm base (link0) in the world; None = identity.
        menagerie_dir: optional MuJoCo Menagerie checkout; its Panda and Allegro meshes become visual geoms
            (group 2, no collision). Without it the model has no external file dependency.
        gravity_compensation: ``gravcomp=1`` on every robot body (the real arm and hand compensate gravity).
    """
    desc = load_description() if desc is None else desc
    if desc.hand is None or desc.T_hand_to_flange is None:
        raise ValueError(f"desc: {desc.path} has no hand (and mount); the MJCF builder needs both")
    arm, hand = desc.arm, desc.hand
    kp, kv = gains.arrays()
    menagerie_dir = None if menagerie_dir is None else Path(menagerie_dir)
    palm_pose = hand.T_menagerie_palm_to_root
    visuals, mesh_assets = _menagerie_visuals(
        menagerie_dir, None if palm_pose is None else (palm_pose.pos, palm_pose.quat_wxyz / np.linalg.norm(palm_pose.quat_wxyz)))
    gc = ' gravcomp="1"' if gravity_compensation else ""

    def vis(body: str) -> str:
        return "".join(f'<geom class="visual" mesh="{m}" pos="{_f(p)}" quat="{_f(q)}"/>' for m, p, q in visuals.get(body, []))

    base_pos, base_quat = (np.zeros(3), np.array([1.0, 0, 0, 0])) if T_base_to_world is None else (
        np.asarray(T_base_to_world[0], float), np.asarray(T_base_to_world[1], float))

    arm_geoms: list[str] = []
    hand_geoms: list[str] = []
    fingertip_geoms: list[str] = []

    def link_geoms(link: str) -> str:
        out = []
        for k, spec in enumerate(_ARM_COLLISION[link]):
            name = f"{link}_col{k}"
            if link != "link0":
                arm_geoms.append(name)
            out.append(_geom_xml(name, spec, "arm_collision", mass=_ARM_MASS[link] if k == 0 else 0.0))
        return "".join(out)

    # --- the hand (root = wrist frame)
    hand_parts = [
        f'<site name="wrist" pos="0 0 0" size="0.005" rgba="1 0 0 1"/>',
        f'<site name="palm" pos="{_f(PALM_SITE_POS)}" size="0.005" rgba="0 1 0 1"/>',
        _geom_xml("palm_col", ("box", PALM_BOX_POS, PALM_BOX_HALF), "hand_collision", mass=_PALM_MASS),
        vis(HAND_ROOT_BODY),
    ]
    hand_geoms.append("palm_col")
    for f, fname in enumerate(hand.finger_names):
        chain = []
        for k in range(4):
            j = 4 * f + k
            body = f"{fname}_{SEGMENTS[k]}"
            if k == 0:
                pos = hand.base_pos[f] + _quat_rotate(hand.base_quat_wxyz[f], hand.joint_pos[j])
                quat = hand.base_quat_wxyz[f]
            else:
                pos, quat = hand.joint_pos[j], np.array([1.0, 0, 0, 0])
            child = hand.joint_pos[j + 1] if k < 3 else hand.tip[f]
            geoms = []
            if k < 3:
                spec = ("capsule", np.zeros(3), child, FINGER_LINK_RADIUS)
                geoms.append(_geom_xml(f"{body}_col", spec, "hand_collision", mass=_SEGMENT_MASS[k]))
                hand_geoms.append(f"{body}_col")
            else:
                # distal: a link capsule up to the fingertip capsule, whose end hemisphere is centred on the tip
                tip = np.asarray(child, float)
                length = np.linalg.norm(tip)
                u = tip / length
                start = tip - 2.0 * FINGERTIP_HALF_LENGTH * u
                geoms.append(_geom_xml(f"{body}_col", ("capsule", np.zeros(3), start, FINGER_LINK_RADIUS),
                                       "hand_collision", mass=0.4 * _SEGMENT_MASS[k]))
                geoms.append(_geom_xml(f"{fname}_tip_col", ("capsule", start, tip, FINGERTIP_RADIUS),
                                       "fingertip_collision", mass=0.6 * _SEGMENT_MASS[k]))
                hand_geoms += [f"{body}_col", f"{fname}_tip_col"]
                fingertip_geoms.append(f"{fname}_tip_col")
                geoms.append(f'<site name="tip_{FINGER_LABELS[f]}" pos="{_f(tip)}" size="0.004" rgba="0 0 1 1"/>')
            axis = hand.joint_axis[j]
            jnt = (f'<joint name="{hand.joint_names[j]}" class="hand" axis="{_f(axis)}" '
                   f'range="{_f([hand.q_min[j], hand.q_max[j]])}"/>')
            chain.append((f'<body name="{body}" pos="{_f(pos)}" quat="{_f(quat)}"{gc}>' + jnt + "".join(geoms) + vis(body)))
        hand_parts.append("".join(chain) + "</body>" * 4)

    T = desc.T_hand_to_flange
    flange_d = arm.flange_dh
    flange_pos, flange_quat = _dh_body(flange_d[0], flange_d[1], flange_d[2])
    hand_pos = flange_pos + _quat_rotate(flange_quat, T.pos)
    hand_quat = _quat_mul(flange_quat, T.quat_wxyz)
    hand_xml = f'<body name="{HAND_ROOT_BODY}" pos="{_f(hand_pos)}" quat="{_f(hand_quat)}"{gc}>' + "".join(hand_parts) + "</body>"

    # --- the arm, innermost last
    inner = (f'<site name="flange" pos="{_f(flange_pos)}" quat="{_f(flange_quat)}" size="0.005"/>' + hand_xml)
    for i in range(6, -1, -1):
        pos, quat = _dh_body(arm.a[i], arm.d[i], arm.alpha[i])
        link = f"link{i + 1}"
        jnt = (f'<joint name="{arm.joint_names[i]}" class="arm" range="{_f([arm.q_min[i], arm.q_max[i]])}"/>')
        inner = f'<body name="{link}" pos="{_f(pos)}" quat="{_f(quat)}"{gc}>' + jnt + link_geoms(link) + vis(link) + inner + "</body>"
    worldbody = (f'<body name="link0" pos="{_f(base_pos)}" quat="{_f(base_quat)}">' + link_geoms("link0") + vis("link0")
                 + inner + "</body>")

    joint_names = tuple(arm.joint_names) + tuple(hand.joint_names)
    forcelim = np.concatenate([arm.tau_max, np.full(16, gains.hand_force_limit)])
    qmin = np.concatenate([arm.q_min, hand.q_min])
    qmax = np.concatenate([arm.q_max, hand.q_max])
    actuators = "".join(
        f'<position name="act_{n}" joint="{n}" kp="{_f(kp[i])}" kv="{_f(kv[i])}" ctrlrange="{_f([qmin[i], qmax[i]])}" '
        f'forcerange="{_f([-forcelim[i], forcelim[i]])}"/>' for i, n in enumerate(joint_names))

    zone_bodies = tuple(f"{hand.finger_names[f]}_{SEGMENTS[s]}" for f, s in CONTACT_ZONES)
    zone_sensors = tuple(f"zone_{SEGMENTS[s]}_{FINGER_LABELS[f]}" for f, s in CONTACT_ZONES)
    zone_set = set(zone_bodies)
    other_hand = [HAND_ROOT_BODY] + [f"{fn}_{seg}" for fn in hand.finger_names for seg in SEGMENTS
                                     if f"{fn}_{seg}" not in zone_set]
    hand_penalty = tuple(f"touch_{b}" for b in other_hand)
    arm_penalty = tuple(f"touch_link{i}" for i in range(1, 8))

    def contact_sensor(name, body):
        return f'<contact name="{name}" body1="{body}" data="found force" reduce="netforce" num="1"/>'

    sensors = "".join(contact_sensor(n, b) for n, b in zip(zone_sensors, zone_bodies))
    sensors += "".join(contact_sensor(n, b) for n, b in zip(hand_penalty, other_hand))
    sensors += "".join(contact_sensor(f"touch_link{i}", f"link{i}") for i in range(1, 8))

    # Non-adjacent robot bodies whose primitives overlap by construction (the palm around the finger roots and
    # the thumb knuckle, the hand against the wrist links): never a real collision.
    excludes = [(HAND_ROOT_BODY, f"{fn}_{seg}") for fn in hand.finger_names for seg in ("proximal",)]
    excludes += [(HAND_ROOT_BODY, "link6"), ("link5", "link7"), ("link7", f"{hand.finger_names[0]}_base"),
                 (f"{hand.finger_names[0]}_base", f"{hand.finger_names[0]}_medial"),
                 # the adducted thumb's medial capsule overlaps the palm box at the rule-based hand IK's poses
                 (HAND_ROOT_BODY, f"{hand.finger_names[0]}_medial")]
    contact = "".join(f'<exclude body1="{a}" body2="{b}"/>' for a, b in excludes)
    return RobotMjcf(assets=mesh_assets, worldbody=worldbody, actuators=actuators, sensors=sensors, contact=contact,
                     joint_names=joint_names, zone_bodies=zone_bodies, zone_sensors=zone_sensors,
                     hand_penalty_sensors=hand_penalty, arm_penalty_sensors=arm_penalty,
                     fingertip_geoms=tuple(fingertip_geoms), hand_geoms=tuple(hand_geoms), arm_geoms=tuple(arm_geoms))


def robot_defaults_xml(gains: ActuatorGains = ActuatorGains(), condim: int = 3, friction=(1.0, 0.005, 0.0001),
                       self_collision: bool = True) -> str:
    """The ``<default>`` classes the robot fragments use (arm/hand joints, collision/visual geoms).

    With ``self_collision=False`` the robot geoms get contype 2 / conaffinity 1: they still collide with the
    scene geoms (contype 1, conaffinity 3) but not with each other."""
    fr = _f(friction)
    bits = "" if self_collision else ' contype="2" conaffinity="1"'

    return (
        f'<default class="arm"><joint armature="{float(gains.arm_armature)!r}" damping="{float(gains.arm_damping)!r}"/></default>'
        f'<default class="hand"><joint armature="{float(gains.hand_armature)!r}" damping="{float(gains.hand_damping)!r}"/></default>'
        f'<default class="arm_collision"><geom group="3"{bits} condim="{condim}" friction="{fr}" rgba="0.9 0.9 0.9 1"/></default>'
        f'<default class="hand_collision"><geom group="3"{bits} condim="{condim}" friction="{fr}" rgba="0.2 0.2 0.2 1"/></default>'
        f'<default class="fingertip_collision"><geom group="3"{bits} condim="{condim}" friction="{fr}" rgba="0.95 0.95 0.95 1"/></default>'
        '<default class="visual"><geom type="mesh" contype="0" conaffinity="0" group="2" mass="0" density="0"/></default>'
    )
