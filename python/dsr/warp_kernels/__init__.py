"""Warp kernels of the device-resident policy step, one thread per world: mirrors of dsr.torch_kernels (and of
the C++ kernels) fused into a few launches per policy step (docs/warp_backend.md, "The Warp kernel set").

Modules (each builds its functions and kernels once per precision, ``real`` = wp.float32 or wp.float64):
- ``rotation``: quaternion / matrix / rotation-vector functions, ``quat_to_matrix_kernel``;
- ``arm``: the arm's modified-DH FK, Jacobian and damped-least-squares IK (``ArmConstants``);
- ``hand``: the hand's fingertip FK and analytic IK (``HandConstants``);
- ``residual``, ``quintic``: the residual integration and the quintic interpolation of one row;
- ``controls``: the fused controls kernel (action -> residual -> quintic -> arm IK per substep -> hand IK ->
  the (N, S, nu) controls);
- ``proprioception``: the observation's kinematics (arm FK, hand FK, palm, wrist angle error);
- ``observations``: the environment's state and every observation block (Table 8) in one kernel;
- ``reward``: the teacher reward (Table 5) with its latch.

Importing this package does not import Warp; ``require_warp()`` does (ImportError naming the extra without it).
The environment uses them through dsr.sim.warp_kernel_set.WarpKernels (``DeviceDexEnv(..., kernels="warp")``).
"""
from dsr.warp_kernels._common import require_warp, warp_available

__all__ = ["require_warp", "warp_available"]
