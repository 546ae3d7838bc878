"""Load and validate the robot description JSON (the single source of the robot's kinematics).

The same file is compiled into the C++ core by CMake (``dsr/default_description.hpp``) and read here at run
time, so a user's own description reaches the kernels without recompiling.
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

__all__ = [
    "DEFAULT_DESCRIPTION_PATH",
    "DescriptionError",
    "ArmDescription",
    "PoseDescription",
    "HandDescription",
    "RobotDescription",
    "load_description",
]

DEFAULT_DESCRIPTION_PATH = Path(__file__).with_name("panda_allegro.json")

ARM_JOINT_KEYS = ("a", "d", "alpha", "q_min", "q_max", "dq_max", "ddq_max", "dddq_max", "tau_max")


class DescriptionError(ValueError):
    """A robot description file is malformed; the message names the file and the field."""


@dataclass(frozen=True)
class ArmDescription:
    """The 7-DoF arm in modified (Craig) DH parameters. Arrays have shape (7,)."""

    joint_names: tuple[str, ...]
    a: np.ndarray
    d: np.ndarray
    alpha: np.ndarray
    q_min: np.ndarray
    q_max: np.ndarray
    dq_max: np.ndarray
    ddq_max: np.ndarray
    dddq_max: np.ndarray
    tau_max: np.ndarray
    flange_dh: np.ndarray  # (3,) [a, d, alpha]
    q_home: np.ndarray


@dataclass(frozen=True)
class PoseDescription:
    """A rigid pose; as T_a_to_b it maps points of frame a into frame b. pos (3,) [m], quat_wxyz (4,) unit."""

    pos: np.ndarray
    quat_wxyz: np.ndarray

    def as_array(self) -> np.ndarray:
        """(7,) [x, y, z, qw, qx, qy, qz]."""
        return np.concatenate([self.pos, self.quat_wxyz])


@dataclass(frozen=True)
class HandDescription:
    """The 16-DoF four-finger hand, everything in the hand's root (wrist) frame (docs/conventions.md).

    Fingers in the order thumb, index, middle, ring; joint k of finger f is hand joint 4 f + k. Each finger is a
    chain: its base pose (the joint-0 body in the wrist frame), then per joint the body offset ``joint_pos`` in
    the previous body's frame (joint 0: in the base frame) and the unit axis ``joint_axis`` in the body's own
    frame, then the fingertip point ``tip`` in the last body's frame.
    """

    finger_names: tuple[str, ...]  # (4,)
    joint_names: tuple[str, ...]  # (16,)
    base_pos: np.ndarray  # (4, 3) [m], wrist frame
    base_quat_wxyz: np.ndarray  # (4, 4), normalized
    joint_pos: np.ndarray  # (16, 3) [m]
    joint_axis: np.ndarray  # (16, 3), unit
    q_min: np.ndarray  # (16,) [rad]
    q_max: np.ndarray  # (16,) [rad]
    tip: np.ndarray  # (4, 3) [m]
    T_menagerie_palm_to_root: PoseDescription | None  # cross-check offset to the MuJoCo Menagerie palm frame

    @property
    def base_pose(self) -> np.ndarray:
        """(4, 7) per finger [x, y, z, qw, qx, qy, qz], the packing of ``dsr._core.HandModel``."""
        return np.concatenate([self.base_pos, self.base_quat_wxyz], axis=1)


@dataclass(frozen=True)
class RobotDescription:
    name: str
    path: Path
    arm: ArmDescription
    raw: dict = field(repr=False)
    hand: HandDescription | None = None  # None when the file has no "hand" section
    T_hand_to_flange: PoseDescription | None = None  # the hand root frame in the arm's flange frame


def _number(value, where: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not np.isfinite(value):
        raise DescriptionError(f"{where}: expected a finite number, got {value!r}")
    return float(value)


def _get(obj: dict, key: str, where: str):
    if not isinstance(obj, dict) or key not in obj:
        raise DescriptionError(f"{where}: missing key '{key}'")
    return obj[key]


def _parse_arm(raw: dict, where: str) -> ArmDescription:
    joints = _get(raw, "joints", where)
    if not isinstance(joints, list) or len(joints) != 7:
        raise DescriptionError(f"{where}.joints: expected a list of 7 joints, got {type(joints).__name__} of length "
                               f"{len(joints) if isinstance(joints, list) else '-'}")
    cols = {k: np.array([_number(_get(j, k, f"{where}.joints[{i}]"), f"{where}.joints[{i}].{k}")
                         for i, j in enumerate(joints)]) for k in ARM_JOINT_KEYS}
    bad = np.nonzero(cols["q_min"] >= cols["q_max"])[0]
    if bad.size:
        raise DescriptionError(f"{where}.joints[{bad[0]}]: q_min must be < q_max")
    for k in ("dq_max", "ddq_max", "dddq_max", "tau_max"):
        bad = np.nonzero(cols[k] <= 0)[0]
        if bad.size:
            raise DescriptionError(f"{where}.joints[{bad[0]}].{k}: must be > 0")
    flange = _get(raw, "flange", where)
    flange_dh = np.array([_number(_get(flange, k, f"{where}.flange"), f"{where}.flange.{k}") for k in ("a", "d", "alpha")])
    q_home = np.array([_number(v, f"{where}.q_home[{i}]") for i, v in enumerate(_get(raw, "q_home", where))])
    if q_home.shape != (7,):
        raise DescriptionError(f"{where}.q_home: expected 7 values, got {q_home.shape[0]}")
    names = tuple(str(_get(j, "name", f"{where}.joints[{i}]")) for i, j in enumerate(joints))
    return ArmDescription(joint_names=names, flange_dh=flange_dh, q_home=q_home, **cols)


def _vector(value, length: int, where: str) -> np.ndarray:
    if not isinstance(value, list) or len(value) != length:
        raise DescriptionError(f"{where}: expected a list of {length} numbers, got {value!r}")
    return np.array([_number(v, f"{where}[{i}]") for i, v in enumerate(value)])


def _pose(raw, where: str) -> PoseDescription:
    pos = _vector(_get(raw, "pos", where), 3, f"{where}.pos")
    quat = _vector(_get(raw, "quat_wxyz", where), 4, f"{where}.quat_wxyz")
    norm = np.linalg.norm(quat)
    if abs(norm - 1.0) > 1e-3:
        raise DescriptionError(f"{where}.quat_wxyz: expected a unit quaternion, got norm {norm:.6g}")
    return PoseDescription(pos=pos, quat_wxyz=quat / norm)


HAND_NUM_FINGERS = 4
HAND_JOINTS_PER_FINGER = 4


def _parse_hand(raw: dict, where: str) -> tuple[HandDescription, PoseDescription]:
    fingers = _get(raw, "fingers", where)
    if not isinstance(fingers, list) or len(fingers) != HAND_NUM_FINGERS:
        raise DescriptionError(f"{where}.fingers: expected a list of 4 fingers (thumb, index, middle, ring), got "
                               f"{len(fingers) if isinstance(fingers, list) else type(fingers).__name__}")
    names, joint_names, base_pos, base_quat, tips = [], [], [], [], []
    joint_pos, joint_axis, q_min, q_max = [], [], [], []
    for f, finger in enumerate(fingers):
        fw = f"{where}.fingers[{f}]"
        names.append(str(_get(finger, "name", fw)))
        base = _pose(_get(finger, "base", fw), f"{fw}.base")
        base_pos.append(base.pos)
        base_quat.append(base.quat_wxyz)
        tips.append(_vector(_get(finger, "tip", fw), 3, f"{fw}.tip"))
        joints = _get(finger, "joints", fw)
        if not isinstance(joints, list) or len(joints) != HAND_JOINTS_PER_FINGER:
            raise DescriptionError(f"{fw}.joints: expected a list of 4 joints, got "
                                   f"{len(joints) if isinstance(joints, list) else type(joints).__name__}")
        for j, joint in enumerate(joints):
            jw = f"{fw}.joints[{j}]"
            joint_names.append(str(_get(joint, "name", jw)))
            joint_pos.append(_vector(_get(joint, "pos", jw), 3, f"{jw}.pos"))
            axis = _vector(_get(joint, "axis", jw), 3, f"{jw}.axis")
            if abs(np.linalg.norm(axis) - 1.0) > 1e-9:
                raise DescriptionError(f"{jw}.axis: expected a unit vector, got norm {np.linalg.norm(axis):.6g}")
            joint_axis.append(axis)
            lo, hi = _number(_get(joint, "q_min", jw), f"{jw}.q_min"), _number(_get(joint, "q_max", jw), f"{jw}.q_max")
            if not lo < hi:
                raise DescriptionError(f"{jw}: q_min must be < q_max (got {lo} >= {hi})")
            q_min.append(lo)
            q_max.append(hi)
    palm = raw.get("T_menagerie_palm_to_root")
    hand = HandDescription(
        finger_names=tuple(names), joint_names=tuple(joint_names), base_pos=np.array(base_pos),
        base_quat_wxyz=np.array(base_quat), joint_pos=np.array(joint_pos), joint_axis=np.array(joint_axis),
        q_min=np.array(q_min), q_max=np.array(q_max), tip=np.array(tips),
        T_menagerie_palm_to_root=None if palm is None else _pose(palm, f"{where}.T_menagerie_palm_to_root"))
    mount = _get(raw, "mount", where)
    T_hand_to_flange = _pose(_get(mount, "T_hand_to_flange", f"{where}.mount"), f"{where}.mount.T_hand_to_flange")
    return hand, T_hand_to_flange


def load_description(path: str | Path | None = None) -> RobotDescription:
    """Load a robot description JSON; ``None`` loads the shipped default.

    Raises:
        DescriptionError: the file is missing, not JSON, or a field is missing or out of range.
    """
    path = Path(path) if path is not None else DEFAULT_DESCRIPTION_PATH
    try:
        raw = json.loads(path.read_text())
    except FileNotFoundError:
        raise DescriptionError(f"{path}: robot description file not found") from None
    except json.JSONDecodeError as e:
        raise DescriptionError(f"{path}: not valid JSON ({e})") from None
    where = str(path)
    arm = _parse_arm(_get(raw, "arm", where), f"{where}: arm")
    hand = T_hand_to_flange = None
    if "hand" in raw:
        hand, T_hand_to_flange = _parse_hand(raw["hand"], f"{where}: hand")
    return RobotDescription(name=str(raw.get("name", path.stem)), path=path, arm=arm, raw=raw, hand=hand,
                            T_hand_to_flange=T_hand_to_flange)
