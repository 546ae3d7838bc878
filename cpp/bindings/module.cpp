// The pybind11 module dsr._core: thin, shape-checked entry points into dsr_core.
// Each bind_*.cpp checks its arguments (ValueError on bad input), takes the pointers, then releases the GIL.
#include <pybind11/pybind11.h>

namespace py = pybind11;

namespace dsr::bindings {
void bind_rotation(py::module_& m);
void bind_residual(py::module_& m);
void bind_quintic(py::module_& m);
void bind_arm(py::module_& m);
void bind_hand(py::module_& m);
void bind_reward(py::module_& m);
void bind_batched_kinematics(py::module_& m);
void bind_safety_filter(py::module_& m);
}  // namespace dsr::bindings

PYBIND11_MODULE(_core, m) {
  m.doc() = "DexSynRefine C++ core: batched rotation, residual, interpolation, kinematics and reward kernels.";
  dsr::bindings::bind_rotation(m);
  dsr::bindings::bind_residual(m);
  dsr::bindings::bind_quintic(m);
  dsr::bindings::bind_arm(m);
  dsr::bindings::bind_hand(m);
  dsr::bindings::bind_reward(m);
  dsr::bindings::bind_batched_kinematics(m);
  dsr::bindings::bind_safety_filter(m);
}
