"""The arm configuration every episode starts from, and the start IK that warm-starts from it.

Every reference starts at (or, for a prior sample, within a fraction of a degree of) the canonical start pose
(``dsr.data.demos.canonical_start_pose``: 30 cm above the table, palm down, fingers forward). The Panda reaches
that pose only with its elbow folded, 2.9 rad from ``q_home``, and a damped-least-squares solve started at
``q_home`` travels that far; on the way, a target 0.1 deg away from the canonical one can end on another branch
of the 7-DoF arm's solutions (joints 2, 4 and 5 at their limits, wrist flipped). Solved once from ``q_home``,
the canonical pose gives ``start_configuration``, the branch the demonstrations were planned and checked with.
A task may name another branch (``arm_start_near`` of its config, dsr.tasks.config): the solve then starts
next to it. The five tasks keep the branch of ``q_home`` (docs/sim_model.md, "Start configuration").
``start_ik`` warm-starts every start within ``NEAR_START_M`` and ``NEAR_START_DEG`` of the canonical pose there,
so that it converges to the configuration next to it; a reference that starts elsewhere (a user's data with its
own start pose) is solved from ``q_home``. The environment, the deployment runtime, the joint-space reference IK
and the demo's reference playback share this start.
"""
from __future__ import annotations

import numpy as np

__all__ = ["NEAR_START_DEG", "NEAR_START_M", "start_configuration", "start_ik"]

#: How close to the canonical start pose a start is solved from the start configuration: [m] and [deg]. Prior
#: samples start within a few mm and about 1 deg of it; these bounds are ten times that.
NEAR_START_M = 0.05
NEAR_START_DEG = 15.0


def start_configuration(arm, q_home, near=None) -> np.ndarray:
    """(7,) the IK solution [rad] of the canonical start pose, from ``near`` (7,) [rad] or, if None, ``q_home``.

    ``arm``: an ``ArmKinematics`` of the wrist frame in the world. Raises ValueError when the solve does not
    converge (a robot description that cannot reach the canonical start pose, or a ``near`` on no branch)."""
    from dsr import kernels
    from dsr.data.demos import canonical_start_pose

    p, R = canonical_start_pose()
    q_init = np.asarray(q_home if near is None else near, dtype=np.float64).reshape(1, 7)
    res = arm.ik(p[None], kernels.matrix_to_quat(np.ascontiguousarray(R[None])), q_init)
    if not bool(res.converged[0]):
        raise ValueError(f"start_configuration: the arm does not reach the canonical start pose (position {p}) "
                         f"from {'q_home' if near is None else 'arm_start_near'} {q_init[0]}: IK error "
                         f"{res.pos_err[0]:.2e} m, {res.rot_err[0]:.2e} rad")
    return res.q[0].copy()


def start_ik(arm, q_start: np.ndarray, q_home: np.ndarray, wrist_pos: np.ndarray,
             wrist_quat: np.ndarray) -> np.ndarray:
    """The start IK of M references: wrist_pos (M, 3) [m], wrist_quat (M, 4) wxyz (world) -> q (M, 7) [rad].

    A start within NEAR_START_M and NEAR_START_DEG of the canonical start pose is warm-started from ``q_start``
    (7,), any other from ``q_home`` (7,)."""
    from dsr import kernels
    from dsr.data.demos import canonical_start_pose

    wrist_pos = np.ascontiguousarray(wrist_pos, dtype=np.float64).reshape(-1, 3)
    wrist_quat = np.ascontiguousarray(wrist_quat, dtype=np.float64).reshape(-1, 4)
    p, R = canonical_start_pose()
    R_wrist = kernels.quat_to_matrix(wrist_quat)
    angle_deg = np.degrees(kernels.geodesic_angle(np.broadcast_to(R, R_wrist.shape), R_wrist))
    near = (np.linalg.norm(wrist_pos - p, axis=1) <= NEAR_START_M) & (angle_deg <= NEAR_START_DEG)
    q0 = np.where(near[:, None], np.asarray(q_start, dtype=np.float64).reshape(1, 7),
                  np.asarray(q_home, dtype=np.float64).reshape(1, 7))
    return arm.ik(wrist_pos, wrist_quat, np.ascontiguousarray(q0)).q
