#include "checks.hpp"

namespace dsr::bindings {

void bind_reward(py::module_& m) { (void)m; }  // TODO(foundation): reward kernel bindings

}  // namespace dsr::bindings
