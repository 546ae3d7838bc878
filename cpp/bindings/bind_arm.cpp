#include "checks.hpp"

namespace dsr::bindings {

void bind_arm(py::module_& m) { (void)m; }  // TODO(foundation): arm kernel bindings

}  // namespace dsr::bindings
