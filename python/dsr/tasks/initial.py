"""Initial object poses: the task's rest pose turned by a yaw about world z and placed at (x, y) on the table."""
from __future__ import annotations

import numpy as np

from dsr import kernels
from dsr.tasks.config import TaskConfig
from dsr.tasks.objects import task_object

__all__ = ["initial_object_pose", "sample_initial_poses"]


def initial_object_pose(cfg: TaskConfig, x, y, yaw) -> tuple[np.ndarray, np.ndarray]:
    """Object poses at rest on the table: x, y [m] and yaw [rad], each (N,) (or scalars).

    Returns:
        pos (N, 3) world [m] (z = the rest height of the scaled object) and quat (N, 4) wxyz =
        RotZ(yaw) * rest orientation (the bottle lies on its side, the others stand as in dsr.tasks.objects;
        a mesh object stands as its file has it, z up).
    """
    x, y, yaw = np.broadcast_arrays(*(np.atleast_1d(np.asarray(v, dtype=np.float64)) for v in (x, y, yaw)))
    if not (np.all(np.isfinite(x)) and np.all(np.isfinite(y)) and np.all(np.isfinite(yaw))):
        raise ValueError("x, y, yaw: expected finite values")
    shape = task_object(cfg)
    n = x.shape[0]
    pos = np.empty((n, 3))
    pos[:, 0], pos[:, 1], pos[:, 2] = x, y, shape.rest_pos[2]
    rotvec = np.zeros((n, 3))
    rotvec[:, 2] = yaw
    R = kernels.axis_angle_to_matrix(rotvec) @ kernels.quat_to_matrix(shape.rest_quat)
    return pos, kernels.matrix_to_quat(np.ascontiguousarray(R))


def sample_initial_poses(cfg: TaskConfig, rng: np.random.Generator, n: int) -> tuple[np.ndarray, np.ndarray]:
    """n poses with x, y, yaw uniform in the task's initial region (cfg.init); see initial_object_pose."""
    x = rng.uniform(*cfg.init.x, size=n)
    y = rng.uniform(*cfg.init.y, size=n)
    yaw = np.deg2rad(rng.uniform(*cfg.init.yaw_deg, size=n))
    return initial_object_pose(cfg, x, y, yaw)
