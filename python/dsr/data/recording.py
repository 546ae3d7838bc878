"""Convert a glove + ArUco + FoundationPose recording into :class:`dsr.data.schema.Trajectory` segments.

Frame chain (docs/calibration.md): S glove skeleton, W wrist cube, C_k camera k, world (table markers),
O object, and the trajectory's wrist frame ``wrist``:

    T_wrist_to_world(t) = T_C_to_world[c_w] @ T_W_to_C(t) @ T_S_to_W @ T_wrist_to_S
    keypoints_wrist(t)  = T_S_to_wrist @ keypoints_S(t)            (T_S_to_wrist = T_wrist_to_S^-1)
    T_O_to_world(t)     = T_C_to_world[k] @ T_O_to_C[k](t)          (camera k chosen or fused per frame)

``T_wrist_to_S`` is a fixed user-given alignment of the glove skeleton frame to the wrist frame of
docs/conventions.md (identity by default, i.e. the wrist frame is S carried by the cube).

All frames lie on one uniform time grid at ``fps``; a dropped frame is a NaN entry (or, for objects, a
confidence below ``min_confidence``). Gaps of at most ``max_gap_frames`` are interpolated after the chain is
applied (world positions and keypoints linearly, rotations with :func:`dsr.kernels.quat_slerp`); longer gaps,
and gaps at either end, split the recording into segments; segments shorter than ``min_segment_frames`` are
dropped. Everything done is listed in the returned report.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from dsr.data.calibration import check_array, check_transforms, invert_transform, make_transform
from dsr.data.schema import NUM_KEYPOINTS, Trajectory, TrajectoryMeta
from dsr.kernels import geodesic_angle, matrix_to_quat, quat_slerp, quat_to_matrix

__all__ = ["Recording", "ConversionOptions", "load_recording", "save_recording", "convert_recording", "fuse_object_poses"]

CAMERA_MODES = ("best", "fuse")


@dataclass
class Recording:
    """A raw recording of T frames seen by K cameras (all lengths in metres).

    Attributes:
        fps: frame rate [Hz] of the uniform time grid.
        keypoints_S: (T, 25, 3) glove skeleton keypoints in S; a NaN frame is a dropped glove frame.
        T_W_to_C: (T, 4, 4) wrist-cube pose in camera ``wrist_camera``; NaN where the cube was not detected.
        wrist_camera: index of the camera that tracks the wrist cube.
        T_C_to_world: (K, 4, 4) camera-to-world extrinsics from the table markers (fixed cameras).
        T_O_to_C: (K, T, 4, 4) object pose in each camera frame (FoundationPose); NaN where not detected.
        object_confidence: (K, T) detection confidence in [0, 1] (1 where not logged).
        object_name, task_text: metadata copied to the trajectories.
    """

    fps: float
    keypoints_S: np.ndarray
    T_W_to_C: np.ndarray
    wrist_camera: int
    T_C_to_world: np.ndarray
    T_O_to_C: np.ndarray
    object_confidence: np.ndarray
    object_name: str = "object"
    task_text: str = ""

    @property
    def num_frames(self) -> int:
        return int(self.keypoints_S.shape[0])

    @property
    def num_cameras(self) -> int:
        return int(self.T_C_to_world.shape[0])

    def validate(self, source: str | None = None) -> "Recording":
        """Check keys, shapes and rigidity; returns self with float64 arrays. Errors name source and field."""
        where = f"{source}: " if source else ""
        if not (np.isfinite(self.fps) and self.fps > 0):
            raise ValueError(f"{where}field 'fps': expected a positive number, got {self.fps}")
        self.keypoints_S = check_array(self.keypoints_S, "keypoints_S", (None, NUM_KEYPOINTS, 3), source, allow_nan=True)
        t = self.keypoints_S.shape[0]
        self.T_C_to_world = check_array(self.T_C_to_world, "T_C_to_world", (None, 4, 4), source)
        k = self.T_C_to_world.shape[0]
        if k < 1:
            raise ValueError(f"{where}field 'T_C_to_world': expected at least one camera, shape (K, 4, 4)")
        self.T_W_to_C = check_array(self.T_W_to_C, "T_W_to_C", (t, 4, 4), source, allow_nan=True)
        self.T_O_to_C = check_array(self.T_O_to_C, "T_O_to_C", (k, t, 4, 4), source, allow_nan=True)
        self.object_confidence = check_array(self.object_confidence, "object_confidence", (k, t), source, allow_nan=True)
        if not (0 <= int(self.wrist_camera) < k) or int(self.wrist_camera) != self.wrist_camera:
            raise ValueError(f"{where}field 'wrist_camera': expected an integer camera index in [0, {k}), got {self.wrist_camera}")
        self.wrist_camera = int(self.wrist_camera)
        for name, T in (("T_C_to_world", self.T_C_to_world), ("T_W_to_C", self.T_W_to_C), ("T_O_to_C", self.T_O_to_C)):
            check_transforms(T, name, source)
        return self


_REQUIRED = ("fps", "keypoints_S", "T_W_to_C", "wrist_camera", "T_C_to_world", "T_O_to_C")


def load_recording(path: str | Path) -> Recording:
    """Read a recording ``.npz`` (keys of :class:`Recording`; ``object_confidence``, ``object_name`` and
    ``task_text`` optional) and validate it.

    Raises:
        ValueError: a missing field, a wrong shape or a non-rigid pose, naming the file, field and expected shape.
    """
    src = str(path)
    with np.load(path, allow_pickle=False) as data:
        missing = [key for key in _REQUIRED if key not in data.files]
        if missing:
            raise ValueError(f"{src}: field '{missing[0]}' is missing (found {sorted(data.files)})")
        fields = {key: data[key] for key in data.files}
    T_O_to_C = np.asarray(fields["T_O_to_C"])
    conf = fields.get("object_confidence")
    if conf is None:
        conf = np.ones(T_O_to_C.shape[:2]) if T_O_to_C.ndim == 4 else np.ones((0, 0))
    for key in ("fps", "wrist_camera"):
        if np.asarray(fields[key]).size != 1:
            raise ValueError(f"{src}: field '{key}': expected a scalar, got shape {np.asarray(fields[key]).shape}")
    return Recording(
        fps=float(fields["fps"]),
        keypoints_S=fields["keypoints_S"],
        T_W_to_C=fields["T_W_to_C"],
        wrist_camera=int(fields["wrist_camera"]),
        T_C_to_world=fields["T_C_to_world"],
        T_O_to_C=T_O_to_C,
        object_confidence=conf,
        object_name=str(fields.get("object_name", "object")),
        task_text=str(fields.get("task_text", "")),
    ).validate(src)


def save_recording(path: str | Path, rec: Recording) -> Path:
    """Write a recording in the ``.npz`` form read by :func:`load_recording` (atomically)."""
    from dsr.io_utils import atomic_save_npz

    return atomic_save_npz(
        path, fps=np.float64(rec.fps), keypoints_S=rec.keypoints_S, T_W_to_C=rec.T_W_to_C,
        wrist_camera=np.int64(rec.wrist_camera), T_C_to_world=rec.T_C_to_world, T_O_to_C=rec.T_O_to_C,
        object_confidence=rec.object_confidence, object_name=np.str_(rec.object_name), task_text=np.str_(rec.task_text),
    )


@dataclass
class ConversionOptions:
    """Args:
        camera_mode: "best" takes, per frame, the camera with the highest confidence; "fuse" averages all valid
            cameras weighted by confidence (positions: weighted mean; rotations: weighted quaternion average, the
            principal eigenvector of sum_k w_k q_k q_k^T).
        min_confidence: object detections below this confidence count as missing.
        max_gap_frames: gaps of at most this many consecutive missing frames are interpolated; longer ones split.
        min_segment_frames: shorter segments are dropped (and reported).
        T_wrist_to_S: (4, 4) fixed alignment of the trajectory wrist frame to S; None for identity.
    """

    camera_mode: str = "best"
    min_confidence: float = 0.0
    max_gap_frames: int = 5
    min_segment_frames: int = 2
    T_wrist_to_S: np.ndarray | None = None


def _quat_average(quats: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """Weighted average of unit quaternions (M, 4) by the principal eigenvector of sum w q q^T (sign-invariant)."""
    A = np.einsum("m,mi,mj->ij", weights, quats, quats)
    _, vecs = np.linalg.eigh(A)
    q = vecs[:, -1]
    return q if q[0] >= 0 else -q


def fuse_object_poses(
    T_O_to_world_k: np.ndarray, confidence: np.ndarray, mode: str
) -> tuple[np.ndarray, np.ndarray, dict]:
    """Per frame, choose or fuse the object pose over K cameras.

    Args:
        T_O_to_world_k: (K, T, 4, 4) per-camera object poses in the world (NaN = missing).
        confidence: (K, T) confidences; entries <= 0 or NaN, or with a NaN pose, are ignored.
        mode: "best" or "fuse".
    Returns:
        T_O_to_world (T, 4, 4) with NaN where no camera saw the object, source (T,) camera index used
        (-1 none, -2 fused from several), and statistics of the disagreement between cameras.
    """
    if mode not in CAMERA_MODES:
        raise ValueError(f"camera_mode: expected one of {CAMERA_MODES}, got {mode!r}")
    k, t = confidence.shape
    valid = np.all(np.isfinite(T_O_to_world_k), axis=(2, 3)) & np.isfinite(confidence) & (confidence > 0)
    w = np.where(valid, confidence, 0.0)
    out = np.full((t, 4, 4), np.nan)
    source = np.full(t, -1, dtype=np.int64)
    any_valid = valid.any(axis=0)
    best = np.argmax(np.where(valid, confidence, -np.inf), axis=0)
    frames = np.flatnonzero(any_valid)
    out[frames] = T_O_to_world_k[best[frames], frames]
    source[frames] = best[frames]

    # Disagreement between cameras, reported in both modes: how far each camera is from the best one.
    multi = np.flatnonzero(valid.sum(axis=0) >= 2)
    max_pos, max_ang = 0.0, 0.0
    for cam in range(k):
        f = multi[valid[cam, multi]]
        if f.size:
            ref = out[f]
            max_pos = max(max_pos, float(np.linalg.norm(T_O_to_world_k[cam, f, :3, 3] - ref[:, :3, 3], axis=1).max()))
            max_ang = max(max_ang, float(geodesic_angle(np.ascontiguousarray(T_O_to_world_k[cam, f, :3, :3]),
                                                        np.ascontiguousarray(ref[:, :3, :3])).max()))
    if mode == "fuse" and multi.size:
        quats = np.zeros((k, multi.size, 4))
        for cam in range(k):
            ok = valid[cam, multi]
            if ok.any():
                quats[cam, ok] = matrix_to_quat(np.ascontiguousarray(T_O_to_world_k[cam, multi[ok], :3, :3]))
        w_multi = w[:, multi]
        positions = np.where(valid[:, multi, None], T_O_to_world_k[:, multi][..., :3, 3], 0.0)
        pos = np.einsum("km,kmi->mi", w_multi, positions) / w_multi.sum(axis=0)[:, None]
        q = np.stack([_quat_average(quats[:, m], w_multi[:, m]) for m in range(multi.size)])
        out[multi] = make_transform(quat_to_matrix(q), pos)
        source[multi] = -2
    stats = {
        "frames_multi_camera": int(multi.size),
        "max_camera_disagreement_pos_m": max_pos,
        "max_camera_disagreement_rot_rad": max_ang,
        "frames_per_camera_used": {str(c): int(np.sum(source == c)) for c in range(k)},
        "frames_fused": int(np.sum(source == -2)),
    }
    return out, source, stats


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """[start, stop) runs of True in a 1-D bool mask."""
    padded = np.concatenate([[False], mask, [False]]).astype(np.int8)
    edges = np.flatnonzero(np.diff(padded))
    return list(zip(edges[::2].tolist(), edges[1::2].tolist()))


def _interpolate_pose_gap(T: np.ndarray, a: int, b: int) -> None:
    """Fill frames a+1..b-1 of T (T, 4, 4) in place from frames a and b: linear position, slerp rotation."""
    n = b - a - 1
    s = (np.arange(1, n + 1) / (b - a)).astype(np.float64)
    q = matrix_to_quat(np.ascontiguousarray(T[[a, b], :3, :3]))
    q_interp = quat_slerp(np.repeat(q[:1], n, axis=0), np.repeat(q[1:], n, axis=0), s)
    pos = (1 - s)[:, None] * T[a, :3, 3] + s[:, None] * T[b, :3, 3]
    T[a + 1 : b] = make_transform(quat_to_matrix(q_interp), pos)


def convert_recording(rec: Recording, T_S_to_W: np.ndarray, options: ConversionOptions | None = None,
                      source_name: str = "recording") -> tuple[list[Trajectory], dict]:
    """Apply the frame chain, choose/fuse cameras, fill short gaps, split at long ones.

    Args:
        rec: the recording (validated here).
        T_S_to_W: (4, 4) the glove calibration (see :mod:`dsr.data.calibration`).
        options: see :class:`ConversionOptions`.
        source_name: stored in each trajectory's ``meta.source``.
    Returns:
        segments (list of Trajectory, wrist frame = S aligned by ``T_wrist_to_S``) and a report dict: per
        stream the missing frames, the interpolated gaps and the splitting gaps (as [start, stop) frame ranges),
        the segments' frame ranges, the dropped short segments and the camera choice/fusion statistics.
    """
    opt = options or ConversionOptions()
    rec.validate()
    T_S_to_W = check_array(T_S_to_W, "T_S_to_W", (4, 4))
    check_transforms(T_S_to_W, "T_S_to_W")
    T_wrist_to_S = np.eye(4) if opt.T_wrist_to_S is None else check_array(opt.T_wrist_to_S, "T_wrist_to_S", (4, 4))
    check_transforms(T_wrist_to_S, "T_wrist_to_S")
    if opt.max_gap_frames < 0 or opt.min_segment_frames < 1:
        raise ValueError(f"max_gap_frames must be >= 0 and min_segment_frames >= 1, got {opt.max_gap_frames}, {opt.min_segment_frames}")
    n = rec.num_frames

    # Wrist: T_wrist_to_world = T_C_to_world[c_w] T_W_to_C T_S_to_W T_wrist_to_S (NaN propagates per frame).
    T_wrist_to_world = rec.T_C_to_world[rec.wrist_camera] @ rec.T_W_to_C @ (T_S_to_W @ T_wrist_to_S)
    # Keypoints: p_wrist = T_S_to_wrist p_S; the cube is not involved, the glove measures them in S directly.
    T_S_to_wrist = invert_transform(T_wrist_to_S)
    keypoints = rec.keypoints_S @ T_S_to_wrist[:3, :3].T + T_S_to_wrist[:3, 3]
    # Object: per camera T_O_to_world = T_C_to_world[k] T_O_to_C[k], then choose or fuse.
    conf = np.where(rec.object_confidence >= opt.min_confidence, rec.object_confidence, np.nan)
    T_O_to_world_k = np.einsum("kij,ktjl->ktil", rec.T_C_to_world, rec.T_O_to_C)
    T_O_to_world, camera_used, camera_stats = fuse_object_poses(T_O_to_world_k, conf, opt.camera_mode)

    streams = {
        "glove_keypoints": np.all(np.isfinite(keypoints), axis=(1, 2)),
        "wrist_cube": np.all(np.isfinite(T_wrist_to_world), axis=(1, 2)),
        "object": np.all(np.isfinite(T_O_to_world), axis=(1, 2)),
    }
    report: dict = {"num_frames": n, "fps": rec.fps, "camera_mode": opt.camera_mode, "max_gap_frames": opt.max_gap_frames,
                    "camera": camera_stats, "streams": {}}
    usable = np.ones(n, dtype=bool)
    for name, ok in streams.items():
        filled, split = [], []
        for start, stop in _runs(~ok):
            inner = start > 0 and stop < n
            if inner and stop - start <= opt.max_gap_frames:
                filled.append([start, stop])
            else:
                split.append([start, stop])
                usable[start:stop] = False
        for start, stop in filled:
            if name == "glove_keypoints":
                s = (np.arange(start, stop) - (start - 1)) / (stop - start + 1)
                keypoints[start:stop] = (1 - s)[:, None, None] * keypoints[start - 1] + s[:, None, None] * keypoints[stop]
            else:
                _interpolate_pose_gap(T_wrist_to_world if name == "wrist_cube" else T_O_to_world, start - 1, stop)
        report["streams"][name] = {"missing_frames": int(np.sum(~ok)), "interpolated_gaps": filled, "split_gaps": split}

    segments, dropped = [], []
    for start, stop in _runs(usable):
        if stop - start < opt.min_segment_frames:
            dropped.append([start, stop])
            continue
        sl = slice(start, stop)
        meta = TrajectoryMeta(
            task_text=rec.task_text, object_name=rec.object_name, fps=rec.fps, source=source_name,
            extra={"frame_range": [start, stop], "wrist_frame": "glove skeleton S aligned by T_wrist_to_S",
                   "T_wrist_to_S": T_wrist_to_S.tolist(), "T_S_to_W": T_S_to_W.tolist()},
        )
        segments.append(Trajectory(
            wrist_pos=T_wrist_to_world[sl, :3, 3].copy(), wrist_rot=T_wrist_to_world[sl, :3, :3].copy(),
            object_pos=T_O_to_world[sl, :3, 3].copy(), object_rot=T_O_to_world[sl, :3, :3].copy(),
            keypoints=keypoints[sl].copy(), meta=meta,
        ))
    report["segments"] = [t.meta.extra["frame_range"] for t in segments]
    report["dropped_short_segments"] = dropped
    report["frames_kept"] = int(sum(t.num_frames for t in segments))
    return segments, report
