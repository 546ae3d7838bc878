// Bindings of dsr/quintic.hpp: quintic_positions, quintic_rotations.
#include <pybind11/stl.h>

#include <cmath>
#include <optional>
#include <stdexcept>
#include <string>
#include <utility>
#include <vector>

#include "checks.hpp"
#include "dsr/quintic.hpp"

namespace dsr::bindings {

namespace {

QuinticTiming make_timing(double duration, py::ssize_t substeps) {
  QuinticTiming timing;
  timing.duration = duration;
  timing.substeps = static_cast<Index>(substeps);
  try {
    timing.validate();
  } catch (const std::invalid_argument& e) {
    throw py::value_error(e.what());
  }
  return timing;
}


}  // namespace

void bind_quintic(py::module_& m) {
  m.def(
      "quintic_positions",
      [](const py::array& p0, const py::array& v0, const py::array& p1, double duration, py::ssize_t substeps,
         py::array& pos, py::array& vel, py::array& v1, std::optional<py::array> acc) {
        const QuinticTiming timing = make_timing(duration, substeps);
        if (p0.ndim() != 2) throw py::value_error("p0: expected shape (N, D), got " + actual_shape(p0));
        const py::ssize_t dim = p0.shape(1);
        const py::ssize_t S = substeps;
        py::ssize_t n = -1;
        const double* pp0 = input(p0, "p0", {kBatch, dim}, n);
        const double* pv0 = input(v0, "v0", {kBatch, dim}, n);
        const double* pp1 = input(p1, "p1", {kBatch, dim}, n);
        double* opos = output(pos, "pos", {kBatch, S, dim}, n);
        double* ovel = output(vel, "vel", {kBatch, S, dim}, n);
        double* ov1 = output(v1, "v1", {kBatch, dim}, n);
        double* oacc = acc ? output(*acc, "acc", {kBatch, S, dim}, n) : nullptr;
        std::vector<std::pair<const py::array*, const char*>> outs{{&pos, "pos"}, {&vel, "vel"}, {&v1, "v1"}};
        if (acc) outs.emplace_back(&*acc, "acc");
        for (const auto& [out, out_name] : outs) {
          check_no_alias(p0, "p0", *out, out_name);
          check_no_alias(v0, "v0", *out, out_name);
          check_no_alias(p1, "p1", *out, out_name);
        }
        py::gil_scoped_release release;
        quintic_positions(pp0, pv0, pp1, n, dim, timing, opos, ovel, oacc, ov1);
      },
      py::arg("p0"), py::arg("v0"), py::arg("p1"), py::arg("duration"), py::arg("substeps"), py::arg("pos"),
      py::arg("vel"), py::arg("v1"), py::arg("acc") = py::none(),
      "p0, v0, p1 (N, D) -> pos, vel, [acc] (N, S, D) at t_k = k T / S, k = 1..S, and v1 = (p1 - p0) / T (N, D). "
      "Boundary rule: p(0) = p0, p'(0) = v0, p''(0) = 0, p(T) = p1, p'(T) = v1, p''(T) = 0.");
  m.def(
      "quintic_rotations",
      [](const py::array& q0, const py::array& w0, const py::array& q1, double duration, py::ssize_t substeps,
         py::array& quat, py::array& ang_vel, py::array& w1) {
        const QuinticTiming timing = make_timing(duration, substeps);
        const py::ssize_t S = substeps;
        py::ssize_t n = -1;
        const double* pq0 = input(q0, "q0_wxyz", {kBatch, 4}, n);
        const double* pw0 = input(w0, "w0", {kBatch, 3}, n);
        const double* pq1 = input(q1, "q1_wxyz", {kBatch, 4}, n);
        check_nonzero_quaternions(pq0, n, "q0_wxyz");
        check_nonzero_quaternions(pq1, n, "q1_wxyz");
        double* oq = output(quat, "quat_wxyz", {kBatch, S, 4}, n);
        double* ow = output(ang_vel, "ang_vel", {kBatch, S, 3}, n);
        double* ow1 = output(w1, "w1", {kBatch, 3}, n);
        const std::pair<const py::array*, const char*> outs[] = {{&quat, "quat_wxyz"}, {&ang_vel, "ang_vel"},
                                                                 {&w1, "w1"}};
        for (const auto& [out, out_name] : outs) {
          check_no_alias(q0, "q0_wxyz", *out, out_name);
          check_no_alias(w0, "w0", *out, out_name);
          check_no_alias(q1, "q1_wxyz", *out, out_name);
        }
        py::gil_scoped_release release;
        quintic_rotations(pq0, pw0, pq1, n, timing, oq, ow, ow1);
      },
      py::arg("q0_wxyz"), py::arg("w0"), py::arg("q1_wxyz"), py::arg("duration"), py::arg("substeps"),
      py::arg("quat_wxyz"), py::arg("ang_vel"), py::arg("w1"),
      "q0_wxyz (N, 4), w0 (N, 3) body angular velocity, q1_wxyz (N, 4) -> quat_wxyz (N, S, 4) of "
      "R0 exp(phi(t_k)), ang_vel (N, S, 3) body frame, w1 = log(R0^T R1) / T (N, 3) in frame R1.");
}

}  // namespace dsr::bindings
