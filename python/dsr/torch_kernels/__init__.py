"""Torch implementations of the per-step kernels (rotation, residual integration, quintic interpolation, arm
FK/Jacobian/IK, hand FK/IK, teacher reward), so that a GPU physics backend can keep the whole control step on the
device. Batched, device- and dtype-agnostic (they run where their input tensors live, in their dtype, with no
host round trip and no Python loop over environments), and equal to the C++ kernels of ``dsr.kernels`` to
rounding in float64 (docs/torch_kernels.md gives the measured differences).
"""
from dsr.torch_kernels.rotation import *  # noqa: F401,F403
from dsr.torch_kernels.residual import *  # noqa: F401,F403
from dsr.torch_kernels.quintic import *  # noqa: F401,F403
from dsr.torch_kernels.arm import *  # noqa: F401,F403
from dsr.torch_kernels.hand import *  # noqa: F401,F403
from dsr.torch_kernels.reward import *  # noqa: F401,F403
