"""Typed task configurations (one YAML file per task in configs/tasks/), validated on load.

Every key of a YAML file must name a field below; unknown keys, wrong types and values out of range raise
``TaskConfigError`` naming the file and the key (``bottle.yaml: success.pos_tol: must be > 0``).
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from dsr.config_loader import build_kwargs, read_yaml_profile
from dsr.data.demos import TASKS
from dsr.paths import config_dir

__all__ = ["TaskConfigError", "ObjectConfig", "InitRegion", "TargetConfig", "SuccessConfig", "PartitionConfig",
           "TaskConfig", "TASK_NAMES", "CONFIG_DIR", "load_task_config", "task_config_from_dict"]

TASK_NAMES = tuple(TASKS)
CONFIG_DIR = config_dir("tasks")


class TaskConfigError(ValueError):
    """A task name or a task config key is invalid; the message names it."""


@dataclass(frozen=True)
class ObjectConfig:
    """Nominal object properties (the domain randomization of Table 9 varies them around these)."""

    mass: float = 0.2  #: [kg] total
    friction: float = 0.6  #: sliding friction coefficient of the object's geoms
    scale: float = 1.0  #: uniform scale of the nominal shape (dsr.tasks.objects gives the shape in metres)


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
class TaskConfig:
    name: str
    text: str  #: the prior's text description (dsr.data.demos.TASKS: one source)
    object_name: str
    symmetry_axis: tuple | None  #: object-frame axis of rotational symmetry, or None
    object: ObjectConfig = field(default_factory=ObjectConfig)
    init: InitRegion = field(default_factory=InitRegion)
    target: TargetConfig = field(default_factory=TargetConfig)
    success: SuccessConfig = field(default_factory=SuccessConfig)
    partition: PartitionConfig = field(default_factory=PartitionConfig)
    episode_s: float = 10.0  #: episode length [s]

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


@dataclass(frozen=True)
class _TaskFile:
    """The keys of a task's YAML file: TaskConfig's sections and episode length (its name, text, object and
    symmetry axis come from dsr.data.demos.TASKS), and the file's own task name, checked against the task."""

    task: str | None = None
    episode_s: float = TaskConfig.__dataclass_fields__["episode_s"].default
    object: ObjectConfig = field(default_factory=ObjectConfig)
    init: InitRegion = field(default_factory=InitRegion)
    target: TargetConfig = field(default_factory=TargetConfig)
    success: SuccessConfig = field(default_factory=SuccessConfig)
    partition: PartitionConfig = field(default_factory=PartitionConfig)


_SECTIONS = ("object", "init", "target", "success", "partition")
_POSITIVE = {("object", "mass"), ("object", "friction"), ("object", "scale"), ("success", "pos_tol"),
             ("success", "angle_tol_deg"), ("success", "upright_tol_deg"), ("success", "max_speed")}
_NONNEG = {("success", "lift_height"), ("success", "pour_tilt_deg"), ("success", "strike_speed")}


def _check_value(sec: str, key: str, v, where: str) -> None:
    """Ranges of one (type-checked) section value; raises TaskConfigError naming ``sec.key``."""
    w = f"{where}: {sec}.{key}"
    if isinstance(v, bool):
        return
    if isinstance(v, tuple):
        if not all(np.isfinite(x) for x in v):
            raise TaskConfigError(f"{w}: expected a list of {len(v)} finite numbers, got {list(v)}")
        if len(v) == 2 and not v[0] <= v[1]:
            raise TaskConfigError(f"{w}: expected [low, high] with low <= high, got {list(v)}")
        if key in ("region_half", "half") and min(v) < 0:
            raise TaskConfigError(f"{w}: half extents must be >= 0, got {list(v)}")
        return
    if not np.isfinite(v):
        raise TaskConfigError(f"{w}: expected a finite number, got {v!r}")
    if (sec, key) in _POSITIVE and v <= 0:
        raise TaskConfigError(f"{w}: must be > 0, got {v}")
    if (sec, key) in _NONNEG and v < 0:
        raise TaskConfigError(f"{w}: must be >= 0, got {v}")
    if (sec, key) == ("success", "upright_tol_deg") and v > 180:
        raise TaskConfigError(f"{w}: must be <= 180, got {v}")


def task_config_from_dict(name: str, d: dict, where: str = "<dict>") -> TaskConfig:
    """Build a task's config from a mapping of sections (the YAML content), validating every key."""
    if name not in TASKS:
        raise TaskConfigError(f"task: unknown task {name!r}; known: {list(TASK_NAMES)}")
    spec = TASKS[name]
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
    return TaskConfig(name=name, text=spec.text, object_name=spec.object_name,
                      symmetry_axis=None if spec.symmetry_axis is None else tuple(float(x) for x in spec.symmetry_axis),
                      **kw)


def load_task_config(task: str, path: str | Path | None = None) -> TaskConfig:
    """The config of ``task`` from ``path`` (default: configs/tasks/<task>.yaml of this checkout; ``base:``
    inheritance as in dsr.config_loader)."""
    if task not in TASKS:
        raise TaskConfigError(f"task: unknown task {task!r}; known: {list(TASK_NAMES)}")
    d, p = read_yaml_profile("tasks", task if path is None else Path(path), TaskConfigError)
    return task_config_from_dict(task, d, str(p))
