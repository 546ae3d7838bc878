"""NumPy reference of the safety layer's filter (``cpp/src/safety_filter.cpp``), used by the tests: the
safety layer's NumPy backend itself, ``dsr.deploy.safety_numpy`` (a production feature: ``SafetyLayer(backend=
"numpy")``), so that the parity tests compare the C++ kernel with the one NumPy implementation there is."""
from dsr.deploy.safety_numpy import *  # noqa: F401,F403
from dsr.deploy.safety_numpy import __all__  # noqa: F401
