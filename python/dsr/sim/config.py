"""Typed configuration of the batched simulation environment (YAML files in configs/sim/).

Every section is a dataclass; ``load_sim_config`` builds it from a YAML mapping, rejects unknown keys and checks
every value's type and range, raising ``ValueError`` that names the offending key (``sim.action.representation``).
Defaults: the paper's Table 6 (residual action), Table 9 (domain randomization), 20 Hz policy / 120 Hz physics.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field, fields
from pathlib import Path

from dsr.config_loader import build_kwargs, deep_merge, field_default, plain, read_yaml_profile, split_where

__all__ = [
    "ACTION_REPRESENTATIONS", "KNOWN_TASKS", "Range", "PhysicsConfig", "ActionConfig", "ObservationConfig",
    "RandomizationConfig", "RequeryConfig", "PushConfig",
    "PARAM_NAMES", "CONTACT_COMBINE_RULES", "SimConfig", "load_sim_config", "sim_config_from_dict", "sim_config_to_dict",
    "save_sim_config",
]

#: The six action representations of App. D (``kinematic_retargeting`` has no policy: zero-dimensional action).
ACTION_REPRESENTATIONS = (
    "task_residual", "task_absolute", "joint_residual", "joint_absolute", "object_centric", "kinematic_retargeting",
)
#: the action representations in the rows' order of the paper's Table 2, and their names there
TABLE2_ORDER = ("kinematic_retargeting", "joint_absolute", "joint_residual", "task_absolute", "object_centric",
                "task_residual")
ACTION_NAMES = {"kinematic_retargeting": "Kinematic retargeting", "joint_absolute": "Joint-space absolute",
                "joint_residual": "Joint-space residual", "task_absolute": "Task-space absolute",
                "object_centric": "Object-centric hybrid", "task_residual": "Task-space residual (ours)"}
#: The benchmark's five task scenes (dsr.tasks.TASK_NAMES); ``task`` may name any task of the registry
#: (dsr.tasks.registry: configs/tasks/*.yaml and the DSR_TASKS_DIR folders).
KNOWN_TASKS = ("bottle", "hammer", "watering_can", "book", "bowl")

Range = tuple  # (low, high) pair of floats, low <= high


@dataclass
class PhysicsConfig:
    """Stepping: ``substeps`` physics steps of ``policy_dt / substeps`` each per policy step."""

    policy_dt: float = 0.05  #: s (20 Hz)
    substeps: int = 6  #: physics steps per policy step (120 Hz)
    nthread: int = 1  #: worker threads of mujoco.rollout (0: the calling thread)
    max_qvel: float = 1.0e3  #: |qvel| above this counts as diverged (rad/s or m/s)
    ik_max_iterations: int = 20  #: DLS iterations per substep (warm-started from the previous substep)
    object_drop_height: float = -0.10  #: m; an object centre below this z ends the episode (terminated)
    #: m; an object farther than this from the reference's object position of the same step ends the episode
    #: (terminated, no bootstrap), 0: off. Early termination on tracking failure (as in reference-tracking RL)
    #: takes away the rest of a failed episode's reward, so that losing the object costs more than the free
    #: upright-orientation part of r_obj pays (see docs/rl.md).
    object_deviation_limit: float = 0.0


@dataclass
class ActionConfig:
    """Action representation and its scales/limits (Table 6 for ``task_residual``; App. D for the others).

    Scales multiply the normalized action u in [-1, 1] per second (velocity-like integration with dt).
    """

    representation: str = "task_residual"
    alpha: float = 0.8  #: EMA coefficient of the residual representations, (0, 1]
    wrist_pos_scale: float = 0.02  #: m
    wrist_rot_scale_deg: float = 5.0  #: deg
    fingertip_scale: float = 0.03  #: m
    wrist_pos_limit: float = 0.10  #: m, residual bound
    wrist_rot_limit_deg: float = 40.0  #: deg, residual bound
    fingertip_limit: float = 0.05  #: m, residual bound
    joint_scale: float = 0.5  #: rad/s per unit action, joint-space residual and the arm of joint-space absolute
    joint_residual_limit: float = 0.3  #: rad, joint-space residual bound
    task_wrist_pos_scale: float = 0.5  #: m/s, task-space absolute wrist velocity scale
    task_wrist_rot_scale: float = 2.0  #: rad/s, task-space absolute wrist angular velocity scale
    task_fingertip_scale: float = 0.5  #: m/s, task-space absolute fingertip velocity scale
    workspace_low: tuple = (-0.30, -0.70, 0.0)  #: m, world box the absolute wrist targets are clipped to
    workspace_high: tuple = (0.90, 0.70, 0.90)
    fingertip_box: float = 0.25  #: m, absolute fingertip targets clipped to |x_i| <= this in the wrist frame


@dataclass
class ObservationConfig:
    history: int = 30  #: K, student proprioception history length (policy steps)
    force_scale: float = 10.0  #: N; f_k = F_k / max(force_scale, |F_k|) (dsr.sim.scene.read_contacts)
    contact_threshold: float = 0.05  #: N; b_k = 1 when |force_k| > this
    #: the contact sensors behind b and f (and the contact rewards and penalties): "mean", their mean over the
    #: policy step's substeps, or "last", its last substep only (dsr.sim.backend.SENSOR_READINGS)
    contact_reading: str = "mean"


def _r(lo: float, hi: float) -> tuple:
    return (float(lo), float(hi))


@dataclass
class RandomizationConfig:
    """Table 9, sampled per instance at reset (uniform). ``enabled: false`` keeps the nominal model."""

    enabled: bool = True
    restitution_via_damping: bool = True  #: map restitution onto the contacts' damping (see randomization.py)
    #: how a contact's friction and restitution come from its two sides (see randomization.py): "mujoco" writes
    #: each side's own values and lets MuJoCo combine them (friction: the larger; restitution: the smaller), so
    #: the object's friction range [0.2, 0.6] never acts while a robot or desk side is above it; "average" gives
    #: the hand-object and object-desk contacts the mean of their sides, PhysX's default combine rule
    contact_combine: str = "mujoco"
    #: which contacts the restitution acts on (with restitution_via_damping): "object_desk", only where the
    #: object meets the desk and partition, the hand's contacts keeping the nominal damping, or "all". PhysX
    #: applies restitution only to impacts faster than its bounce threshold (0.2 m/s in Isaac Gym), which a
    #: grasp's contacts do not reach; the damping mapping acts at every speed and softens held grasps
    restitution_contacts: str = "object_desk"
    #: what e's two friction entries report: "object", the object's own sampled coefficients (Table 9's object
    #: friction), or "hand_contact", the coefficient the hand-object contact has under ``contact_combine`` (with
    #: "mujoco" the larger of the robot's and the object's, so the robot's friction range, which otherwise
    #: masks the object's, is in e)
    intrinsics_friction: str = "object"
    #: an object with a symmetry axis (its task's object.symmetry_axis) starts turned about that axis so that its
    #: drawn COM lies below the axis: the pose it rests in. False: at the reference's pose, from which a lying can
    #: whose COM is off its axis rolls away before the hand arrives (no rolling friction in MuJoCo's condim 3)
    rest_symmetric_objects: bool = True
    robot_mass_scale: tuple = _r(0.5, 1.5)
    robot_static_friction: tuple = _r(0.2, 1.0)
    robot_dynamic_friction: tuple = _r(0.2, 1.0)
    robot_restitution: tuple = _r(0.0, 0.4)
    joint_stiffness_scale: tuple = _r(0.5, 1.5)
    joint_damping_scale: tuple = _r(0.3, 3.0)
    joint_limit_scale: tuple = _r(0.95, 1.05)
    joint_friction_scale: tuple = _r(0.8, 1.2)
    armature_scale: tuple = _r(0.8, 1.2)
    object_mass: tuple = _r(0.1, 1.0)  #: kg
    object_static_friction: tuple = _r(0.2, 0.6)
    object_dynamic_friction: tuple = _r(0.2, 0.6)
    object_restitution: tuple = _r(0.0, 0.4)
    object_com_offset: tuple = _r(-0.02, 0.02)  #: m, per axis
    object_scale: tuple = _r(0.95, 1.05)
    desk_static_friction: tuple = _r(0.5, 1.1)
    desk_dynamic_friction: tuple = _r(0.5, 1.1)
    desk_restitution: tuple = _r(0.0, 0.4)
    gravity_z_offset: tuple = _r(0.0, 0.5)  #: m/s^2, added to gravity's z component


@dataclass
class RequeryConfig:
    """Re-querying the reference sampler mid-episode when the object moves before the grasp (docs/sim_env.md,
    "Re-query when the object moves"; dsr.sim.requery). Off by default.

    An instance re-queries at the end of a step when, before the grasp (the reference's object still rests at
    its first pose, within ``rest_tol_m`` / ``rest_tol_deg``, for at least ``lead_steps`` more frames), the
    object lies farther than ``threshold_m`` or turns more than ``threshold_deg`` from the reference's object
    pose of the current frame. The new
    reference is sampled for the object's current pose and read on at the current frame, its wrist and
    fingertips blended from the old reference's frame into it (no jump) until its hand arrives, at least
    ``lead_steps`` policy steps later (a reference that would arrive sooner is delayed by the difference).
    """

    enabled: bool = False
    threshold_m: float = 0.02  #: m, object position drift from the reference's object that triggers
    threshold_deg: float = 15.0  #: deg, object orientation drift that triggers (symmetric objects: the axes')
    lead_steps: int = 10  #: policy steps, the shortest blend from the old reference into the new one
    max_per_episode: int = 2  #: re-queries an instance may make in one episode
    rest_tol_m: float = 0.005  #: m, a reference's object within this of its first position still rests
    rest_tol_deg: float = 5.0  #: deg, and within this of its first orientation


@dataclass
class PushConfig:
    """A push of the object before the grasp (a robustness probe): at policy step ``step`` of an episode, every
    instance before the grasp (as ``requery`` defines it, with its rest tolerances) has its object
    displaced by ``distance_m`` in a horizontal direction drawn uniformly per instance (the free joint's
    position; the velocity is kept). ``distance_m`` 0: off (the default)."""

    distance_m: float = 0.0  #: m
    step: int = 10  #: policy steps after the episode start


#: The sampled Table 9 parameters, in the order of RandomizationConfig (object_com_offset is 3 values).
PARAM_NAMES = tuple(f.name for f in dataclasses.fields(RandomizationConfig) if isinstance(f.default, tuple))

#: RandomizationConfig.restitution_contacts values.
RESTITUTION_CONTACTS = ("all", "object_desk")

#: RandomizationConfig.contact_combine values.
CONTACT_COMBINE_RULES = ("mujoco", "average")

#: RandomizationConfig.intrinsics_friction values.
INTRINSICS_FRICTION = ("object", "hand_contact")

#: Hard bounds a configured range must stay inside (physically meaningful values).
_RANGE_BOUNDS = {
    "robot_mass_scale": (0.01, 100.0), "robot_static_friction": (0.0, 10.0), "robot_dynamic_friction": (0.0, 10.0),
    "robot_restitution": (0.0, 1.0), "joint_stiffness_scale": (0.01, 100.0), "joint_damping_scale": (0.0, 100.0),
    "joint_limit_scale": (0.5, 1.5), "joint_friction_scale": (0.0, 100.0), "armature_scale": (0.0, 100.0),
    "object_mass": (1e-3, 100.0), "object_static_friction": (0.0, 10.0), "object_dynamic_friction": (0.0, 10.0),
    "object_restitution": (0.0, 1.0), "object_com_offset": (-0.2, 0.2), "object_scale": (0.5, 2.0),
    "desk_static_friction": (0.0, 10.0), "desk_dynamic_friction": (0.0, 10.0), "desk_restitution": (0.0, 1.0),
    "gravity_z_offset": (-5.0, 5.0),
}


@dataclass
class SimConfig:
    task: str = "bottle"
    num_envs: int = 64
    seed: int = 0
    max_episode_steps: int = 0  #: 0: the reference's length
    physics: PhysicsConfig = field(default_factory=PhysicsConfig)
    action: ActionConfig = field(default_factory=ActionConfig)
    observation: ObservationConfig = field(default_factory=ObservationConfig)
    randomization: RandomizationConfig = field(default_factory=RandomizationConfig)
    requery: RequeryConfig = field(default_factory=RequeryConfig)
    push: PushConfig = field(default_factory=PushConfig)
    #: MuJoCo solver/contact options (dsr.sim.scene.ContactSettings fields; empty: the study's chosen defaults)
    contact: dict = field(default_factory=dict)

    def __post_init__(self):
        validate(self)


def _fail(where: str, msg: str):
    raise ValueError(f"{where}: {msg}")


def _positive(where, v, allow_zero=False):
    if not (math.isfinite(v) and (v >= 0 if allow_zero else v > 0)):
        _fail(where, f"must be {'>= 0' if allow_zero else '> 0'} and finite, got {v!r}")


def validate(cfg: SimConfig, where: str = "sim") -> None:
    """Range checks; raises ValueError naming the key."""
    from dsr.tasks.registry import TASKS

    if cfg.task not in TASKS:
        _fail(f"{where}.task", f"unknown task {cfg.task!r}; known: {list(TASKS)}")
    if not (isinstance(cfg.num_envs, int) and cfg.num_envs >= 1):
        _fail(f"{where}.num_envs", f"must be an integer >= 1, got {cfg.num_envs!r}")
    if not (isinstance(cfg.max_episode_steps, int) and cfg.max_episode_steps >= 0):
        _fail(f"{where}.max_episode_steps", f"must be an integer >= 0, got {cfg.max_episode_steps!r}")
    p, w = cfg.physics, f"{where}.physics"
    _positive(f"{w}.policy_dt", p.policy_dt)
    _positive(f"{w}.max_qvel", p.max_qvel)
    if not (isinstance(p.substeps, int) and p.substeps >= 1):
        _fail(f"{w}.substeps", f"must be an integer >= 1, got {p.substeps!r}")
    if not (isinstance(p.ik_max_iterations, int) and p.ik_max_iterations >= 1):
        _fail(f"{w}.ik_max_iterations", f"must be an integer >= 1, got {p.ik_max_iterations!r}")
    if not (isinstance(p.object_deviation_limit, (int, float)) and p.object_deviation_limit >= 0.0):
        _fail(f"{w}.object_deviation_limit", f"must be a number >= 0 (m; 0: off), got {p.object_deviation_limit!r}")
    if not (isinstance(p.nthread, int) and 0 <= p.nthread <= 256):
        _fail(f"{w}.nthread", f"must be an integer in [0, 256], got {p.nthread!r}")
    a, w = cfg.action, f"{where}.action"
    if a.representation not in ACTION_REPRESENTATIONS:
        _fail(f"{w}.representation", f"unknown action representation {a.representation!r}; known: {list(ACTION_REPRESENTATIONS)}")
    if not (0.0 < a.alpha <= 1.0):
        _fail(f"{w}.alpha", f"must be in (0, 1], got {a.alpha!r}")
    for name in ("wrist_pos_scale", "wrist_rot_scale_deg", "fingertip_scale", "wrist_pos_limit", "wrist_rot_limit_deg",
                 "fingertip_limit", "joint_scale", "joint_residual_limit", "task_wrist_pos_scale",
                 "task_wrist_rot_scale", "task_fingertip_scale", "fingertip_box"):
        _positive(f"{w}.{name}", getattr(a, name), allow_zero=True)
    if a.wrist_rot_limit_deg > 180.0:
        _fail(f"{w}.wrist_rot_limit_deg", f"must be <= 180, got {a.wrist_rot_limit_deg!r}")
    for name in ("workspace_low", "workspace_high"):
        v = getattr(a, name)
        if len(v) != 3 or not all(math.isfinite(x) for x in v):
            _fail(f"{w}.{name}", f"expected 3 finite numbers, got {v!r}")
    if any(lo >= hi for lo, hi in zip(a.workspace_low, a.workspace_high)):
        _fail(f"{w}.workspace_low", "must be below workspace_high on every axis")
    o, w = cfg.observation, f"{where}.observation"
    if not (isinstance(o.history, int) and o.history >= 1):
        _fail(f"{w}.history", f"must be an integer >= 1, got {o.history!r}")
    _positive(f"{w}.force_scale", o.force_scale)
    _positive(f"{w}.contact_threshold", o.contact_threshold, allow_zero=True)
    from dsr.sim.backend import SENSOR_READINGS

    if o.contact_reading not in SENSOR_READINGS:
        _fail(f"{w}.contact_reading", f"expected one of {list(SENSOR_READINGS)}, got {o.contact_reading!r}")
    _validate_requery(cfg.requery, f"{where}.requery")
    _validate_push(cfg.push, f"{where}.push")
    from dsr.sim.scene import contact_settings_from_dict

    contact_settings_from_dict(cfg.contact, f"{where}.contact")
    r, w = cfg.randomization, f"{where}.randomization"
    if r.contact_combine not in CONTACT_COMBINE_RULES:
        _fail(f"{w}.contact_combine", f"expected one of {list(CONTACT_COMBINE_RULES)}, got {r.contact_combine!r}")
    if r.intrinsics_friction not in INTRINSICS_FRICTION:
        _fail(f"{w}.intrinsics_friction", f"expected one of {list(INTRINSICS_FRICTION)}, got {r.intrinsics_friction!r}")
    if r.restitution_contacts not in RESTITUTION_CONTACTS:
        _fail(f"{w}.restitution_contacts", f"expected one of {list(RESTITUTION_CONTACTS)}, "
              f"got {r.restitution_contacts!r}")
    for name, (lo_b, hi_b) in _RANGE_BOUNDS.items():
        v = getattr(r, name)
        if len(v) != 2 or not all(math.isfinite(x) for x in v):
            _fail(f"{w}.{name}", f"expected a [low, high] pair of finite numbers, got {v!r}")
        lo, hi = v
        if lo > hi:
            _fail(f"{w}.{name}", f"low {lo} > high {hi}")
        if lo < lo_b or hi > hi_b:
            _fail(f"{w}.{name}", f"range [{lo}, {hi}] outside the allowed [{lo_b}, {hi_b}]")


def _is_number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _is_count(v, lo: int) -> bool:
    return isinstance(v, int) and not isinstance(v, bool) and v >= lo


def _validate_requery(q: RequeryConfig, w: str) -> None:
    if not isinstance(q.enabled, bool):
        _fail(f"{w}.enabled", f"must be true or false, got {q.enabled!r}")
    if not (_is_number(q.threshold_m) and q.threshold_m > 0):
        _fail(f"{w}.threshold_m", f"must be a number > 0 [m], got {q.threshold_m!r}")
    if not (_is_number(q.threshold_deg) and 0 < q.threshold_deg <= 180):
        _fail(f"{w}.threshold_deg", f"must be a number in (0, 180] [deg], got {q.threshold_deg!r}")
    if not _is_count(q.lead_steps, 1):
        _fail(f"{w}.lead_steps", f"must be an integer >= 1 [policy steps], got {q.lead_steps!r}")
    if not _is_count(q.max_per_episode, 1):
        _fail(f"{w}.max_per_episode", f"must be an integer >= 1, got {q.max_per_episode!r}")
    if not (_is_number(q.rest_tol_m) and q.rest_tol_m > 0):
        _fail(f"{w}.rest_tol_m", f"must be a number > 0 [m], got {q.rest_tol_m!r}")
    if not (_is_number(q.rest_tol_deg) and 0 < q.rest_tol_deg <= 180):
        _fail(f"{w}.rest_tol_deg", f"must be a number in (0, 180] [deg], got {q.rest_tol_deg!r}")


def _validate_push(p: PushConfig, w: str) -> None:
    if not (_is_number(p.distance_m) and 0 <= p.distance_m <= 0.5):
        _fail(f"{w}.distance_m", f"must be a number in [0, 0.5] [m] (0: off), got {p.distance_m!r}")
    if not _is_count(p.step, 1):
        _fail(f"{w}.step", f"must be an integer >= 1 [policy steps], got {p.step!r}")


def sim_config_from_dict(d: dict, where: str = "sim") -> SimConfig:
    """A SimConfig from a mapping (the YAML file's ``sim:`` section or the whole file). ``where`` is
    ``[<file>: ]<root>``, as in ``validate``'s messages: keys are named ``<root>.<dotted key>``."""
    kw = build_kwargs(SimConfig, d, *split_where(where))
    # built without __init__, whose __post_init__ would validate under the name "sim" instead of the file's
    cfg = SimConfig.__new__(SimConfig)
    for f in fields(SimConfig):
        setattr(cfg, f.name, kw[f.name] if f.name in kw else field_default(f))
    validate(cfg, where)
    return cfg


def load_sim_config(path: str | Path | None = None, **overrides) -> SimConfig:
    """Defaults, overridden by the YAML file at ``path`` (top-level keys of SimConfig, optionally under ``sim:``;
    ``base:`` inheritance as in dsr.config_loader), then by keyword ``overrides`` of top-level keys (e.g.
    ``num_envs=8``; nested sections merge key by key: ``physics={"nthread": 2}``)."""
    d: dict = {}
    where = "sim"
    if path is not None:
        d, p = read_yaml_profile("sim", path, not_found=FileNotFoundError)
        if set(d) == {"sim"}:
            d = d["sim"]
        where = f"{p}: sim"
    return sim_config_from_dict(deep_merge(d, overrides), where)


def sim_config_to_dict(cfg: SimConfig) -> dict:
    """Plain nested dict (tuples as lists), round-trips through ``sim_config_from_dict``."""
    return plain(dataclasses.asdict(cfg))


def save_sim_config(cfg: SimConfig, path: str | Path) -> Path:
    """Writes the resolved config as YAML (atomically), loadable with ``load_sim_config(path)``."""
    import yaml

    from dsr.io_utils import atomic_write_text

    text = "# resolved dsr.sim.config.SimConfig\n" + yaml.safe_dump({"sim": sim_config_to_dict(cfg)}, sort_keys=False)
    return atomic_write_text(path, text)
