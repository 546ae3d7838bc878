"""Task objects in the object frame [m]: the five built-in primitive shapes, and objects from mesh files.

Each object is a list of geoms on one free body; the body frame is the object frame of the HOI data (the
reference's object poses are poses of this frame). ``rest_pose`` gives the pose it lies in on the table (z = 0)
before the task's yaw is applied. ``task_object(cfg)`` gives a task's object: the primitive shape its YAML names
(``object.shape``) or its mesh (``object.mesh``). The primitive shapes (``SHAPES``):

- bottle (Pringles can): a cylinder r 3.75 cm, 23 cm tall, axis = object z; it starts lying on its side, the
  axis along world y (across the robot's reach, so that the hand grasps it from above with the fingers forward).
- hammer: a 30 x 2.6 x 2.6 cm handle along x and a 3 x 11 x 3.6 cm head at x = +13.5 cm; the handle is
  lowered 5 mm so that handle and head both rest on the table. It rests with the handle along world y (the head
  at +y), across the robot's reach.
- watering_can: a cylinder body r 7 cm, 16 cm tall, a top handle (12 x 2 x 2.4 cm box on two posts) and a spout
  (a capsule from the body's side at +x, rising to (0.20, 0, 0.09)).
- book: a 24 x 17 x 3 cm box.
- bowl (concave): a bottom disc r 4.5 cm and a ring of 16 slanted wall boxes from r 4.5 cm at z -3 cm to the rim
  r 8 cm at z +3 cm.

A mesh object (``mesh_object``): one ``mesh`` geom per file (OBJ or STL; several files are the convex parts of
one object), in the file's own frame times ``scale``, z up; it rests upright on its lowest point (rest height =
minus the lowest vertex's z, no rotation). MuJoCo draws the mesh as it is and collides with its convex hull
(docs/tasks.md, "Collision geometry"). MuJoCo computes each part's inertia from its mesh with the part's mass
(``inertia="convex"``: the mass fills the part's convex hull uniformly, the body that collides), and the object's
mass is shared among the parts by their hull volumes.
"""
from __future__ import annotations

import functools
import os
from dataclasses import dataclass
from html import escape
from pathlib import Path

import numpy as np

__all__ = ["ObjectShape", "object_shape", "mesh_object", "task_object", "object_bounds", "SHAPES", "MESH_SUFFIXES",
           "BOWL_WALL_SEGMENTS", "bowl_outer_wall"]

BOWL_WALL_SEGMENTS = 16
#: The built-in primitive shapes (``object.shape`` of a task YAML).
SHAPES = ("bottle", "hammer", "watering_can", "book", "bowl")
#: The mesh files an object may come from (``object.mesh``): the formats MuJoCo reads that this project supports.
MESH_SUFFIXES = (".obj", ".stl")


@dataclass(frozen=True)
class ObjectShape:
    geoms: tuple  #: MJCF geom attribute strings (without mass), object frame
    mass_fractions: tuple  #: (G,) share of the object's mass per geom
    rest_pos: np.ndarray  #: (3,) object origin at rest on the table, before yaw/xy placement [m]
    rest_quat: np.ndarray  #: (4,) wxyz
    head_point: np.ndarray | None = None  #: hammer: the head's striking point (object frame)
    spout_point: np.ndarray | None = None  #: watering can: the spout tip (object frame)
    assets: tuple = ()  #: MJCF ``<asset>`` elements the geoms use (the meshes of a mesh object)
    bounds: np.ndarray | None = None  #: (2, 3) object-frame box [low, high] of a mesh object's vertices [m]


def _f(x) -> str:
    return " ".join(repr(float(v)) for v in np.atleast_1d(np.asarray(x, float)))


def _cyl(r, h, pos=(0, 0, 0)):
    return f'type="cylinder" size="{_f([r, h])}" pos="{_f(pos)}"'


def _box(half, pos=(0, 0, 0), quat=(1, 0, 0, 0)):
    return f'type="box" size="{_f(half)}" pos="{_f(pos)}" quat="{_f(quat)}"'


def _capsule(p0, p1, r):
    return f'type="capsule" fromto="{_f(p0)} {_f(p1)}" size="{float(r)!r}"'


def object_shape(task: str, scale: float = 1.0) -> ObjectShape:
    """The built-in primitive shape ``task`` (one of ``SHAPES``, named after the task that uses it), uniformly
    scaled by ``scale``."""
    s = float(scale)
    I = np.array([1.0, 0.0, 0.0, 0.0])
    if task == "bottle":
        r, h = 0.0375 * s, 0.115 * s
        side = np.array([np.cos(np.pi / 4), np.sin(np.pi / 4), 0.0, 0.0])  # RotX(90 deg): axis along world y
        return ObjectShape((_cyl(r, h),), (1.0,), np.array([0.0, 0.0, r]), side)
    if task == "hammer":
        handle = _box(np.array([0.15, 0.013, 0.013]) * s, np.array([0.0, 0.0, -0.005]) * s)
        head = _box(np.array([0.015, 0.055, 0.018]) * s, np.array([0.135, 0.0, 0.0]) * s)
        across = np.array([np.cos(np.pi / 4), 0.0, 0.0, np.sin(np.pi / 4)])  # RotZ(90 deg): handle along world y
        return ObjectShape((handle, head), (0.3, 0.7), np.array([0.0, 0.0, 0.018 * s]), across,
                           head_point=np.array([0.135, 0.0, -0.018]) * s)
    if task == "watering_can":
        body = _cyl(0.07 * s, 0.08 * s)
        handle = _box(np.array([0.06, 0.01, 0.012]) * s, np.array([0.0, 0.0, 0.12]) * s)
        posts = [_capsule(np.array([x, 0, 0.08]) * s, np.array([x, 0, 0.108]) * s, 0.008 * s) for x in (-0.05, 0.05)]
        spout = _capsule(np.array([0.06, 0.0, -0.03]) * s, np.array([0.20, 0.0, 0.09]) * s, 0.012 * s)
        across = np.array([np.cos(np.pi / 4), 0.0, 0.0, np.sin(np.pi / 4)])  # RotZ(90 deg): the spout toward +y
        return ObjectShape((body, handle, *posts, spout), (0.75, 0.07, 0.03, 0.03, 0.12),
                           np.array([0.0, 0.0, 0.08 * s]), across, spout_point=np.array([0.20, 0.0, 0.09]) * s)
    if task == "book":
        return ObjectShape((_box(np.array([0.12, 0.085, 0.015]) * s),), (1.0,), np.array([0.0, 0.0, 0.015 * s]), I)
    if task == "bowl":
        r0, z0, wall = _BOWL_FOOT_R * s, _BOWL_FOOT_Z * s, _BOWL_WALL * s
        geoms = [_cyl(r0, wall, (0.0, 0.0, z0 + wall))]
        foot_z = z0
        r0, z0, r1, z1, tilt = _bowl_wall_line(s)
        slant = np.hypot(r1 - r0, z1 - z0)
        rm = 0.5 * (r0 + r1)
        half_width = np.pi * rm / BOWL_WALL_SEGMENTS * 1.1  # a little overlap: no gap between the boxes
        for k in range(BOWL_WALL_SEGMENTS):
            a = 2 * np.pi * k / BOWL_WALL_SEGMENTS
            # box frame: z along the slant, x radial (thickness), y tangential; RotZ(a) RotY(tilt)
            qz = np.array([np.cos(a / 2), 0, 0, np.sin(a / 2)])
            qy = np.array([np.cos(tilt / 2), 0, np.sin(tilt / 2), 0])
            q = np.array([qz[0] * qy[0], -qz[3] * qy[2], qz[0] * qy[2], qz[3] * qy[0]])
            geoms.append(_box([wall, half_width, 0.5 * slant], (rm * np.cos(a), rm * np.sin(a), 0.5 * (z0 + z1)), q))
        n = len(geoms)
        return ObjectShape(tuple(geoms), (0.2,) + (0.8 / (n - 1),) * (n - 1), np.array([0.0, 0.0, -foot_z]), I)
    raise ValueError(f"object.shape: expected one of {list(SHAPES)}, got {task!r}")


#: The bowl (object frame, scale 1): the bottom disc's radius and underside height, the rim's radius and height,
#: the wall's half thickness [m].
_BOWL_FOOT_R, _BOWL_FOOT_Z, _BOWL_RIM_R, _BOWL_RIM_Z, _BOWL_WALL = 0.045, -0.03, 0.08, 0.03, 0.003


def _bowl_wall_line(s: float = 1.0) -> tuple[float, float, float, float, float]:
    """The bowl's wall mid-surface at scale ``s``: (r0, z0) at its foot, (r1, z1) at the rim [m] and its lean out
    from vertical [rad]. The walls start just above the foot, so that only the disc rests on the table."""
    r0, r1, z0, z1, wall = _BOWL_FOOT_R * s, _BOWL_RIM_R * s, _BOWL_FOOT_Z * s, _BOWL_RIM_Z * s, _BOWL_WALL * s
    zw = z0 + 2.5 * wall
    r0w = r0 + (r1 - r0) * (zw - z0) / (z1 - z0)
    return r0w, zw, r1, z1, float(np.arctan2(r1 - r0w, z1 - zw))


def bowl_outer_wall(z: float, scale: float = 1.0) -> tuple[float, float]:
    """The built-in bowl's outer wall surface at object height ``z`` [m]: its radius [m] and its lean out from
    vertical [rad]."""
    r0, z0, r1, z1, tilt = _bowl_wall_line(scale)
    return r0 + (r1 - r0) * (z - z0) / (z1 - z0) + _BOWL_WALL * scale / np.cos(tilt), tilt


def task_object(cfg) -> ObjectShape:
    """The object of a task config (dsr.tasks.config.TaskConfig): its mesh (``object.mesh``) or its primitive
    shape (``object.shape``), scaled by ``object.scale``."""
    o = cfg.object
    if o.mesh:
        try:
            return mesh_object(o.mesh, o.scale)
        except ValueError as e:
            raise ValueError(f"{cfg.path or cfg.name}: {e}") from None
    return object_shape(o.shape, o.scale)


def _mesh_xml(paths, scale: float, density: str = "") -> tuple[tuple, tuple]:
    """The ``<mesh>`` assets and the geom attributes of the parts (mesh files) at ``scale``."""
    s = _f([scale] * 3)
    # inertia="convex": the mass fills the convex hull uniformly (MuJoCo's default for a mesh is "legacy")
    assets = tuple(f'<mesh name="object_mesh{k}" file={_attr(p)} scale="{s}" inertia="convex"/>'
                   for k, p in enumerate(paths))
    geoms = tuple(f'type="mesh" mesh="object_mesh{k}"{density}' for k in range(len(paths)))
    return assets, geoms


def _attr(v: str) -> str:
    return '"' + escape(str(v), quote=True) + '"'


def mesh_object(paths, scale: float = 1.0) -> ObjectShape:
    """The object made of the mesh files ``paths`` (a path or a list: the convex parts of one object), uniformly
    scaled by ``scale`` (see the module docstring). Raises ValueError naming the file MuJoCo could not load."""
    paths = (paths,) if isinstance(paths, (str, Path)) else tuple(paths)
    if not paths:
        raise ValueError("object.mesh: expected a mesh file or a non-empty list of them, got none")
    files = tuple(str(Path(p).resolve()) for p in paths)
    stamps = tuple(os.stat(p).st_mtime_ns if os.path.isfile(p) else -1 for p in files)
    return _mesh_object(files, float(scale), stamps)


@functools.lru_cache(maxsize=32)
def _mesh_object(files: tuple, scale: float, stamps: tuple) -> ObjectShape:
    """mesh_object, cached per file set, scale and the files' modification times."""
    import mujoco

    for f in files:
        if Path(f).suffix.lower() not in MESH_SUFFIXES:
            raise ValueError(f"object.mesh: {f}: expected an OBJ or STL file ({', '.join(MESH_SUFFIXES)})")
        if not os.path.isfile(f):
            raise ValueError(f"object.mesh: {f}: no such file")
    # every part in a body of its own at density 1: each body's mass is the part's volume [m^3]
    assets, geoms = _mesh_xml(files, scale, density=' density="1"')
    bodies = "".join(f'<body name="part{k}"><freejoint/><geom {g}/></body>' for k, g in enumerate(geoms))
    xml = f'<mujoco><asset>{"".join(assets)}</asset><worldbody>{bodies}</worldbody></mujoco>'
    try:
        m = mujoco.MjModel.from_xml_string(xml)
    except ValueError as e:
        raise ValueError(f"object.mesh: MuJoCo could not load {', '.join(files)}: {e}") from None
    volumes = np.array([m.body_mass[k + 1] for k in range(len(files))], dtype=np.float64)
    verts = []
    for g in range(m.ngeom):  # the vertices in the object (body) frame: MuJoCo centres each mesh on its CoM
        mid = m.geom_dataid[g]
        v = m.mesh_vert[m.mesh_vertadr[mid]:m.mesh_vertadr[mid] + m.mesh_vertnum[mid]].astype(np.float64)
        R = np.zeros(9)
        mujoco.mju_quat2Mat(R, m.geom_quat[g])
        verts.append(v @ R.reshape(3, 3).T + m.geom_pos[g])
    verts = np.concatenate(verts)
    bounds = np.stack([verts.min(axis=0), verts.max(axis=0)])
    assets, geoms = _mesh_xml(files, scale)
    ro = lambda a: (a.setflags(write=False), a)[1]  # noqa: E731  (a cached shape: read-only arrays)
    return ObjectShape(geoms, tuple(float(v) for v in volumes / volumes.sum()),
                       ro(np.array([0.0, 0.0, -bounds[0, 2]])), ro(np.array([1.0, 0.0, 0.0, 0.0])),
                       assets=assets, bounds=ro(bounds))


def object_bounds(shape: ObjectShape) -> np.ndarray:
    """(2, 3) an object-frame box [low, high] [m] that contains the object: a mesh object's vertex bounds, or
    for a primitive shape the bounds of its geoms' boxes (MuJoCo's geom_aabb)."""
    if shape.bounds is not None:
        return np.array(shape.bounds)
    import mujoco

    geoms = "".join(f'<geom {g} mass="1"/>' for g in shape.geoms)
    m = mujoco.MjModel.from_xml_string(f'<mujoco><asset>{"".join(shape.assets)}</asset><worldbody><body>'
                                       f'<freejoint/>{geoms}</body></worldbody></mujoco>')
    corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], dtype=np.float64)
    pts = []
    for g in range(m.ngeom):
        R = np.zeros(9)
        mujoco.mju_quat2Mat(R, m.geom_quat[g])
        c, h = m.geom_aabb[g, :3], m.geom_aabb[g, 3:]
        pts.append((c + corners * h) @ R.reshape(3, 3).T + m.geom_pos[g])
    pts = np.concatenate(pts)
    return np.stack([pts.min(axis=0), pts.max(axis=0)])
