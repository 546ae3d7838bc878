"""The main job's current form: a tour of the C++ kernels on random batches (replaced by the full pipeline later)."""
from __future__ import annotations

import time

import numpy as np

from dsr import kernels, reference

__all__ = ["run_kernel_demo"]


def run_kernel_demo(seed: int = 0, num_envs: int = 1024) -> int:
    rng = np.random.default_rng(seed)
    q = rng.normal(size=(num_envs, 4))
    t0 = time.perf_counter()
    R = kernels.quat_to_matrix(q)
    v = kernels.matrix_to_axis_angle(R)
    R_back = kernels.axis_angle_to_matrix(v)
    dt = time.perf_counter() - t0
    err = float(np.max(np.abs(R_back - R)))
    ref_err = float(np.max(np.abs(reference.rotation.matrix_to_axis_angle(R) - v)))
    print(f"dsr demo: N={num_envs}, seed={seed}")
    print(f"  rotations: quat->matrix->log->exp round trip max error {err:.2e}, C++ vs NumPy {ref_err:.2e} ({dt*1e3:.2f} ms)")
    return 0
