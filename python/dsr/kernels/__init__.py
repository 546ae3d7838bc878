"""Thin wrappers over the C++ kernels in ``dsr._core``: coerce inputs, infer the batch size, allocate outputs,
accept ``out=``. NumPy reference implementations of the same kernels, used by the tests and benchmarks, live in
``dsr.reference``."""
from dsr.kernels.rotation import *  # noqa: F401,F403
from dsr.kernels.reward import *  # noqa: F401,F403
from dsr.kernels.arm import *  # noqa: F401,F403
from dsr.kernels.residual import *  # noqa: F401,F403
from dsr.kernels.quintic import *  # noqa: F401,F403
from dsr.kernels.hand import *  # noqa: F401,F403
from dsr.kernels.batched_kinematics import *  # noqa: F401,F403
