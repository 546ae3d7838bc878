#include "checks.hpp"

namespace dsr::bindings {

void bind_quintic(py::module_& m) { (void)m; }  // TODO(foundation): quintic kernel bindings

}  // namespace dsr::bindings
