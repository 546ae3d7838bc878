"""Validated storage: one .npz per trajectory, and npz shards for datasets. Every write is atomic.

Trajectory file (``save_trajectory``), keys, shapes, dtypes and units:

============== ============ ======= ==================================================
key            shape        dtype   meaning
============== ============ ======= ==================================================
format_version ()           int64   1
keypoint_layout ()          str     "dsr25" (5 fingers x 5 points, base to tip)
wrist_pos      (T, 3)       float64 wrist position in the world [m]
wrist_rot      (T, 3, 3)    float64 R_wrist_to_world
object_pos     (T, 3)       float64 object position in the world [m]
object_rot     (T, 3, 3)    float64 R_object_to_world
keypoints      (T, 25, 3)   float64 hand keypoints in the wrist frame [m]
fps            ()           float64 frame rate [Hz]
task_text      ()           str     task instruction
object_name    ()           str     object name
symmetry_axis  (3,) or (0,) float64 unit symmetry axis in the object frame, or empty
source         ()           str     where it came from ("scripted-demonstrator", "import:...")
synthetic      ()           bool    True for generated (not recorded) data
extra_json     ()           str     JSON object with anything else
============== ============ ======= ==================================================

Shard file (``save_shard``): the same per-frame arrays stacked over N trajectories of equal length,
(N, T, ...), plus ``fps`` (N,), ``meta_json`` (a JSON list of N per-trajectory metadata objects) and
``dataset_json`` (the dataset's metadata: task, augmentation parameters, seed, ...).

Loading validates everything (shapes, dtypes, finite values, orthonormal rotations within ``ROT_TOL``,
T >= 2, the keypoint layout) and raises ``DataValidationError`` naming the file, the field and what was expected.
"""
from __future__ import annotations

import json
import os
import zipfile
from pathlib import Path

import numpy as np

from dsr.data.schema import KEYPOINT_LAYOUT, NUM_KEYPOINTS, Trajectory, TrajectoryMeta
from dsr.io_utils import atomic_save_npz

__all__ = ["FORMAT_VERSION", "ROT_TOL", "DataValidationError", "validate_trajectory", "save_trajectory",
           "load_trajectory", "save_shard", "load_shard", "trajectory_to_arrays"]

FORMAT_VERSION = 1
#: max |R^T R - I| entry, and |det R - 1|, accepted for a stored rotation.
ROT_TOL = 1e-6

_FRAME_FIELDS = {  # name -> per-frame shape
    "wrist_pos": (3,),
    "wrist_rot": (3, 3),
    "object_pos": (3,),
    "object_rot": (3, 3),
    "keypoints": (NUM_KEYPOINTS, 3),
}
_REQUIRED = ("format_version", "keypoint_layout", *_FRAME_FIELDS, "fps", "task_text", "object_name",
             "symmetry_axis", "source", "synthetic", "extra_json")


class DataValidationError(ValueError):
    """A trajectory or file that breaks the schema. The message names the file, the field and the expectation."""

    def __init__(self, where: str, field: str, expected: str, got: str):
        super().__init__(f"{where}: {field}: expected {expected}, got {got}")
        self.where, self.field = where, field


def _shape(tail, lead="T"):
    lead = lead if isinstance(lead, tuple) else (lead,)
    return "(" + ", ".join([*lead, *map(str, tail)]) + ")"


def _check_array(where, name, a, tail, lead_dims: int = 1, lead_names=("T",)):
    if not isinstance(a, np.ndarray):
        raise DataValidationError(where, name, "a numpy array", type(a).__name__)
    if a.dtype != np.float64:
        raise DataValidationError(where, name, "dtype float64", f"dtype {a.dtype}")
    if a.ndim != lead_dims + len(tail) or a.shape[lead_dims:] != tuple(tail):
        raise DataValidationError(where, name, f"shape {_shape(tail, tuple(lead_names))}", f"shape {a.shape}")
    if not np.all(np.isfinite(a)):
        idx = np.argwhere(~np.isfinite(a))[0]
        raise DataValidationError(where, name, "finite values", f"{a[tuple(idx)]} at index {tuple(int(i) for i in idx)}")


def _check_rotations(where, name, R):
    err = np.abs(np.swapaxes(R, -1, -2) @ R - np.eye(3)).max(axis=(-2, -1))
    det = np.linalg.det(R)
    bad = (err > ROT_TOL) | (np.abs(det - 1.0) > ROT_TOL)
    if np.any(bad):
        i = tuple(int(j) for j in np.argwhere(bad)[0])
        raise DataValidationError(where, name, f"orthonormal rotations with det +1 (tol {ROT_TOL})",
                                  f"|R^T R - I| = {err[i]:.3g}, det = {det[i]:.6g} at frame {i}")


def validate_trajectory(traj: Trajectory, where: str = "<trajectory>") -> Trajectory:
    """Check a Trajectory against the schema; returns it. Raises DataValidationError."""
    if not isinstance(traj, Trajectory):
        raise DataValidationError(where, "trajectory", "a dsr.data.schema.Trajectory", type(traj).__name__)
    T = None
    for name, tail in _FRAME_FIELDS.items():
        a = getattr(traj, name)
        _check_array(where, name, a, tail)
        if T is None:
            T = a.shape[0]
            if T < 2:
                raise DataValidationError(where, name, "T >= 2 frames", f"T = {T}")
        elif a.shape[0] != T:
            raise DataValidationError(where, name, f"T = {T} frames (as wrist_pos)", f"{a.shape[0]}")
    _check_rotations(where, "wrist_rot", traj.wrist_rot)
    _check_rotations(where, "object_rot", traj.object_rot)
    m = traj.meta
    if not isinstance(m, TrajectoryMeta):
        raise DataValidationError(where, "meta", "a TrajectoryMeta", type(m).__name__)
    if not (isinstance(m.fps, (float, int, np.floating, np.integer)) and np.isfinite(m.fps) and m.fps > 0):
        raise DataValidationError(where, "fps", "a finite frame rate > 0 [Hz]", repr(m.fps))
    for name in ("task_text", "object_name", "source"):
        if not isinstance(getattr(m, name), str):
            raise DataValidationError(where, name, "a string", type(getattr(m, name)).__name__)
    if m.symmetry_axis is not None:
        ax = np.asarray(m.symmetry_axis)
        if ax.shape != (3,) or ax.dtype.kind != "f" or not np.all(np.isfinite(ax)) \
                or abs(np.linalg.norm(ax) - 1.0) > ROT_TOL:
            raise DataValidationError(where, "symmetry_axis", "None or a finite unit (3,) vector", repr(ax))
    return traj


def trajectory_to_arrays(traj: Trajectory) -> dict:
    m = traj.meta
    return {
        "format_version": np.int64(FORMAT_VERSION),
        "keypoint_layout": np.str_(KEYPOINT_LAYOUT),
        **{name: np.ascontiguousarray(getattr(traj, name)) for name in _FRAME_FIELDS},
        "fps": np.float64(m.fps),
        "task_text": np.str_(m.task_text),
        "object_name": np.str_(m.object_name),
        "symmetry_axis": np.zeros(0) if m.symmetry_axis is None else np.asarray(m.symmetry_axis, np.float64),
        "source": np.str_(m.source),
        "synthetic": np.bool_(m.synthetic),
        "extra_json": np.str_(json.dumps(m.extra, default=_json_default)),
    }


def _json_default(o):
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, np.generic):
        return o.item()
    raise TypeError(f"not JSON serializable: {type(o).__name__}")


def save_trajectory(path: str | os.PathLike, traj: Trajectory, compressed: bool = True) -> Path:
    """Validate ``traj`` and write it atomically to ``path`` (.npz). Nothing is written if it is invalid."""
    validate_trajectory(traj, str(path))
    return atomic_save_npz(path, compressed=compressed, **trajectory_to_arrays(traj))


def _open_npz(path):
    where = str(path)
    try:
        z = np.load(path, allow_pickle=False)
    except FileNotFoundError:
        raise DataValidationError(where, "file", "an existing .npz file", "no such file") from None
    except (zipfile.BadZipFile, EOFError, OSError, ValueError) as e:
        raise DataValidationError(where, "file", "a readable .npz archive", f"{type(e).__name__}: {e}") from None
    if not isinstance(z, np.lib.npyio.NpzFile):
        raise DataValidationError(where, "file", "a .npz archive", "a single .npy array")
    return z


def _read(z, where, key):
    if key not in z.files:
        raise DataValidationError(where, key, "the key to be present", f"keys {sorted(z.files)}")
    try:
        return z[key]
    except (zipfile.BadZipFile, EOFError, OSError, ValueError) as e:
        raise DataValidationError(where, key, "a readable array", f"{type(e).__name__}: {e}") from None


def _scalar(where, key, a, kind, desc):
    if a.ndim != 0 or a.dtype.kind not in kind:
        raise DataValidationError(where, key, desc, f"dtype {a.dtype}, shape {a.shape}")
    return a.item()


def _parse_json(where, key, text, want):
    try:
        obj = json.loads(text)
    except json.JSONDecodeError as e:
        raise DataValidationError(where, key, "valid JSON", str(e)) from None
    if not isinstance(obj, want):
        raise DataValidationError(where, key, f"a JSON {want.__name__}", type(obj).__name__)
    return obj


def _read_common_header(z, where):
    version = _scalar(where, "format_version", _read(z, where, "format_version"), "iu", "an integer scalar")
    if version != FORMAT_VERSION:
        raise DataValidationError(where, "format_version", str(FORMAT_VERSION), str(version))
    layout = _scalar(where, "keypoint_layout", _read(z, where, "keypoint_layout"), "U", "a string scalar")
    if layout != KEYPOINT_LAYOUT:
        raise DataValidationError(where, "keypoint_layout", f"'{KEYPOINT_LAYOUT}'", repr(layout))


def _meta_from_arrays(where, get) -> TrajectoryMeta:
    fps = _scalar(where, "fps", get("fps"), "f", "a float64 scalar [Hz]")
    axis = get("symmetry_axis")
    if axis.dtype != np.float64 or axis.shape not in ((0,), (3,)):
        raise DataValidationError(where, "symmetry_axis", "float64 of shape (3,) or (0,)", f"{axis.dtype} {axis.shape}")
    return TrajectoryMeta(
        task_text=_scalar(where, "task_text", get("task_text"), "U", "a string scalar"),
        object_name=_scalar(where, "object_name", get("object_name"), "U", "a string scalar"),
        fps=float(fps),
        symmetry_axis=None if axis.shape == (0,) else axis.copy(),
        source=_scalar(where, "source", get("source"), "U", "a string scalar"),
        synthetic=bool(_scalar(where, "synthetic", get("synthetic"), "b", "a bool scalar")),
        extra=_parse_json(where, "extra_json", _scalar(where, "extra_json", get("extra_json"), "U", "a string scalar"), dict),
    )


def load_trajectory(path: str | os.PathLike) -> Trajectory:
    """Read and validate one trajectory file. Raises DataValidationError naming the file and the field."""
    where = str(path)
    with _open_npz(path) as z:
        for key in _REQUIRED:
            if key not in z.files:
                raise DataValidationError(where, key, "the key to be present", f"keys {sorted(z.files)}")
        _read_common_header(z, where)
        arrays = {name: _read(z, where, name) for name in _FRAME_FIELDS}
        meta = _meta_from_arrays(where, lambda k: _read(z, where, k))
    return validate_trajectory(Trajectory(**arrays, meta=meta), where)


def save_shard(path: str | os.PathLike, trajs: list[Trajectory], dataset_meta: dict, compressed: bool = False) -> Path:
    """Validate and write N trajectories of equal length T as one shard (arrays (N, T, ...)), atomically."""
    where = str(path)
    if not trajs:
        raise DataValidationError(where, "trajectories", "at least one trajectory", "none")
    T = trajs[0].num_frames
    for i, tr in enumerate(trajs):
        validate_trajectory(tr, f"{where}[{i}]")
        if tr.num_frames != T:
            raise DataValidationError(f"{where}[{i}]", "wrist_pos", f"T = {T} frames (as trajectory 0)", str(tr.num_frames))
    per = [trajectory_to_arrays(tr) for tr in trajs]
    metas = [{k: p[k].tolist() for k in ("task_text", "object_name", "symmetry_axis", "source", "synthetic")}
             | {"extra": json.loads(str(p["extra_json"]))} for p in per]
    arrays = {name: np.stack([getattr(tr, name) for tr in trajs]) for name in _FRAME_FIELDS}
    return atomic_save_npz(
        path, compressed=compressed, format_version=np.int64(FORMAT_VERSION), keypoint_layout=np.str_(KEYPOINT_LAYOUT),
        fps=np.array([tr.meta.fps for tr in trajs], np.float64), meta_json=np.str_(json.dumps(metas)),
        dataset_json=np.str_(json.dumps(dataset_meta, default=_json_default)), **arrays)


def load_shard(path: str | os.PathLike) -> tuple[list[Trajectory], dict]:
    """Read and validate a shard -> (trajectories, dataset metadata)."""
    where = str(path)
    with _open_npz(path) as z:
        _read_common_header(z, where)
        arrays = {name: _read(z, where, name) for name in _FRAME_FIELDS}
        fps = _read(z, where, "fps")
        metas = _parse_json(where, "meta_json", _scalar(where, "meta_json", _read(z, where, "meta_json"), "U", "a string scalar"), list)
        dataset = _parse_json(where, "dataset_json", _scalar(where, "dataset_json", _read(z, where, "dataset_json"), "U", "a string scalar"), dict)
    for name, tail in _FRAME_FIELDS.items():
        _check_array(where, name, arrays[name], tail, lead_dims=2, lead_names=("N", "T"))
    N = arrays["wrist_pos"].shape[0]
    _check_array(where, "fps", fps, (), lead_dims=1, lead_names=("N",))
    if fps.shape != (N,) or len(metas) != N:
        raise DataValidationError(where, "fps/meta_json", f"N = {N} entries", f"{fps.shape[0]} and {len(metas)}")
    trajs = []
    for i, m in enumerate(metas):
        try:
            meta = TrajectoryMeta(task_text=m["task_text"], object_name=m["object_name"], fps=float(fps[i]),
                                  symmetry_axis=np.asarray(m["symmetry_axis"], np.float64) if m["symmetry_axis"] else None,
                                  source=m["source"], synthetic=bool(m["synthetic"]), extra=dict(m["extra"]))
        except (KeyError, TypeError) as e:
            raise DataValidationError(f"{where}[{i}]", "meta_json", "task_text, object_name, symmetry_axis, source, "
                                      "synthetic, extra", f"{type(e).__name__}: {e}") from None
        trajs.append(validate_trajectory(Trajectory(**{k: v[i] for k, v in arrays.items()}, meta=meta), f"{where}[{i}]"))
    return trajs, dataset
