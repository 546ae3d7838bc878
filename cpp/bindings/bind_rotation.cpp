#include "checks.hpp"
#include "dsr/rotation.hpp"

namespace dsr::bindings {

namespace {

using UnaryKernel = void (*)(const double*, double*, Index);

template <UnaryKernel kernel>
void bind_unary(py::module_& m, const char* name, const char* in_name, std::vector<py::ssize_t> in_shape,
                std::vector<py::ssize_t> out_shape, const char* doc) {
  m.def(
      name,
      [in_name, in_shape, out_shape](const py::array& in, py::array& out) {
        py::ssize_t n = -1;
        const double* pin = input(in, in_name, in_shape, n);
        double* pout = output(out, "out", out_shape, n);
        check_no_alias(in, in_name, out, "out");
        py::gil_scoped_release release;
        kernel(pin, pout, n);
      },
      py::arg(in_name), py::arg("out"), doc);
}

}  // namespace

void bind_rotation(py::module_& m) {
  const std::vector<py::ssize_t> mat{kBatch, 3, 3};
  bind_unary<static_cast<UnaryKernel>(&rot6d_to_matrix)>(m, "rot6d_to_matrix", "rot6d", {kBatch, 6}, mat,
                                                         "rot6d (N, 6) -> out (N, 3, 3), Gram-Schmidt.");
  bind_unary<static_cast<UnaryKernel>(&matrix_to_rot6d)>(m, "matrix_to_rot6d", "R", mat, {kBatch, 6},
                                                         "R (N, 3, 3) -> out (N, 6): the first two columns.");
  m.def(
      "quat_to_matrix",
      [mat](const py::array& quat_wxyz, py::array& out) {
        py::ssize_t n = -1;
        const double* pq = input(quat_wxyz, "quat_wxyz", {kBatch, 4}, n);
        check_nonzero_quaternions(pq, n, "quat_wxyz");
        double* po = output(out, "out", mat, n);
        check_no_alias(quat_wxyz, "quat_wxyz", out, "out");
        py::gil_scoped_release release;
        quat_to_matrix(pq, po, n);
      },
      py::arg("quat_wxyz"), py::arg("out"), "quat_wxyz (N, 4), normalized first -> out (N, 3, 3).");
  bind_unary<static_cast<UnaryKernel>(&matrix_to_quat)>(m, "matrix_to_quat", "R", mat, {kBatch, 4},
                                                        "R (N, 3, 3) -> out (N, 4) wxyz with w >= 0.");
  bind_unary<static_cast<UnaryKernel>(&axis_angle_to_matrix)>(m, "axis_angle_to_matrix", "rotvec", {kBatch, 3}, mat,
                                                              "rotvec (N, 3) -> out (N, 3, 3), exponential map.");
  bind_unary<static_cast<UnaryKernel>(&matrix_to_axis_angle)>(m, "matrix_to_axis_angle", "R", mat, {kBatch, 3},
                                                              "R (N, 3, 3) -> out (N, 3), logarithm map.");
  m.def(
      "quat_slerp",
      [](const py::array& q0, const py::array& q1, const py::array& t, py::array& out) {
        py::ssize_t n = -1;
        const double* p0 = input(q0, "q0_wxyz", {kBatch, 4}, n);
        const double* p1 = input(q1, "q1_wxyz", {kBatch, 4}, n);
        const double* pt = input(t, "t", {kBatch}, n);
        check_nonzero_quaternions(p0, n, "q0_wxyz");
        check_nonzero_quaternions(p1, n, "q1_wxyz");
        double* po = output(out, "out", {kBatch, 4}, n);
        check_no_alias(q0, "q0_wxyz", out, "out");
        check_no_alias(q1, "q1_wxyz", out, "out");
        py::gil_scoped_release release;
        quat_slerp(p0, p1, pt, po, n);
      },
      py::arg("q0_wxyz"), py::arg("q1_wxyz"), py::arg("t"), py::arg("out"),
      "q0_wxyz, q1_wxyz (N, 4), t (N,) -> out (N, 4), shortest-arc slerp.");
  m.def(
      "geodesic_angle",
      [](const py::array& R0, const py::array& R1, py::array& out) {
        py::ssize_t n = -1;
        const double* p0 = input(R0, "R0", {kBatch, 3, 3}, n);
        const double* p1 = input(R1, "R1", {kBatch, 3, 3}, n);
        double* po = output(out, "out", {kBatch}, n);
        py::gil_scoped_release release;
        geodesic_angle(p0, p1, po, n);
      },
      py::arg("R0"), py::arg("R1"), py::arg("out"), "R0, R1 (N, 3, 3) -> out (N,), angle of R0^T R1 in [0, pi].");
}

}  // namespace dsr::bindings
