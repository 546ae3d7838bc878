"""Typed task configurations: one YAML file per task (configs/tasks/<name>.yaml, or a folder named by
``DSR_TASKS_DIR``; dsr.tasks.registry), validated on load (docs/tasks.md).

A task's file holds everything the pipeline knows about it: the prior's text, the object (a built-in primitive
shape or mesh files, its mass, friction, scale and symmetry axis), the initial region, the target, the success
thresholds, the partition, the episode length and the scripted demonstration. Every key must name a field below;
unknown keys, wrong types, values out of range, a missing mesh file and a missing required key raise
``TaskConfigError`` naming the file and the key (``bottle.yaml: success.pos_tol: must be > 0``).
"""
from __future__ import annotations

import dataclasses
import re
import zlib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from dsr.config_loader import build_kwargs, read_yaml_profile
from dsr.paths import config_dir
from dsr.tasks.objects import MESH_SUFFIXES, SHAPES

__all__ = ["TaskConfigError", "ObjectConfig", "InitRegion", "TargetConfig", "SuccessConfig", "PartitionConfig",
           "DemoScriptConfig", "TaskConfig", "CONFIG_DIR", "DEMO_SCRIPTS", "PATH_KEYS", "load_task_config",
           "task_config_from_dict", "read_task_file"]

CONFIG_DIR = config_dir("tasks")
#: The scripted demonstrations of dsr.data.demos (``demo.script``): the five tasks' own scripts, and a generic
#: pick-and-place parametrized by the ``demo`` keys and the object's bounding box.
DEMO_SCRIPTS = ("bottle", "hammer", "watering_can", "book", "bowl", "pick_place")
#: Keys of a task file that hold file paths, relative to the file that sets them.
PATH_KEYS = ("object.mesh",)
_NAME = re.compile(r"[A-Za-z0-9_][A-Za-z0-9_-]*")


class TaskConfigError(ValueError):
    """A task name or a task config key is invalid; the message names it."""


@dataclass(frozen=True)
class ObjectConfig:
    """The task's object: its geometry (a built-in ``shape`` or ``mesh`` files: exactly one of the two) and its
    nominal properties (the domain randomization of Table 9 varies them around these)."""

    name: str = ""  #: the object's name in the data (TrajectoryMeta.object_name); empty: the task's name
    shape: str | None = None  #: a built-in primitive shape (dsr.tasks.objects.SHAPES)
    #: an OBJ/STL file, or a list of them (the convex parts of one object), relative to the YAML file
    mesh: str | list | None = None
    mass: float = 0.2  #: [kg] total
    friction: float = 0.6  #: sliding friction coefficient of the object's geoms
    scale: float = 1.0  #: uniform scale of the shape or mesh (dsr.tasks.objects gives the shapes in metres)
    symmetry_axis: tuple | None = None  #: object-frame axis of rotational symmetry, or None


@dataclass(frozen=True)
class InitRegion:
    """The in-distribution initial object pose region: object frame origin x, y [m] (world) and yaw [deg]."""

    x: tuple = (0.50, 0.60)
    y: tuple = (-0.05, 0.05)
    yaw_deg: tuple = (-30.0, 30.0)


@dataclass(frozen=True)
class TargetConfig:
    """Where the object must end: a world-frame box on the table (centre, half extents [m]) that contains the
    references' final object positions; ``region_half`` all zero means no region (the reference pose only)."""

    region_center: tuple = (0.0, 0.0, 0.0)
    region_half: tuple = (0.0, 0.0, 0.0)


@dataclass(frozen=True)
class SuccessConfig:
    """Thresholds of the success criterion (dsr.tasks.success; docs/tasks.md). Angles in degrees."""

    pos_tol: float = 0.05  #: [m] |p_obj - p_ref_final|
    angle_tol_deg: float = 30.0  #: geodesic angle to the reference's final orientation (symmetric: axis angle)
    upright_tol_deg: float = 180.0  #: angle between the object's up axis and world z (180 = not checked)
    upright_either_end: bool = False  #: the object is upright on either end (the bottle: its -z up counts too)
    max_speed: float = 0.25  #: [m/s] the object must be nearly at rest at termination
    lift_height: float = 0.05  #: [m] above the rest height: "lifted" for the event conditions
    pour_tilt_deg: float = 0.0  #: watering can: spout-down tilt to reach while lifted (0 = not checked)
    strike_speed: float = 0.0  #: [m/s] hammer: downward head speed to reach while lifted (0 = not checked)


@dataclass(frozen=True)
class PartitionConfig:
    """A vertical board on the table (a task's partition): centre [m] and half extents [m], world frame."""

    enabled: bool = False
    center: tuple = (0.0, 0.0, 0.0)
    half: tuple = (0.0, 0.0, 0.0)


@dataclass(frozen=True)
class DemoScriptConfig:
    """The scripted demonstration of ``dsr data demos`` (dsr.data.demos). ``script``: one of DEMO_SCRIPTS, or
    None for a task without one (its demonstrations come from ``dsr data import``). The other keys parametrize
    ``pick_place``: a pinch across the object from above, a lift, a move and a placement (docs/tasks.md)."""

    script: str | None = None
    #: [m] object-frame point the pinch closes around (None: the centre of the object's bounding box)
    grasp_center: tuple | None = None
    grasp_width: float = 0.0  #: [m] the object's width along world x at the grasp (0: the bounding box's)
    lift_height: float = 0.12  #: [m] how high the object is carried above its rest pose
    #: [m] (dx, dy) from the start to the placement in the script's canonical frame, turned with the start yaw
    #: (None: to the target region's centre when the task has a region, else back in place)
    place_offset: tuple | None = None


@dataclass(frozen=True)
class TaskConfig:
    name: str
    text: str  #: the prior's text description (the one source for the data, the prior and the simulator)
    object: ObjectConfig = field(default_factory=ObjectConfig)
    init: InitRegion = field(default_factory=InitRegion)
    target: TargetConfig = field(default_factory=TargetConfig)
    success: SuccessConfig = field(default_factory=SuccessConfig)
    partition: PartitionConfig = field(default_factory=PartitionConfig)
    demo: DemoScriptConfig = field(default_factory=DemoScriptConfig)
    episode_s: float = 10.0  #: episode length [s]
    #: the task's place among the benchmark's tasks (TASK_NAMES, ``--task all``), None for any other task
    benchmark_index: int | None = None
    #: (7,) [rad] the arm starts on the canonical start pose's IK solution next to this configuration
    #: (dsr.sim.start.start_configuration); None: the one solved from the robot's q_home
    arm_start_near: tuple | None = None
    path: str = ""  #: the YAML file it was read from ("" for a mapping)

    @property
    def object_name(self) -> str:
        return self.object.name or self.name

    @property
    def symmetry_axis(self) -> tuple | None:
        return self.object.symmetry_axis

    @property
    def seed_stream(self) -> int:
        """The task's stream of seeded draws in ``dsr data demos`` / ``augment``: its benchmark index, else a
        number derived from its name (stable across runs and machines)."""
        if self.benchmark_index is not None:
            return self.benchmark_index
        return 1000 + zlib.crc32(self.name.encode()) % 1_000_000

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


@dataclass(frozen=True)
class _TaskFile:
    """The keys of a task's YAML file; ``task``: the file's own task name, checked against the task."""

    task: str | None = None
    text: str | None = None
    benchmark_index: int | None = None
    episode_s: float = TaskConfig.__dataclass_fields__["episode_s"].default
    arm_start_near: tuple | None = None
    object: ObjectConfig = field(default_factory=ObjectConfig)
    init: InitRegion = field(default_factory=InitRegion)
    target: TargetConfig = field(default_factory=TargetConfig)
    success: SuccessConfig = field(default_factory=SuccessConfig)
    partition: PartitionConfig = field(default_factory=PartitionConfig)
    demo: DemoScriptConfig = field(default_factory=DemoScriptConfig)


_SECTIONS = ("object", "init", "target", "success", "partition", "demo")
_POSITIVE = {("object", "mass"), ("object", "friction"), ("object", "scale"), ("success", "pos_tol"),
             ("success", "angle_tol_deg"), ("success", "upright_tol_deg"), ("success", "max_speed")}
_NONNEG = {("success", "lift_height"), ("success", "pour_tilt_deg"), ("success", "strike_speed"),
           ("demo", "grasp_width"), ("demo", "lift_height")}
#: tuple fields of no fixed length in the dataclass (their default is None): the length they must have
_LENGTHS = {("object", "symmetry_axis"): 3, ("demo", "grasp_center"): 3, ("demo", "place_offset"): 2}


def _check_value(sec: str, key: str, v, where: str) -> None:
    """Ranges of one (type-checked) section value; raises TaskConfigError naming ``sec.key``."""
    w = f"{where}: {sec}.{key}"
    if v is None or isinstance(v, (bool, str, list)):
        return
    if isinstance(v, tuple):
        n = _LENGTHS.get((sec, key))
        if n is not None and len(v) != n:
            raise TaskConfigError(f"{w}: expected a list of {n} numbers, got {list(v)}")
        if not all(np.isfinite(x) for x in v):
            raise TaskConfigError(f"{w}: expected a list of {len(v)} finite numbers, got {list(v)}")
        if sec == "init" and not v[0] <= v[1]:
            raise TaskConfigError(f"{w}: expected [low, high] with low <= high, got {list(v)}")
        if key in ("region_half", "half") and min(v) < 0:
            raise TaskConfigError(f"{w}: half extents must be >= 0, got {list(v)}")
        if (sec, key) == ("object", "symmetry_axis") and not np.linalg.norm(v) > 0:
            raise TaskConfigError(f"{w}: expected a non-zero axis [x, y, z] (or null), got {list(v)}")
        return
    if not np.isfinite(v):
        raise TaskConfigError(f"{w}: expected a finite number, got {v!r}")
    if (sec, key) in _POSITIVE and v <= 0:
        raise TaskConfigError(f"{w}: must be > 0, got {v}")
    if (sec, key) in _NONNEG and v < 0:
        raise TaskConfigError(f"{w}: must be >= 0, got {v}")
    if (sec, key) == ("success", "upright_tol_deg") and v > 180:
        raise TaskConfigError(f"{w}: must be <= 180, got {v}")


def _mesh_files(v, where: str, base_dir: Path) -> tuple[str, ...]:
    """``object.mesh`` (a path or a non-empty list of paths) as absolute paths of existing OBJ/STL files."""
    w = f"{where}: object.mesh"
    items = [v] if isinstance(v, str) else v
    if not isinstance(items, list) or not items or not all(isinstance(x, str) and x for x in items):
        raise TaskConfigError(f"{w}: expected a mesh file (OBJ or STL, relative to the YAML) or a non-empty list "
                              f"of them, got {v!r}")
    out = []
    for x in items:
        p = Path(x) if Path(x).is_absolute() else base_dir / x
        if p.suffix.lower() not in MESH_SUFFIXES:
            raise TaskConfigError(f"{w}: expected an OBJ or STL file ({', '.join(MESH_SUFFIXES)}), got {x!r}")
        if not p.is_file():
            raise TaskConfigError(f"{w}: mesh file {p} not found (a path relative to the YAML file)")
        out.append(str(p.resolve()))
    return tuple(out)


def task_config_from_dict(name: str, d: dict, where: str = "<dict>", base_dir: str | Path | None = None,
                          path: str = "") -> TaskConfig:
    """Build task ``name``'s config from a mapping of the YAML's keys, validating every key. ``base_dir``: what
    relative ``object.mesh`` paths are relative to (default: the working directory); ``path``: the source file."""
    if not isinstance(name, str) or not _NAME.fullmatch(name) or name == "all":
        raise TaskConfigError(f"{where}: task: expected a task name of letters, digits, '_' and '-' (not 'all'), "
                              f"got {name!r}")
    if isinstance(d, dict):  # a section with nothing under it (``partition:``) is an empty one
        d = {k: {} if v is None and k in _SECTIONS else v for k, v in d.items()}
    kw = build_kwargs(_TaskFile, d, where, error=TaskConfigError)
    if kw.pop("task", None) not in (None, name):
        raise TaskConfigError(f"{where}: task: the file is for another task than {name!r}")
    if not kw.get("episode_s", 1.0) > 0:
        raise TaskConfigError(f"{where}: episode_s: expected a number > 0, got {kw['episode_s']!r}")
    for sec, body in kw.items():
        if dataclasses.is_dataclass(body):
            for f in dataclasses.fields(body):
                _check_value(sec, f.name, getattr(body, f.name), where)
    near = kw.get("arm_start_near")
    if near is not None:
        if not (isinstance(near, (list, tuple)) and len(near) == 7
                and all(isinstance(x, (int, float)) and not isinstance(x, bool) and np.isfinite(x) for x in near)):
            raise TaskConfigError(f"{where}: arm_start_near: expected a list of 7 finite joint angles [rad] (or "
                                  f"null), got {near!r}")
        kw["arm_start_near"] = tuple(float(x) for x in near)
    index = kw.get("benchmark_index")
    if index is not None and index < 0:
        raise TaskConfigError(f"{where}: benchmark_index: expected an integer >= 0 (or null), got {index}")
    text = kw.get("text")
    if not (isinstance(text, str) and text.strip()):
        raise TaskConfigError(f"{where}: text: expected the task's text description (a non-empty string), "
                              f"got {text!r}")
    obj = kw.get("object", ObjectConfig())
    if (obj.shape is None) == (obj.mesh is None):
        raise TaskConfigError(f"{where}: object: expected exactly one of object.shape (one of {list(SHAPES)}) and "
                              f"object.mesh (an OBJ or STL file, or a list of them), got "
                              f"{'both' if obj.shape is not None else 'neither'}")
    if obj.shape is not None and obj.shape not in SHAPES:
        raise TaskConfigError(f"{where}: object.shape: expected one of {list(SHAPES)}, got {obj.shape!r}")
    if obj.mesh is not None:
        obj = dataclasses.replace(obj, mesh=_mesh_files(obj.mesh, where, Path(base_dir or ".")))
    if obj.symmetry_axis is not None:
        obj = dataclasses.replace(obj, symmetry_axis=tuple(float(x) for x in obj.symmetry_axis))
    kw["object"] = obj
    demo = kw.get("demo", DemoScriptConfig())
    if demo.script is not None and demo.script not in DEMO_SCRIPTS:
        raise TaskConfigError(f"{where}: demo.script: expected one of {list(DEMO_SCRIPTS)} or null (no scripted "
                              f"demonstrations), got {demo.script!r}")
    return TaskConfig(name=name, path=str(path), **kw)


def read_task_file(path: str | Path, name: str | None = None) -> TaskConfig:
    """The task config in YAML file ``path`` (``base:`` inheritance as in dsr.config_loader), for task ``name``
    (default: the file's stem)."""
    p = Path(path)
    if p.suffix not in (".yaml", ".yml"):
        raise TaskConfigError(f"{p}: expected a task YAML file (.yaml)")
    # a base's ``task:`` names the base: a file that inherits it is a task of its own
    d, p = read_yaml_profile("tasks", p, TaskConfigError, path_keys=PATH_KEYS, own_keys=("task",))
    return task_config_from_dict(p.stem if name is None else name, d, str(p), base_dir=p.parent, path=str(p))


def load_task_config(task: str, path: str | Path | None = None) -> TaskConfig:
    """The config of registered task ``task`` (dsr.tasks.registry: configs/tasks/<task>.yaml of this checkout or
    a ``DSR_TASKS_DIR`` folder), or of the file ``path`` for task ``task`` when given."""
    if path is None:
        from dsr.tasks.registry import task_file

        path = task_file(task)
    return read_task_file(path, task)

