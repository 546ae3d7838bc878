"""Importers for real recordings: world-frame hand keypoints with a wrist pose and an object pose per frame.

21-point MANO/MediaPipe order: 0 wrist; thumb 1-4 (CMC, MCP, IP, tip); index 5-8 (MCP, PIP, DIP, tip);
middle 9-12; ring 13-16; little 17-20.

Mapping onto our 25-point layout (5 fingers x 5 points, base to tip; see dsr.data.hand):
points 1-4 of finger f are the four 21-point joints of that finger (thumb CMC, MCP, IP, tip; fingers MCP, PIP,
DIP, tip). Point 0 of each finger (the carpal base) has no 21-point counterpart: it is filled with the canonical
hand's carpal base, which is rigid in the wrist frame, scaled by the recorded hand size (wrist to middle MCP).
Lost: the true carpal bases (metacarpal arch), and the 21-point wrist keypoint itself (replaced by the given
wrist pose, whose origin should be that keypoint).

The 21-point order is MediaPipe Hands' landmark order (WRIST, THUMB_CMC .. THUMB_TIP, INDEX_FINGER_MCP ..
INDEX_FINGER_TIP, MIDDLE_*, RING_*, PINKY_*), which is also the order that MANO's 16 joints plus its 5
fingertip vertices are usually reordered into. MANO's own joint output order (wrist, index, middle, little, ring,
thumb) differs and must be reordered into this one first. ``MANO21_TO_DSR25`` maps this order (tested).

Whole recordings (``import_recording``, behind ``dsr data import``; the file formats: dsr.data.recording_formats):

- **Wrist frame from the keypoints** (``wrist_frame_from_keypoints``, when the file gives no wrist pose):
  origin at the wrist keypoint (0); +z = unit(middle MCP (9) - wrist); +y = the component of
  (index MCP (5) - little MCP (17)) orthogonal to z, normalized; +x = y x z, the palm normal. This is the wrist
  frame of docs/conventions.md: on the canonical hand (``DEFAULT_HAND``) the middle MCP lies on +z, and the index
  and little MCPs differ only in y and z, so the frame recovers a known pose of that hand exactly (whatever the
  finger closure: the MCPs are rigid in it).
- **Left hands are mirrored** onto right hands across the world x-z plane: M = diag(1, -1, 1) (y -> -y) applied
  to the world keypoints, the object pose (p' = M p, R' = M R M) and a given wrist pose (p' = M p,
  R' = M R M), so the result is a right hand doing the mirrored task. A left-hand wrist pose given in the file
  must be the mirror image of the convention: +z toward the middle MCP, the palm facing +x, +y toward the little
  finger (a right-handed frame for a left hand), so that M R M is the right-hand wrist frame of the mirror image.
- **Scale**: the wrist-frame keypoints are multiplied by a factor s about the wrist origin (the wrist and object
  poses are kept). ``"auto"``: s = ROBOT_HAND_SIZE_M / the recording's hand size, both measured as the
  wrist-to-middle-MCP distance (the recording's: its median over frames), where ROBOT_HAND_SIZE_M is that of
  ``DEFAULT_HAND``, 0.095 m, the hand the demonstrations and retargeting use (the Allegro's middle-finger base
  sits 0.0957 m from its wrist origin). A float gives s directly; 1 keeps the recorded size.
"""
from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np

from dsr.data.hand import DEFAULT_HAND
from dsr.data.io import DataValidationError, validate_trajectory
from dsr.data.poses import resample_trajectory
from dsr.data.recording_formats import KEYPOINT_COUNTS, KeypointRecording
from dsr.data.schema import Trajectory, TrajectoryMeta

__all__ = ["MANO21_TO_DSR25", "WRIST", "INDEX_MCP", "MIDDLE_MCP", "LITTLE_MCP", "MIRROR", "ROBOT_HAND_SIZE_M",
           "import_world_keypoints", "wrist_frame_from_keypoints", "mirror_recording", "hand_size",
           "parse_scale", "import_recording"]

#: For our keypoint 5 f + i (i = 1..4), the 21-point index; -1 where there is none (point 0 of each finger).
MANO21_TO_DSR25 = np.array([[-1, 1 + 4 * f, 2 + 4 * f, 3 + 4 * f, 4 + 4 * f] for f in range(5)]).reshape(-1)


def import_world_keypoints(keypoints_world, wrist_pos, wrist_rot, object_pos, object_rot, fps: float,
                           meta: TrajectoryMeta, target_fps: float | None = None) -> Trajectory:
    """Build a validated Trajectory from world-frame keypoints (T, 21, 3) or (T, 25, 3) [m].

    wrist_pos (T, 3), wrist_rot (T, 3, 3) R_wrist_to_world, object_pos (T, 3), object_rot (T, 3, 3), fps [Hz].
    Keypoints are moved into the wrist frame, h = R^T (x - p). ``target_fps`` resamples (lerp + slerp).
    """
    x = np.asarray(keypoints_world, dtype=np.float64)
    wp = np.asarray(wrist_pos, np.float64)
    wR = np.asarray(wrist_rot, np.float64)
    if x.ndim != 3 or x.shape[1:] not in ((21, 3), (25, 3)):
        raise ValueError(f"keypoints_world: expected shape (T, 21, 3) or (T, 25, 3), got {x.shape}")
    if wp.shape != (x.shape[0], 3) or wR.shape != (x.shape[0], 3, 3):
        raise ValueError(f"wrist_pos/wrist_rot: expected shapes ({x.shape[0]}, 3) and ({x.shape[0]}, 3, 3), "
                         f"got {wp.shape} and {wR.shape}")
    h = np.einsum("tji,tkj->tki", wR, x - wp[:, None, :])  # R^T (x - p)
    if x.shape[1] == 21:
        out = np.empty((x.shape[0], 25, 3))
        have = MANO21_TO_DSR25 >= 0
        out[:, have] = h[:, MANO21_TO_DSR25[have]]
        size = np.linalg.norm(h[:, 9], axis=-1, keepdims=True) / np.linalg.norm(DEFAULT_HAND.root[2])
        out[:, ~have] = size[:, None, :] * DEFAULT_HAND.base[None]
        h = out
    meta.fps = float(fps)
    traj = Trajectory(wp.copy(), wR.copy(), np.array(object_pos, np.float64), np.array(object_rot, np.float64), h, meta)
    validate_trajectory(traj, "import")
    if target_fps is not None and target_fps != fps:
        traj = resample_trajectory(traj, fps=target_fps)
    return traj


#: 21-point indices of the wrist and of the MCPs the wrist frame is built from.
WRIST, INDEX_MCP, MIDDLE_MCP, LITTLE_MCP = 0, 5, 9, 17
#: The reflection that maps a left hand onto a right hand: across the world x-z plane (y -> -y).
MIRROR = np.diag([1.0, -1.0, 1.0])
#: Wrist-to-middle-MCP distance [m] of the hand the keypoints are scaled to (``DEFAULT_HAND``).
ROBOT_HAND_SIZE_M = float(np.linalg.norm(DEFAULT_HAND.root[2]))
#: Below this length [m] the wrist-to-middle-MCP or the index-to-little-MCP direction is undefined.
_MIN_AXIS_M = 1e-6


def wrist_frame_from_keypoints(keypoints_world, where: str = "keypoints_world") -> tuple[np.ndarray, np.ndarray]:
    """The wrist pose of a right hand from its 21 world keypoints (T, 21, 3) [m] (order in the module doc).

    Returns (p_wrist_world (T, 3), R_wrist_to_world (T, 3, 3)): origin at keypoint 0; columns
    z = unit(middle MCP - wrist), y = unit((index MCP - little MCP) minus its z component), x = y x z.
    Raises DataValidationError where a frame's keypoints do not span a plane.
    """
    x = np.asarray(keypoints_world, dtype=np.float64)
    p_wrist_world = x[:, WRIST].copy()
    z = x[:, MIDDLE_MCP] - p_wrist_world
    z_len = np.linalg.norm(z, axis=-1)
    y = x[:, INDEX_MCP] - x[:, LITTLE_MCP]
    z_unit = z / np.maximum(z_len, _MIN_AXIS_M)[:, None]
    y = y - np.sum(y * z_unit, -1, keepdims=True) * z_unit
    y_len = np.linalg.norm(y, axis=-1)
    bad = (z_len < _MIN_AXIS_M) | (y_len < _MIN_AXIS_M)
    if np.any(bad):
        t = int(np.argmax(bad))
        raise DataValidationError(where, "keypoints_world", "a wrist, middle MCP and index/little MCPs that span a "
                                  f"plane (to build the wrist frame)", f"|middle MCP - wrist| = {z_len[t]:.3g} m, "
                                  f"|index - little MCP| off that axis = {y_len[t]:.3g} m at frame {t}")
    y = y / y_len[:, None]
    R_wrist_to_world = np.stack([np.cross(y, z_unit), y, z_unit], axis=-1)  # columns x, y, z
    return p_wrist_world, R_wrist_to_world


def _mirror_rot(R):
    """R' = M R M for (..., 3, 3): the rotation of a frame reflected across the world x-z plane."""
    return MIRROR @ R @ MIRROR


def mirror_recording(rec: KeypointRecording) -> KeypointRecording:
    """Reflect a recording across the world x-z plane (y -> -y): a left hand becomes a right hand.

    Keypoints x' = M x; object p' = M p, R' = M R M; a given wrist pose likewise. Mirroring twice is the identity.
    """
    return replace(rec, keypoints_world=rec.keypoints_world @ MIRROR, object_pos=rec.object_pos @ MIRROR,
                   object_rot=_mirror_rot(rec.object_rot),
                   wrist_pos=None if rec.wrist_pos is None else rec.wrist_pos @ MIRROR,
                   wrist_rot=None if rec.wrist_rot is None else _mirror_rot(rec.wrist_rot))


def hand_size(keypoints: np.ndarray) -> np.ndarray:
    """(T,) wrist-to-middle-MCP distance [m] of wrist-frame keypoints (T, 25, 3) (our middle MCP: point 11)."""
    return np.linalg.norm(keypoints[:, 5 * 2 + 1], axis=-1)


def parse_scale(value) -> str | float:
    """``--scale``: "auto" or a finite factor > 0 (as a number or a string). Raises ValueError."""
    if isinstance(value, str) and value.strip().lower() == "auto":
        return "auto"
    try:
        s = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"--scale: expected 'auto' or a factor > 0, got {value!r}") from None
    if not (np.isfinite(s) and s > 0):
        raise ValueError(f"--scale: expected 'auto' or a finite factor > 0, got {value!r}")
    return s


def import_recording(rec: KeypointRecording, fmt: str, hand: str, meta: TrajectoryMeta, scale="auto",
                     target_fps: float | None = None) -> tuple[Trajectory, dict]:
    """A validated right-hand Trajectory from a recording (see the module doc for each step).

    Steps: mirror a left hand (world y -> -y); the wrist pose as given or ``wrist_frame_from_keypoints``; the
    keypoints into the wrist frame and onto the 25-point layout (``import_world_keypoints``); the scale; the
    resampling to ``target_fps``. Returns (trajectory, info); info (also stored as ``meta.extra["import"]``) holds
    format, hand, mirrored, wrist_frame ("given" or "keypoints"), hand_size_m (recorded, median), scale,
    scale_mode and fps_recorded.
    """
    where = rec.path
    if fmt not in KEYPOINT_COUNTS:
        raise ValueError(f"format: expected one of {sorted(KEYPOINT_COUNTS)}, got {fmt!r}")
    if hand not in ("right", "left"):
        raise ValueError(f"hand: expected 'right' or 'left', got {hand!r}")
    if rec.keypoints_world.shape[1] != KEYPOINT_COUNTS[fmt]:
        raise DataValidationError(where, "keypoints_world", f"K = {KEYPOINT_COUNTS[fmt]} keypoints for {fmt}",
                                  f"K = {rec.keypoints_world.shape[1]}")
    scale = parse_scale(scale)
    if target_fps is not None and not (np.isfinite(target_fps) and target_fps > 0):
        raise ValueError(f"--target-fps: expected a finite frame rate > 0 [Hz], got {target_fps!r}")
    if hand == "left":
        rec = mirror_recording(rec)
    if rec.wrist_pos is not None:
        p_wrist_world, R_wrist_to_world, wrist_frame = rec.wrist_pos, rec.wrist_rot, "given"
    elif fmt == "dsr25":
        raise DataValidationError(where, "wrist_pos", "wrist_pos and wrist_rot (or wrist_quat) for dsr25 (its 25 "
                                  "points have no wrist keypoint to build the wrist frame from)", "none")
    else:
        p_wrist_world, R_wrist_to_world = wrist_frame_from_keypoints(rec.keypoints_world, where)
        wrist_frame = "keypoints"
    traj = import_world_keypoints(rec.keypoints_world, p_wrist_world, R_wrist_to_world, rec.object_pos,
                                  rec.object_rot, rec.fps, meta)
    size = float(np.median(hand_size(traj.keypoints)))
    if scale == "auto":
        if not size > _MIN_AXIS_M:
            raise DataValidationError(where, "keypoints_world", "a hand size (wrist to middle MCP) > 0 for "
                                      "--scale auto", f"{size:.3g} m")
        factor, mode = ROBOT_HAND_SIZE_M / size, "auto"
    else:
        factor, mode = float(scale), "factor"
    traj.keypoints = traj.keypoints * factor
    if target_fps is not None and target_fps != rec.fps:
        traj = resample_trajectory(traj, fps=float(target_fps))
    info = {"file": Path(where).name, "format": fmt, "hand": hand, "mirrored": hand == "left",
            "mirror": "world x-z plane (y -> -y)" if hand == "left" else None, "wrist_frame": wrist_frame,
            "hand_size_m": size, "scale": factor, "scale_mode": mode, "fps_recorded": float(rec.fps)}
    traj.meta = replace(traj.meta, extra={**traj.meta.extra, "import": info})
    return validate_trajectory(traj, where), info
