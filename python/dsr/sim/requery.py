"""Re-querying a reference mid-episode when the object moves before the grasp: the rule that decides it and the
splice that continues the episode on the new reference without a jump. One implementation for the training
environment (dsr.sim.env.DexEnv, ``sim.requery``) and the deployment runtime (dsr.deploy.runtime.PolicyRuntime).

Before the grasp: the reference's object still rests at its first pose for at least ``lead_steps`` more frames
after the current frame t, t + lead_steps <= ``rest_end`` (the last frame at which it lies within
``rest_tol_m`` / ``rest_tol_deg`` of that pose; an anchored prior reference's object drifts about 1 mm until the
hand lifts it). The rule reads the reference only, so the environment and the robot (no tactile sensing) apply
the same one; the lead keeps the fingers' closing out (the hammer's hand touches the handle about 12 frames
before its reference lifts it) and leaves the splice its blend before the old reference's grasp. After that, the
object moves because the hand moves it, and a new reference would chase the hand's own effect. (Contact is not
used: the contact zones also fire on finger-finger contact, at step 7 of the shipped hammer teacher's episodes,
and the reward's latch, the palm within the bounding radius + 10 cm, is set at step 7-11 of a hammer reach.)

The splice: the new reference (sampled for the object's current pose, its own frame 0 at the canonical start)
is read at the same time index t: the episode clock runs on. At frame t the spliced wrist pose and fingertips
equal the old reference's (the ones the hand was tracking); the difference to the new reference is blended out
with a minimum-jerk profile until the new reference's hand arrives (its ``rest_end``), at least ``lead`` frames
after t; a new reference whose hand would arrive sooner is delayed by the difference (its frames read ``shift``
later, the reference ``shift`` frames longer). The wrist reference's extra step from the blend is then at most
1.875 |offset| / lead per frame. From the arrival on, the spliced reference is the new one.
"""
from __future__ import annotations

import numpy as np

__all__ = ["rest_end", "before_grasp", "features_rest_end", "requery_mask", "splice_reference",
           "rigid_transform", "pose_features", "rotation_angle"]

def _min_jerk(s: np.ndarray) -> np.ndarray:
    return s * s * s * (10.0 - 15.0 * s + 6.0 * s * s)


def rotation_angle(R_a: np.ndarray, R_b: np.ndarray) -> np.ndarray:
    """The angle [rad] of R_a^T R_b for rotation matrices (..., 3, 3) -> (...)."""
    tr = np.einsum("...ij,...ij->...", R_a, R_b)
    return np.arccos(np.clip((tr - 1.0) / 2.0, -1.0, 1.0))


def rest_end(cfg, object_pos: np.ndarray, R_object: np.ndarray, length: np.ndarray,
             start: np.ndarray | None = None) -> np.ndarray:
    """The last frame (M,) int64 at which each of M references' object still rests at its pose of frame
    ``start`` (M,) (None: 0; a spliced reference's splice frame), within cfg.rest_tol_m and cfg.rest_tol_deg
    (cfg a dsr.sim.config.RequeryConfig).

    object_pos (M, T, 3) [m, world], R_object (M, T, 3, 3) (object to world), length (M,) the references' own
    lengths (frames past them, and before ``start``, are ignored). A reference whose object never moves rests
    until length - 1."""
    M, T = object_pos.shape[:2]
    start = np.zeros(M, np.int64) if start is None else np.asarray(start, dtype=np.int64)
    rows = np.arange(M)
    moved = (np.linalg.norm(object_pos - object_pos[rows, start][:, None], axis=2) > cfg.rest_tol_m) \
        | (rotation_angle(R_object[rows, start][:, None], R_object) > np.deg2rad(cfg.rest_tol_deg))
    k = np.arange(T)[None]
    moved &= (k < np.asarray(length)[:, None]) & (k >= start[:, None])
    first = np.where(moved.any(axis=1), moved.argmax(axis=1), np.asarray(length))
    return (first - 1).astype(np.int64)


def _decode(features: np.ndarray) -> tuple:
    """(M, T, 93) -> wrist_pos (M, T, 3), R_wrist (M, T, 3, 3), object_pos (M, T, 3), R_object (M, T, 3, 3)."""
    from dsr import kernels
    from dsr.data.features import FEATURE_SLICES as FS

    M, T, _ = features.shape
    rot = lambda key: kernels.rot6d_to_matrix(  # noqa: E731
        np.ascontiguousarray(features[:, :, FS[key]].reshape(M * T, 6))).reshape(M, T, 3, 3)
    return features[:, :, FS["wrist_pos"]], rot("wrist_rot6d"), features[:, :, FS["object_pos"]], rot("object_rot6d")


def features_rest_end(cfg, features: np.ndarray, start: np.ndarray | None = None) -> np.ndarray:
    """``rest_end`` of M references given as features (M, T, 93), all T frames their own."""
    x = np.asarray(features, dtype=np.float64)
    _, _, p_o, R_o = _decode(x)
    return rest_end(cfg, p_o, R_o, np.full(x.shape[0], x.shape[1]), start)


def before_grasp(cfg, t: np.ndarray, rest_end_t: np.ndarray) -> np.ndarray:
    """(N,) bool: frame t (N,) is before the grasp of references with ``rest_end`` rest_end_t (N,):
    t + cfg.lead_steps <= rest_end_t."""
    return np.asarray(t) + int(cfg.lead_steps) <= np.asarray(rest_end_t)


def requery_mask(cfg, pos_err: np.ndarray, rot_err: np.ndarray, t: np.ndarray, rest_end_t: np.ndarray,
                 count: np.ndarray) -> np.ndarray:
    """Which of N instances re-query now, (N,) bool.

    cfg: a dsr.sim.config.RequeryConfig (``enabled``, ``threshold_m``, ``threshold_deg``, ``max_per_episode``);
    pos_err (N,) [m] and rot_err (N,) [rad]: the object's distance and angle to the reference's object pose of
    the current frame t (N,); rest_end_t (N,): the references' ``rest_end``; count (N,): re-queries made in the
    episode. Triggers before the grasp (``before_grasp``) on a drift above cfg.threshold_m or cfg.threshold_deg,
    at most cfg.max_per_episode times; NaN errors (diverged rows) never trigger."""
    if not cfg.enabled:
        return np.zeros(np.shape(t), dtype=bool)
    before = before_grasp(cfg, t, rest_end_t)
    with np.errstate(invalid="ignore"):
        drift = (np.asarray(pos_err) > cfg.threshold_m) | (np.asarray(rot_err) > np.deg2rad(cfg.threshold_deg))
    return before & drift & (np.asarray(count) < cfg.max_per_episode)


def pose_features(pos: np.ndarray, quat_wxyz: np.ndarray) -> np.ndarray:
    """Object poses (M, 3) [m, world] and (M, 4) wxyz -> (M, 9) [position, rot6d] (the prior's o0 layout)."""
    from dsr import kernels

    q = np.ascontiguousarray(quat_wxyz, dtype=np.float64)
    q = q / np.linalg.norm(q, axis=1, keepdims=True)
    return np.concatenate([np.asarray(pos, dtype=np.float64), kernels.matrix_to_rot6d(kernels.quat_to_matrix(q))],
                          axis=1)


def rigid_transform(features: np.ndarray, R_c: np.ndarray, p_c: np.ndarray) -> np.ndarray:
    """M references (M, T, 93) moved rigidly in the world by (R_c (M, 3, 3), p_c (M, 3)): every frame's wrist and
    object pose x -> R_c x + p_c (keypoints are in the wrist frame and move with it)."""
    from dsr import kernels
    from dsr.data.features import FEATURE_SLICES as FS

    x = np.array(features, dtype=np.float64)
    M, T, _ = x.shape
    p_w, R_w, p_o, R_o = _decode(x)
    for pos_key, rot_key, p, R in (("wrist_pos", "wrist_rot6d", p_w, R_w), ("object_pos", "object_rot6d", p_o, R_o)):
        x[:, :, FS[pos_key]] = np.einsum("mij,mtj->mti", R_c, p) + p_c[:, None]
        R_new = np.einsum("mij,mtjk->mtik", R_c, R)
        R_flat = np.ascontiguousarray(R_new.reshape(M * T, 3, 3))
        x[:, :, FS[rot_key]] = kernels.matrix_to_rot6d(R_flat).reshape(M, T, 6)
    return x


def splice_reference(cfg, old: np.ndarray, new: np.ndarray, t: np.ndarray) -> list:
    """The references that continue M episodes at frame t (M,) on new references, as a list of M (L_i, 93).

    cfg: a dsr.sim.config.RequeryConfig (``lead_steps`` = lead, the rest tolerances); old (M, T, 93): the
    references in use (frames before t are kept as they were); new (M, T', 93): the new ones for the object's
    current pose, anchored (their object rests until their hand comes to it, ``rest_end``).
    Frame k >= t of the result is new frame k - shift_i (shift_i = max(0, t_i + lead - rest_end_i) >= 0), with
    the wrist position, the wrist rotation (scaled axis-angle, applied in the world) and the 25 keypoints (wrist
    frame) offset by w(k) times their difference to the old frame t, w falling from 1 at k = t to 0 at the
    shifted arrival rest_end_i + shift_i (>= t_i + lead) with a minimum-jerk profile. L_i = T' + shift_i."""
    from dsr import kernels
    from dsr.data.features import FEATURE_SLICES as FS

    old, new = np.asarray(old, dtype=np.float64), np.asarray(new, dtype=np.float64)
    t = np.asarray(t, dtype=np.int64).reshape(-1)
    M, Tn = new.shape[0], new.shape[1]
    if old.shape[0] != M or t.shape[0] != M:
        raise ValueError(f"splice_reference: {old.shape[0]} old references, {M} new, {t.shape[0]} times")
    lead = int(cfg.lead_steps)
    if lead < 1:
        raise ValueError(f"requery.lead_steps: expected >= 1, got {lead}")
    arrive = features_rest_end(cfg, new)
    shift = np.maximum(0, t + lead - arrive)
    L = Tn + int(shift.max())
    rows = np.arange(M)[:, None]
    k = np.arange(L)[None]
    out = new[rows, np.clip(k - shift[:, None], 0, Tn - 1)]  # (M, L, 93)
    at_t = out[np.arange(M), t]  # (M, 93) the new reference's frame read at t
    o_t = old[np.arange(M), np.minimum(t, old.shape[1] - 1)]
    s = np.clip((k - t[:, None]) / (arrive + shift - t)[:, None], 0.0, 1.0)
    w = np.where(k >= t[:, None], 1.0 - _min_jerk(s), 0.0)[:, :, None]  # (M, L, 1)
    for key in ("wrist_pos", "keypoints"):
        out[:, :, FS[key]] += w * (o_t[:, FS[key]] - at_t[:, FS[key]])[:, None]
    R_old = kernels.rot6d_to_matrix(np.ascontiguousarray(o_t[:, FS["wrist_rot6d"]]))
    R_new_t = kernels.rot6d_to_matrix(np.ascontiguousarray(at_t[:, FS["wrist_rot6d"]]))
    aa = kernels.matrix_to_axis_angle(np.ascontiguousarray(R_old @ np.swapaxes(R_new_t, 1, 2)))  # (M, 3)
    R_s = kernels.axis_angle_to_matrix(np.ascontiguousarray((w * aa[:, None]).reshape(M * L, 3))).reshape(M, L, 3, 3)
    R_w = kernels.rot6d_to_matrix(np.ascontiguousarray(out[:, :, FS["wrist_rot6d"]].reshape(M * L, 6)))
    out[:, :, FS["wrist_rot6d"]] = kernels.matrix_to_rot6d(
        np.ascontiguousarray((R_s @ R_w.reshape(M, L, 3, 3)).reshape(M * L, 3, 3))).reshape(M, L, 6)
    past = k < t[:, None]
    out = np.where(past[:, :, None], old[rows, np.minimum(k, old.shape[1] - 1)], out)
    return [out[i, :Tn + shift[i]] for i in range(M)]
