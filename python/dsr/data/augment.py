"""Object-centric trajectory augmentation, as App. A of the paper.

For one demonstration (w_t, o_t, h_t):

1. t_c = min{t : ||p(o_t) - p(w_t)|| < delta_c}; frames before t_c are dropped (frame 1 below is t_c).
2. A planar transform G = [R_z(theta), b] with b = p0 + d - R_z(theta) p0, p0 = p(o_1), d = [d_x, d_y, 0]:
   o'_t = G o_t.
3. Object-use phase: T_ow_t = o_t^-1 w_t and w'_t = o'_t T_ow_t (so the grasp relation is kept exactly; this is
   the same as G w_t).
4. Symmetric objects: R(o'_t) <- R(o'_t) R_a(phi), phi ~ U(-pi, pi), about the object's local symmetry axis a.
   It is applied after step 3 (the wrist does not follow it: the object looks the same, only its frame turns).
5. The reach is regenerated from the canonical start pose w_start to w'_1: positions lerped, rotations slerped,
   keypoints lerped from the canonical open hand to h_1, the object resting at o'_1.
6. Tasks with a target region (pick and place): G moves the placement with the pick, so with a large theta the
   reference can end outside the region the task's success asks for. Such a draw is redrawn (``target_region``).
7. Everything is resampled to ``num_frames`` uniformly in time. The object is lerped/slerped; the wrist is
   rebuilt from the lerped/slerped relation T_ow (so that the relation stays exact after resampling); the reach
   is evaluated directly at the new times; keypoints are lerped.

Vectorized over frames (the only Python loop is over the trajectories).
"""
from __future__ import annotations

from dataclasses import replace

import numpy as np

from dsr import kernels
from dsr.data.config import AugmentConfig
from dsr.data.demos import canonical_start_pose
from dsr.data.hand import canonical_open_hand
from dsr.data.poses import compose, interp_poses, invert, rot_z, sample_track
from dsr.data.schema import Trajectory

__all__ = ["first_interaction_frame", "augment_one", "augment_demos", "AugmentParams"]


def first_interaction_frame(traj: Trajectory, delta_c: float) -> int:
    """t_c: the first frame whose wrist-object distance is below delta_c [m]."""
    dist = np.linalg.norm(traj.object_pos - traj.wrist_pos, axis=1)
    hits = np.flatnonzero(dist < delta_c)
    if hits.size == 0:
        raise ValueError(f"first_interaction_frame: no frame has wrist-object distance < delta_c = {delta_c} m "
                         f"(closest {dist.min():.3f} m) in '{traj.meta.task_text}'")
    if hits[0] >= traj.num_frames - 1:
        raise ValueError(f"first_interaction_frame: t_c = {hits[0]} leaves fewer than 2 frames")
    return int(hits[0])


AugmentParams = dict  # {"theta": rad, "d": [dx, dy, 0], "phi": rad, "t_c": int, "demo": int}


def augment_one(demo: Trajectory, theta: float, d_xy, phi: float, cfg: AugmentConfig,
                start_pose=None, start_keypoints=None, num_frames: int | None = -1) -> tuple[Trajectory, dict]:
    """One augmented trajectory. ``num_frames=None`` skips the resampling (native frames; for tests).

    Returns (trajectory, params) with params {theta, d, phi, t_c, reach_frames}.
    """
    sp, sR = canonical_start_pose() if start_pose is None else start_pose
    h_start = canonical_open_hand() if start_keypoints is None else start_keypoints
    n_out = cfg.num_frames if num_frames == -1 else num_frames
    t_c = first_interaction_frame(demo, cfg.delta_c)
    crop = demo.slice(t_c)
    M = crop.num_frames
    p0 = crop.object_pos[0]
    Rz = rot_z(theta)[0]
    d = np.array([d_xy[0], d_xy[1], 0.0])
    b = p0 + d - Rz @ p0
    o_p, o_R = Rz @ crop.object_pos.T + b[:, None], Rz @ crop.object_rot  # o' = G o
    o_p = o_p.T
    rel_p, rel_R = compose(*invert(crop.object_pos, crop.object_rot), crop.wrist_pos, crop.wrist_rot)  # T_ow
    axis = crop.meta.symmetry_axis
    R_sym = np.eye(3) if axis is None else kernels.axis_angle_to_matrix(np.asarray(axis) * phi)
    phi = 0.0 if axis is None else float(phi)
    n_reach = max(int(cfg.reach_frames if cfg.reach_frames is not None else t_c), 2)
    fps = demo.meta.fps
    w1_p, w1_R = compose(o_p[0], o_R[0], rel_p[0], rel_R[0])
    if n_out is None:
        a = np.arange(n_reach) / n_reach
        u = np.arange(M, dtype=np.float64)
        new_fps = fps
    else:
        total = (n_reach + M - 1) / fps
        tq = np.linspace(0.0, total, n_out)
        a = tq[tq < n_reach / fps] * fps / n_reach
        u = tq[tq >= n_reach / fps] * fps - n_reach
        new_fps = (n_out - 1) / total
    # reach phase
    r_p, r_R = interp_poses(np.repeat(sp[None], a.size, 0), np.repeat(sR[None], a.size, 0),
                            np.repeat(w1_p[None], a.size, 0), np.repeat(w1_R[None], a.size, 0), a)
    r_h = h_start[None] + a[:, None, None] * (crop.keypoints[0] - h_start)[None]
    # object-use phase: object and relation sampled at fractional frames u, then w = o T_ow
    m_op, m_oR, m_h = sample_track(o_p, o_R, u, crop.keypoints)
    m_rp, m_rR, _ = sample_track(rel_p, rel_R, u)
    m_wp, m_wR = compose(m_op, m_oR, m_rp, m_rR)
    out = Trajectory(
        wrist_pos=np.concatenate([r_p, m_wp]), wrist_rot=np.concatenate([r_R, m_wR]),
        object_pos=np.concatenate([np.repeat(o_p[:1], a.size, 0), m_op]),
        object_rot=np.concatenate([np.repeat(o_R[:1], a.size, 0), m_oR]) @ R_sym,
        keypoints=np.concatenate([r_h, m_h]),
        meta=replace(demo.meta, fps=float(new_fps), source=f"augmented:{demo.meta.source}", extra={}))
    params = {"theta": float(theta), "d": d.tolist(), "phi": phi, "t_c": t_c, "reach_frames": n_reach,
              "num_reach_samples": int(a.size)}
    out.meta.extra = {**demo.meta.extra, "augmentation": params}
    return out, params


def augment_demos(demos: list[Trajectory], cfg: AugmentConfig, seed: int | None = None,
                  target_region=None) -> tuple[list[Trajectory], list[dict]]:
    """cfg.num_per_task augmented trajectories from ``demos`` (round robin), deterministic in the seed.

    ``target_region``: (center (2,), half (2,)) in world x, y [m], or None. With it and ``cfg.goal_in_region``, a
    draw whose final object position lies outside the region shrunk by ``cfg.goal_margin_m`` is redrawn from the
    same distribution (after all first draws, so the draws that pass are those of an unfiltered run);
    ``params[i]["redraws"]`` counts them.
    """
    rng = np.random.default_rng(cfg.seed if seed is None else seed)
    n = cfg.num_per_task
    theta = np.deg2rad(rng.uniform(-cfg.theta_range_deg, cfg.theta_range_deg, n))
    d = rng.uniform(-cfg.d_range_m, cfg.d_range_m, (n, 2))
    phi = rng.uniform(-np.pi, np.pi, n) if cfg.symmetric_rotation else np.zeros(n)
    start = canonical_start_pose()
    h0 = canonical_open_hand()
    inside = _region_test(target_region, cfg.goal_margin_m) if cfg.goal_in_region else None
    trajs, params = [], []
    for i in range(n):
        demo = demos[i % len(demos)]
        tr, p = augment_one(demo, theta[i], d[i], phi[i], cfg, start, h0)
        redraws = 0
        while inside is not None and not inside(tr.object_pos[-1]):
            redraws += 1
            if redraws > _MAX_REDRAWS:
                raise ValueError(f"augment_demos: {_MAX_REDRAWS} draws of demo {i % len(demos)} all end outside the "
                                 f"target region {target_region} shrunk by goal_margin_m = {cfg.goal_margin_m} m; "
                                 "expected a d_range_m/theta_range_deg that keeps the placement reachable")
            th = np.deg2rad(rng.uniform(-cfg.theta_range_deg, cfg.theta_range_deg))
            dxy = rng.uniform(-cfg.d_range_m, cfg.d_range_m, 2)
            ph = rng.uniform(-np.pi, np.pi) if cfg.symmetric_rotation else 0.0
            tr, p = augment_one(demo, th, dxy, ph, cfg, start, h0)
        p["demo"] = i % len(demos)
        p["redraws"] = redraws
        trajs.append(tr)
        params.append(p)
    return trajs, params


_MAX_REDRAWS = 1000


def _region_test(target_region, margin: float):
    """A test of a world position (3,): its x, y inside ``target_region`` shrunk by ``margin``; None without one."""
    if target_region is None:
        return None
    center, half = (np.asarray(v, dtype=np.float64)[:2] for v in target_region)
    if np.any(half <= 0):
        return None
    if margin < 0 or np.any(half - margin <= 0):
        raise ValueError(f"augment.goal_margin_m = {margin} m: expected >= 0 and less than the target region's half sizes "
                         f"{half.tolist()} m")
    return lambda p: bool(np.all(np.abs(np.asarray(p)[:2] - center) <= half - margin))
