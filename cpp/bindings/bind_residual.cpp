#include "checks.hpp"

namespace dsr::bindings {

void bind_residual(py::module_& m) { (void)m; }  // TODO(foundation): residual kernel bindings

}  // namespace dsr::bindings
