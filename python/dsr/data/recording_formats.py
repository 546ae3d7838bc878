"""Readers for world-frame hand keypoint recordings (``dsr data import``): ``.npz``, ``.json`` and ``.csv``.

A recording of T frames holds, all in the world frame [m]:

================= ============ =========================================================================
field             shape        meaning
================= ============ =========================================================================
keypoints_world   (T, K, 3)    hand keypoints, K = 21 (mano21, mediapipe21) or 25 (dsr25)
object_pos        (T, 3)       object position
object_rot        (T, 3, 3)    R_object_to_world, or instead
object_quat       (T, 4)       the same rotation as a quaternion [w, x, y, z] (normalized on reading)
fps               scalar       frame rate [Hz]; ``--fps`` overrides or supplies it
wrist_pos         (T, 3)       optional: wrist position (the wrist keypoint)
wrist_rot         (T, 3, 3)    optional: R_wrist_to_world (docs/conventions.md), or instead
wrist_quat        (T, 4)       optional: the same as a quaternion [w, x, y, z]
================= ============ =========================================================================

``.npz`` holds these arrays under these names and ``.json`` one object with these names and nested lists;
other keys are ignored. ``.csv`` has a header row and one row per frame, with the columns
``kp{k}_x, kp{k}_y, kp{k}_z`` for k = 0..K-1, ``obj_x, obj_y, obj_z``, ``obj_qw, obj_qx, obj_qy, obj_qz`` and
optionally ``wrist_x, wrist_y, wrist_z, wrist_qw, wrist_qx, wrist_qy, wrist_qz``, in any order; any other
column is rejected, and the frame rate comes from ``--fps``.

Every problem raises :class:`dsr.data.io.DataValidationError` (a ValueError),
``"<file>: <field>: expected ..., got ..."``.
"""
from __future__ import annotations

import csv
import json
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from dsr import kernels
from dsr.data.io import DataValidationError, _check_array, _check_rotations, _open_npz

__all__ = ["KEYPOINT_COUNTS", "EXTENSIONS", "KeypointRecording", "read_keypoint_recording", "csv_columns"]

#: Keypoints per frame of each ``--format``.
KEYPOINT_COUNTS = {"mano21": 21, "mediapipe21": 21, "dsr25": 25}
EXTENSIONS = (".npz", ".json", ".csv")
#: A quaternion shorter than this is taken as zero (no rotation can be read from it).
MIN_QUAT_NORM = 1e-8


@dataclass
class KeypointRecording:
    """A validated recording of T frames, all in the world frame (float64, finite).

    Attributes:
        keypoints_world: (T, K, 3) hand keypoints [m].
        object_pos: (T, 3) p_obj_world [m].
        object_rot: (T, 3, 3) R_object_to_world.
        fps: frame rate [Hz].
        wrist_pos: (T, 3) p_wrist_world [m], or None (then the wrist frame is built from the keypoints).
        wrist_rot: (T, 3, 3) R_wrist_to_world, or None.
        path: the file it came from (for messages).
    """

    keypoints_world: np.ndarray
    object_pos: np.ndarray
    object_rot: np.ndarray
    fps: float
    wrist_pos: np.ndarray | None = None
    wrist_rot: np.ndarray | None = None
    path: str = "<recording>"

    @property
    def num_frames(self) -> int:
        return int(self.keypoints_world.shape[0])


def csv_columns(num_keypoints: int, wrist: bool = False) -> list[str]:
    """The CSV header of a recording with ``num_keypoints`` keypoints (and the wrist pose when ``wrist``)."""
    cols = [f"kp{k}_{a}" for k in range(num_keypoints) for a in "xyz"]
    cols += ["obj_x", "obj_y", "obj_z", "obj_qw", "obj_qx", "obj_qy", "obj_qz"]
    if wrist:
        cols += ["wrist_x", "wrist_y", "wrist_z", "wrist_qw", "wrist_qx", "wrist_qy", "wrist_qz"]
    return cols


def read_keypoint_recording(path: str | os.PathLike, fmt: str, fps: float | None = None) -> KeypointRecording:
    """Read and validate one recording file (.npz, .json or .csv) in keypoint format ``fmt``.

    ``fps`` (from ``--fps``) overrides the file's frame rate or supplies it (CSV has none).
    Raises DataValidationError naming the file and the field.
    """
    where = str(path)
    if fmt not in KEYPOINT_COUNTS:
        raise ValueError(f"format: expected one of {sorted(KEYPOINT_COUNTS)}, got {fmt!r}")
    ext = Path(path).suffix.lower()
    if ext not in EXTENSIONS:
        raise DataValidationError(where, "file", f"a recording with extension {', '.join(EXTENSIONS)}",
                                  repr(Path(path).suffix))
    if not Path(path).is_file():
        raise DataValidationError(where, "file", "an existing file", "no such file")
    fields = {".npz": _read_npz_fields, ".json": _read_json_fields, ".csv": _read_csv_fields}[ext](path, where)
    return _validate_fields(fields, where, KEYPOINT_COUNTS[fmt], fps)


def _read_npz_fields(path, where) -> dict:
    """npz -> {field: array}; only the fields this reader knows."""
    with _open_npz(path) as z:
        out = {}
        for key in _KNOWN_FIELDS:
            if key in z.files:
                try:
                    out[key] = z[key]
                except ValueError as e:  # an object array, which allow_pickle=False refuses
                    raise DataValidationError(where, key, "a numeric array", f"{type(e).__name__}: {e}") from None
    return out


def _read_json_fields(path, where) -> dict:
    """json (one object of nested lists) -> {field: list or number}."""
    try:
        obj = json.loads(Path(path).read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise DataValidationError(where, "file", "a JSON object", f"{type(e).__name__}: {e}") from None
    if not isinstance(obj, dict):
        raise DataValidationError(where, "file", "a JSON object of fields", type(obj).__name__)
    return {k: v for k, v in obj.items() if k in _KNOWN_FIELDS}


_CSV_GROUPS = {  # column prefix -> (field, component suffixes)
    "obj": {"pos": ("object_pos", "xyz"), "quat": ("object_quat", ("qw", "qx", "qy", "qz"))},
    "wrist": {"pos": ("wrist_pos", "xyz"), "quat": ("wrist_quat", ("qw", "qx", "qy", "qz"))},
}


def _read_csv_fields(path, where) -> dict:
    """csv (header + one row per frame) -> {field: (T, ...) array}. Columns are described in the module doc."""
    with open(path, newline="", encoding="utf-8") as f:
        rows = [r for r in csv.reader(f) if r and any(c.strip() for c in r)]
    if len(rows) < 2:
        raise DataValidationError(where, "file", "a header row and one row per frame", f"{len(rows)} rows")
    header = [c.strip() for c in rows[0]]
    col = {name: j for j, name in enumerate(header)}
    if len(col) != len(header):
        dup = next(n for n in header if header.count(n) > 1)
        raise DataValidationError(where, dup, "each column once", "a repeated column")
    data = np.empty((len(rows) - 1, len(header)))
    for i, r in enumerate(rows[1:]):
        if len(r) != len(header):
            raise DataValidationError(where, f"row {i + 2}", f"{len(header)} cells (as the header)", f"{len(r)}")
        for j, cell in enumerate(r):
            try:
                data[i, j] = float(cell)
            except ValueError:
                raise DataValidationError(where, header[j], "a number", f"{cell!r} in row {i + 2}") from None
    group_names = {f"{prefix}_{x}" for prefix, parts in _CSV_GROUPS.items() for _, sfx in parts.values() for x in sfx}
    for name in header:
        if name.startswith("kp"):
            _kp_index(name, where)
        elif name not in group_names:
            raise DataValidationError(where, name, "only the columns kp{k}_{x,y,z}, obj_{x,y,z}, obj_q{w,x,y,z}, "
                                      "wrist_{x,y,z}, wrist_q{w,x,y,z}", "an unknown column")
    out = {}
    kp_cols = [n for n in header if n.startswith("kp")]
    if kp_cols:
        K = 1 + max(_kp_index(n, where) for n in kp_cols)
        names = [f"kp{k}_{a}" for k in range(K) for a in "xyz"]
        missing = [n for n in names if n not in col]
        if missing:
            raise DataValidationError(where, missing[0], f"columns kp0_x .. kp{K - 1}_z", "a missing column")
        out["keypoints_world"] = data[:, [col[n] for n in names]].reshape(-1, K, 3)
    for prefix, parts in _CSV_GROUPS.items():
        for field, suffixes in parts.values():
            names = [f"{prefix}_{x}" for x in suffixes]
            present = [n for n in names if n in col]
            if present and len(present) != len(names):
                missing = next(n for n in names if n not in col)
                raise DataValidationError(where, missing, f"the columns {', '.join(names)} together",
                                          "a missing column")
            if present:
                out[field] = data[:, [col[n] for n in names]]
    return out


def _kp_index(name, where) -> int:
    """'kp12_y' -> 12; anything else starting with 'kp' is an unknown column."""
    stem, _, axis = name.partition("_")
    if axis not in ("x", "y", "z") or not stem[2:].isdigit():
        raise DataValidationError(where, name, "a keypoint column kp{k}_{x,y,z}", "an unknown column")
    return int(stem[2:])


_KNOWN_FIELDS = ("keypoints_world", "object_pos", "object_rot", "object_quat", "fps",
                 "wrist_pos", "wrist_rot", "wrist_quat")


def _as_float_array(where, name, value) -> np.ndarray:
    """Any numeric nested list / array -> float64 ndarray; anything else is an error naming the field."""
    try:
        a = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as e:
        raise DataValidationError(where, name, "a numeric array", f"{type(e).__name__}: {e}") from None
    return np.ascontiguousarray(a)


def _frames(where, name, value, tail, T=None) -> np.ndarray:
    """A per-frame field: float64, shape (T, *tail), finite; T as the keypoints' when given."""
    a = _as_float_array(where, name, value)
    _check_array(where, name, a, tail)
    if T is not None and a.shape[0] != T:
        raise DataValidationError(where, name, f"T = {T} frames (as keypoints_world)", f"{a.shape[0]} frames")
    return a


def _rotation(fields, where, prefix, T, required) -> np.ndarray | None:
    """R (T, 3, 3) from ``{prefix}_rot`` or ``{prefix}_quat`` [w, x, y, z]; None when neither is given."""
    rot_key, quat_key = f"{prefix}_rot", f"{prefix}_quat"
    if rot_key in fields and quat_key in fields:
        raise DataValidationError(where, f"{rot_key}/{quat_key}", f"one of {rot_key} and {quat_key}", "both")
    if rot_key in fields:
        R = _frames(where, rot_key, fields[rot_key], (3, 3), T)
        _check_rotations(where, rot_key, R)
        return R
    if quat_key in fields:
        q = _frames(where, quat_key, fields[quat_key], (4,), T)
        norm = np.linalg.norm(q, axis=-1)
        if np.any(norm < MIN_QUAT_NORM):
            t = int(np.argmax(norm < MIN_QUAT_NORM))
            raise DataValidationError(where, quat_key, f"quaternions [w, x, y, z] of nonzero norm (>= {MIN_QUAT_NORM})",
                                      f"norm {norm[t]:.3g} at frame {t}")
        return kernels.quat_to_matrix(q / norm[:, None])
    if required:
        raise DataValidationError(where, f"{rot_key}/{quat_key}", f"{rot_key} (T, 3, 3) or {quat_key} (T, 4)",
                                  "neither")
    return None


def _frame_rate(fields, where, fps) -> float:
    """The frame rate [Hz]: ``fps`` (from --fps) if given, else the file's scalar ``fps``; finite and > 0."""
    if fps is None:
        if "fps" not in fields:
            raise DataValidationError(where, "fps", "a frame rate in the file or --fps", "neither")
        a = _as_float_array(where, "fps", fields["fps"])
        if a.size != 1:
            raise DataValidationError(where, "fps", "a scalar [Hz]", f"shape {a.shape}")
        fps, src = float(a.reshape(())), "fps"
    else:
        fps, src = float(fps), "fps (--fps)"
    if not (np.isfinite(fps) and fps > 0):
        raise DataValidationError(where, src, "a finite frame rate > 0 [Hz]", repr(fps))
    return fps


def _validate_fields(fields: dict, where: str, K: int, fps: float | None) -> KeypointRecording:
    """{field: array-like} -> a validated KeypointRecording with K keypoints per frame."""
    for key in ("keypoints_world", "object_pos"):
        if key not in fields:
            raise DataValidationError(where, key, "the field to be present", f"fields {sorted(fields)}")
    kp = _frames(where, "keypoints_world", fields["keypoints_world"], (K, 3))
    T = kp.shape[0]
    if T < 2:
        raise DataValidationError(where, "keypoints_world", "T >= 2 frames", f"T = {T}")
    p_obj_world = _frames(where, "object_pos", fields["object_pos"], (3,), T)
    R_object_to_world = _rotation(fields, where, "object", T, required=True)
    wrist_given = [k for k in ("wrist_pos", "wrist_rot", "wrist_quat") if k in fields]
    p_wrist_world = R_wrist_to_world = None
    if wrist_given:
        if "wrist_pos" not in fields:
            raise DataValidationError(where, "wrist_pos", f"wrist_pos (T, 3) with {wrist_given[0]}", "none")
        p_wrist_world = _frames(where, "wrist_pos", fields["wrist_pos"], (3,), T)
        R_wrist_to_world = _rotation(fields, where, "wrist", T, required=False)
        if R_wrist_to_world is None:
            raise DataValidationError(where, "wrist_rot/wrist_quat", "wrist_rot (T, 3, 3) or wrist_quat (T, 4) "
                                      "with wrist_pos", "neither")
    return KeypointRecording(kp, p_obj_world, R_object_to_world, _frame_rate(fields, where, fps),
                             p_wrist_world, R_wrist_to_world, where)
