"""NumPy reference implementations of every C++ kernel, for parity tests and benchmark baselines."""
from dsr.reference import rotation  # noqa: F401
from dsr.reference import hand  # noqa: F401
