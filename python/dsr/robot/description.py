"""Load and validate the robot description JSON (the single source of the robot's kinematics).

The same file is compiled into the C++ core by CMake (``dsr/default_description.hpp``) and read here at run
time, so a user's own description reaches the kernels without recompiling.
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

__all__ = ["DEFAULT_DESCRIPTION_PATH", "DescriptionError", "ArmDescription", "RobotDescription", "load_description"]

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
class RobotDescription:
    name: str
    path: Path
    arm: ArmDescription
    raw: dict = field(repr=False)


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
    return RobotDescription(name=str(raw.get("name", path.stem)), path=path, arm=arm, raw=raw)
