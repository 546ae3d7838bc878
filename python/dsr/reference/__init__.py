"""NumPy reference implementations of every C++ kernel, for parity tests and benchmark baselines."""
from dsr.reference import rotation  # noqa: F401
from dsr.reference import reward  # noqa: F401
from dsr.reference import arm  # noqa: F401
from dsr.reference import residual  # noqa: F401
from dsr.reference import quintic  # noqa: F401
from dsr.reference import hand  # noqa: F401
from dsr.reference import batched_kinematics  # noqa: F401
from dsr.reference import safety_filter  # noqa: F401
