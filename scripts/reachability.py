"""Kinematic reachability of HOI wrist trajectories for a given arm base placement: an offline analysis tool
(the base-placement search, scripts/base_placement_search.py, and tests/sim/test_reachability.py import it from this
folder; it is not part of the installed package).

Each trajectory's wrist poses (world frame, the hand's wrist frame: docs/conventions.md) are retargeted through
the arm's damped-least-squares IK frame by frame, warm-started from the previous frame's solution, the way a
kinematic retargeting (and the IK-tracking baseline) follows a reference. Frame 0 is seeded from q_home and a
few random restarts, each tracked through the whole trajectory; the seed that reaches the most frames wins (DLS
spends the redundancy blindly, so a branch that runs into a joint limit stays stuck there). All trajectories advance together: frame t
of every trajectory is one batched IK call (shorter trajectories hold their last frame; padded frames are not
counted).

Typical use (the base-placement search of docs/sim_model.md; ``scripts/`` on the import path)::

    from reachability import base_pose, summarize, wrist_reachability

    stats = wrist_reachability(trajs, base_pose(x=-0.05, y=-0.3, yaw_deg=20))
    print(summarize(stats, by=[t.meta.extra["task"] for t in trajs]))
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["ReachStats", "wrist_reachability", "summarize", "base_pose", "POS_TOL", "ROT_TOL_DEG"]

POS_TOL = 0.01  #: [m] a frame is reached when its position error is below this ...
ROT_TOL_DEG = 5.0  #: ... and its rotation error below this [deg]


@dataclass(frozen=True)
class ReachStats:
    """Per-trajectory reachability. pos_err (T,) [m] and rot_err_deg (T,) [deg] are the per-frame IK errors of
    the evaluated frames; the scalar fields summarize them."""

    pos_err: np.ndarray
    rot_err_deg: np.ndarray

    @property
    def num_frames(self) -> int:
        return int(self.pos_err.size)

    @property
    def pos_err_max(self) -> float:
        return float(self.pos_err.max())

    @property
    def pos_err_mean(self) -> float:
        return float(self.pos_err.mean())

    @property
    def rot_err_max_deg(self) -> float:
        return float(self.rot_err_deg.max())

    @property
    def rot_err_mean_deg(self) -> float:
        return float(self.rot_err_deg.mean())

    @property
    def frac_reached(self) -> float:
        """Fraction of frames within POS_TOL and ROT_TOL_DEG."""
        return float(np.mean((self.pos_err < POS_TOL) & (self.rot_err_deg < ROT_TOL_DEG)))


def base_pose(x: float = 0.0, y: float = 0.0, z: float = 0.0, yaw_deg: float = 0.0,
              tilt_deg: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """T_base_to_world as (pos (3,), quat wxyz (4,)): R = R_z(yaw) R_y(tilt) (a mount pitched by tilt about its
    own y axis, then turned by yaw about the world vertical)."""
    from dsr import kernels

    Rz = kernels.axis_angle_to_matrix(np.array([0.0, 0.0, np.deg2rad(yaw_deg)]))
    Ry = kernels.axis_angle_to_matrix(np.array([0.0, np.deg2rad(tilt_deg), 0.0]))
    return np.array([x, y, z], dtype=np.float64), kernels.matrix_to_quat(Rz @ Ry)


def _padded(trajectories, frame_step: int):
    """Wrist targets (T, N, 3), (T, N, 4) on every frame_step-th frame (plus each trajectory's last frame),
    held at the last frame past a trajectory's end, and the validity mask (T, N)."""
    from dsr import kernels

    idx = [np.unique(np.r_[np.arange(0, t.num_frames, frame_step), t.num_frames - 1]) for t in trajectories]
    T = max(len(i) for i in idx)
    n = len(trajectories)
    pos = np.empty((T, n, 3))
    quat = np.empty((T, n, 4))
    valid = np.zeros((T, n), dtype=bool)
    for k, (tr, i) in enumerate(zip(trajectories, idx)):  # gathering only; the IK below is batched over k
        full = np.r_[i, np.repeat(i[-1], T - len(i))]
        pos[:, k] = tr.wrist_pos[full]
        quat[:, k] = kernels.matrix_to_quat(tr.wrist_rot[full])
        valid[:len(i), k] = True
    return pos, quat, valid


def wrist_reachability(trajectories, T_base_to_world, desc=None, *, frame_step: int = 1, restarts: int = 7,
                       seed: int = 0, settings=None) -> list[ReachStats]:
    """Retarget each trajectory's wrist poses through the arm IK with the base at T_base_to_world.

    Args:
        trajectories: a list of ``dsr.data.schema.Trajectory`` (wrist poses in the world).
        T_base_to_world: the arm base (link0) in the world: (pos (3,), quat wxyz (4,)), a (4, 4) matrix or None.
        desc: the RobotDescription (None: the shipped one); the IK frame is its wrist frame.
        frame_step: evaluate every frame_step-th frame (the warm start then jumps frame_step frames).
        restarts: random joint configurations (uniform in the limits) tried besides q_home: each seed is solved
            for frame 0 and tracked through the whole trajectory; the seed reaching the most frames is reported.
        seed: of the restarts' random configurations.
        settings: ``ArmIkSettings`` of the per-frame IK (None: the defaults).
    Returns:
        One :class:`ReachStats` per trajectory, in order.
    """
    from dsr.kernels.arm import ArmIkSettings, ArmKinematics
    from dsr.robot.description import load_description

    desc = load_description() if desc is None else desc
    arm = ArmKinematics.wrist(desc, T_base_to_world)
    settings = ArmIkSettings() if settings is None else settings
    pos, quat, valid = _padded(list(trajectories), frame_step)
    T, n = valid.shape
    # K seeds per trajectory (q_home and random restarts), all n*K rows tracked in one batch (row = k*K + j)
    rng = np.random.default_rng(seed)
    seeds = np.concatenate([desc.arm.q_home[None], rng.uniform(arm.q_min, arm.q_max, (restarts, 7))])  # (K, 7)
    K = seeds.shape[0]
    res = arm.ik(np.repeat(pos[0], K, 0), np.repeat(quat[0], K, 0), np.tile(seeds, (n, 1)), settings,
                 max_iterations=max(200, settings.max_iterations))
    q = res.q
    pos_err = np.empty((T, n * K))
    rot_err = np.empty((T, n * K))
    pos_err[0], rot_err[0] = res.pos_err, res.rot_err
    for t in range(1, T):  # tracking: frame t warm-started from frame t-1
        res = arm.ik(np.repeat(pos[t], K, 0), np.repeat(quat[t], K, 0), q, settings)
        q = res.q
        pos_err[t], rot_err[t] = res.pos_err, res.rot_err
    rot_deg = np.rad2deg(rot_err).reshape(T, n, K)
    pos_err = pos_err.reshape(T, n, K)
    # the seed whose whole track reaches the most frames (ties: the lower mean normalized error) represents
    # the trajectory: retargeting is free to choose the initial arm configuration (elbow, wrist branch)
    m = valid[:, :, None]
    reached = (((pos_err < POS_TOL) & (rot_deg < ROT_TOL_DEG)) & m).sum(0)  # (n, K)
    cost = ((pos_err / POS_TOL + rot_deg / ROT_TOL_DEG) * m).sum(0)
    best = np.argmin(cost - 1e9 * reached, axis=1)
    ar = np.arange(n)
    pe, re_ = pos_err[:, ar, best], rot_deg[:, ar, best]  # (T, n)
    return [ReachStats(pos_err=pe[valid[:, k], k], rot_err_deg=re_[valid[:, k], k]) for k in range(n)]


def summarize(stats: list[ReachStats], by=None) -> dict:
    """Pool per-trajectory stats by group (``by``: one key per trajectory, e.g. the task name; None: one group
    "all"). Returns {key: {"trajectories", "frames", "pos_err_max", "pos_err_mean", "rot_err_max_deg",
    "rot_err_mean_deg", "frac_reached", "worst_traj_frac_reached"}} (errors in m / deg)."""
    by = ["all"] * len(stats) if by is None else list(by)
    out = {}
    for key in dict.fromkeys(by):
        group = [s for s, b in zip(stats, by) if b == key]
        p = np.concatenate([s.pos_err for s in group])
        r = np.concatenate([s.rot_err_deg for s in group])
        out[key] = {"trajectories": len(group), "frames": int(p.size), "pos_err_max": float(p.max()),
                    "pos_err_mean": float(p.mean()), "rot_err_max_deg": float(r.max()),
                    "rot_err_mean_deg": float(r.mean()),
                    "frac_reached": float(np.mean((p < POS_TOL) & (r < ROT_TOL_DEG))),
                    "worst_traj_frac_reached": float(min(s.frac_reached for s in group))}
    return out


def task_trajectories(task: str, num_random: int = 8, corners: bool = True, seed: int = 0, num_frames: int = 220):
    """The reachability data set of a task: its 7 demonstrations (``make_task_demos``), ``num_random`` augmented
    trajectories (``augment_demos``: theta in +/-30 deg, d in +/-20 cm) and, with ``corners``, the 8 extremes of
    the augmentation ranges (d at the 4 corners of the +/-20 cm square, theta = +/-30 deg), each from a demo."""
    from dsr.data.augment import augment_demos, augment_one
    from dsr.data.config import AugmentConfig
    from dsr.data.demos import make_task_demos

    demos = make_task_demos(task)
    cfg = AugmentConfig(num_per_task=num_random, seed=seed, num_frames=num_frames)
    out = list(demos)
    if num_random > 0:
        out += augment_demos(demos, cfg)[0]
    if corners:
        r, a = cfg.d_range_m, np.deg2rad(cfg.theta_range_deg)
        for k, (dx, dy, th) in enumerate([(dx, dy, th) for dx in (-r, r) for dy in (-r, r) for th in (-a, a)]):
            out.append(augment_one(demos[k % len(demos)], th, (dx, dy), 0.0, cfg)[0])
    for tr in out:
        tr.meta.extra.setdefault("task", task)
    return out
