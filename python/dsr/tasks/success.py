"""Task success criteria, checked at termination, vectorized over N instances (docs/tasks.md).

A :class:`SuccessTracker` accumulates the episode events a criterion needs (the spout tilted while the can was
lifted, the hammer head moving down fast while lifted) with :meth:`update` once per policy step, and
:meth:`evaluate` decides success at termination from the final object state and the reference's final object
pose. Conditions (each a (N,) bool in :meth:`conditions`; success = all that apply to the task):

- ``pos``: |p_obj - p_ref_final| <= success.pos_tol.
- ``angle``: the geodesic angle to the reference's final orientation <= success.angle_tol_deg; for an object
  with a symmetry axis (bottle, bowl) the angle between the two poses' symmetry axes.
- ``upright``: the object's up axis within success.upright_tol_deg of world +z (either end up with
  success.upright_either_end: the bottle); not checked when the tolerance is 180.
- ``region``: the object's x, y inside the target region (tasks with one: book, bowl).
- ``rest``: |v_obj| <= success.max_speed.
- ``poured`` (watering_can): at some step while lifted, the spout pointed down by at least pour_tilt_deg
  (the object's +x axis, which points along the spout, at least that far below the horizontal).
- ``struck`` (hammer): at some step while lifted, the head point moved down faster than strike_speed.

"Lifted" means the object frame is more than success.lift_height above its height at reset.
"""
from __future__ import annotations

import numpy as np

from dsr import kernels
from dsr.tasks.config import TaskConfig
from dsr.tasks.objects import task_object

__all__ = ["SuccessTracker"]


def _rows(a, name: str, tail: tuple, n: int) -> np.ndarray:
    a = np.asarray(a, dtype=np.float64)
    if a.shape != (n, *tail):
        raise ValueError(f"{name}: expected shape {(n, *tail)}, got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name}: contains non-finite values")
    return np.ascontiguousarray(a)


class SuccessTracker:
    """Episode events and the termination check of one task for N instances.

    Args:
        cfg: the task's config (thresholds from configs/tasks/<task>.yaml).
        num_envs: N.
    """

    def __init__(self, cfg: TaskConfig, num_envs: int):
        self.cfg = cfg
        self.n = int(num_envs)
        shape = task_object(cfg)
        self._nominal_rest_z = float(shape.rest_pos[2])
        self._head = shape.head_point
        self._axis = None if cfg.symmetry_axis is None else np.asarray(cfg.symmetry_axis, float)
        self.rest_z = np.full(self.n, self._nominal_rest_z)
        self.poured = np.zeros(self.n, dtype=bool)
        self.struck = np.zeros(self.n, dtype=bool)

    @property
    def symmetry_axis(self) -> np.ndarray | None:
        """(3,) the object's symmetry axis in its own frame (bottle, bowl), or None."""
        return self._axis

    @property
    def head_point(self) -> np.ndarray | None:
        """(3,) the point whose downward speed is a strike (the hammer head), object frame [m], or None."""
        return self._head

    def reset(self, mask=None, rest_z=None) -> None:
        """Clear the events of the instances in ``mask`` ((N,) bool; None: all). ``rest_z`` (N,) or scalar: the
        object's height at reset [m] (default: the nominal rest height)."""
        m = np.ones(self.n, dtype=bool) if mask is None else np.asarray(mask, dtype=bool)
        if m.shape != (self.n,):
            raise ValueError(f"mask: expected shape ({self.n},), got {m.shape}")
        self.poured[m] = False
        self.struck[m] = False
        z = self._nominal_rest_z if rest_z is None else np.broadcast_to(np.asarray(rest_z, float), (self.n,))[m]
        self.rest_z[m] = z

    def update(self, obj_pos, obj_quat, obj_linvel, obj_angvel_local) -> None:
        """One policy step: obj_pos (N, 3) world [m], obj_quat (N, 4) wxyz, obj_linvel (N, 3) world [m/s],
        obj_angvel_local (N, 3) in the object frame [rad/s] (MuJoCo's free-joint qvel layout)."""
        n = self.n
        p = _rows(obj_pos, "obj_pos", (3,), n)
        R = kernels.quat_to_matrix(_rows(obj_quat, "obj_quat", (4,), n))
        lifted = p[:, 2] > self.rest_z + self.cfg.success.lift_height
        s = self.cfg.success
        if s.pour_tilt_deg > 0:
            spout_z = R[:, 2, 0]  # world z of the object's +x (spout) axis
            self.poured |= lifted & (spout_z <= -np.sin(np.deg2rad(s.pour_tilt_deg)))
        if s.strike_speed > 0 and self._head is not None:
            v = _rows(obj_linvel, "obj_linvel", (3,), n)
            w = _rows(obj_angvel_local, "obj_angvel_local", (3,), n)
            v_head = v + np.einsum("nij,nj->ni", R, np.cross(w, self._head))
            self.struck |= lifted & (v_head[:, 2] <= -s.strike_speed)

    def orientation_error(self, R: np.ndarray, R_ref: np.ndarray) -> np.ndarray:
        """(N,) rad between object orientations R, R_ref (N, 3, 3): the geodesic angle, or for an object with a
        symmetry axis (bottle, bowl) the angle between the two symmetry axes (a spin about it is no error)."""
        if self._axis is None:
            return kernels.geodesic_angle(R, R_ref)
        a, b = R @ self._axis, R_ref @ self._axis
        return np.arccos(np.clip(np.sum(a * b, axis=1), -1.0, 1.0))

    def conditions(self, obj_pos, obj_quat, obj_linvel, ref_final_pos, ref_final_quat) -> dict:
        """Each condition of the criterion, (N,) bool, at termination (see the module docstring)."""
        n, s = self.n, self.cfg.success
        p = _rows(obj_pos, "obj_pos", (3,), n)
        R = kernels.quat_to_matrix(_rows(obj_quat, "obj_quat", (4,), n))
        v = _rows(obj_linvel, "obj_linvel", (3,), n)
        p_ref = _rows(ref_final_pos, "ref_final_pos", (3,), n)
        R_ref = kernels.quat_to_matrix(_rows(ref_final_quat, "ref_final_quat", (4,), n))
        out = {"pos": np.linalg.norm(p - p_ref, axis=1) <= s.pos_tol}
        angle = self.orientation_error(R, R_ref)
        out["angle"] = angle <= np.deg2rad(s.angle_tol_deg)
        if s.upright_tol_deg < 180.0:
            up_z = R[:, 2, 2]  # world z of the object's +z axis
            if s.upright_either_end:
                up_z = np.abs(up_z)  # a can is upright on either end
            out["upright"] = up_z >= np.cos(np.deg2rad(s.upright_tol_deg))
        half = np.asarray(self.cfg.target.region_half)
        if half.max() > 0:
            c = np.asarray(self.cfg.target.region_center)
            out["region"] = np.all(np.abs(p[:, :2] - c[:2]) <= half[:2], axis=1)
        out["rest"] = np.linalg.norm(v, axis=1) <= s.max_speed
        if s.pour_tilt_deg > 0:
            out["poured"] = self.poured.copy()
        if s.strike_speed > 0:
            out["struck"] = self.struck.copy()
        return out

    def evaluate(self, obj_pos, obj_quat, obj_linvel, ref_final_pos, ref_final_quat) -> np.ndarray:
        """(N,) bool: every condition of the task holds."""
        conds = self.conditions(obj_pos, obj_quat, obj_linvel, ref_final_pos, ref_final_quat)
        return np.logical_and.reduce(list(conds.values()))
