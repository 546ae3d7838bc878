#include "checks.hpp"

namespace dsr::bindings {

void bind_hand(py::module_& m) { (void)m; }  // TODO(foundation): hand kernel bindings

}  // namespace dsr::bindings
