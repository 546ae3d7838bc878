// Bindings of dsr/residual.hpp: ResidualParams, RotationComposition, ResidualIntegrator.
#include <pybind11/stl.h>

#include <cmath>
#include <cstdint>
#include <stdexcept>
#include <string>
#include <utility>

#include "checks.hpp"
#include "dsr/residual.hpp"

namespace dsr::bindings {

namespace {

using Row = ResidualParams::Row;

Row row_from_array(const py::object& values, const char* field) {
  py::array_t<double, py::array::c_style | py::array::forcecast> arr;
  try {
    arr = py::array_t<double, py::array::c_style | py::array::forcecast>::ensure(values);
  } catch (const py::error_already_set&) {
    arr = {};
  }
  if (!arr || arr.ndim() != 1 || arr.shape(0) != kResidualDim) {
    throw py::value_error(std::string("ResidualParams.") + field + ": expected a sequence of " +
                          std::to_string(kResidualDim) + " floats");
  }
  Row row{};
  for (Index j = 0; j < kResidualDim; ++j) row[j] = arr.at(j);
  return row;
}

py::array_t<double> row_to_array(const Row& row) {
  py::array_t<double> arr(kResidualDim);
  for (Index j = 0; j < kResidualDim; ++j) arr.mutable_at(j) = row[j];
  return arr;
}


}  // namespace

void bind_residual(py::module_& m) {
  m.attr("RESIDUAL_DIM") = kResidualDim;

  py::enum_<RotationComposition>(m, "RotationComposition",
                                 "How the wrist rotation residual dr composes with the reference R_ref.")
      .value("WORLD", RotationComposition::kWorld, "R = exp(dr) R_ref (dr in the world frame)")
      .value("LOCAL", RotationComposition::kLocal, "R = R_ref exp(dr) (dr in the reference wrist frame)");

  py::class_<ResidualParams>(m, "ResidualParams",
                             "Constant residual integration parameters; defaults are the paper's (Table 6). "
                             "scale, lower and upper are (18,) arrays in the residual layout.")
      .def(py::init<>())
      .def_readwrite("alpha", &ResidualParams::alpha, "EMA coefficient, 0 < alpha <= 1")
      .def_readwrite("dt", &ResidualParams::dt, "policy time step, s")
      .def_readwrite("action_clip", &ResidualParams::action_clip, "raw action clamp; <= 0 disables it")
      .def_readwrite("rotation_composition", &ResidualParams::rotation_composition)
      .def_property(
          "scale", [](const ResidualParams& p) { return row_to_array(p.scale); },
          [](ResidualParams& p, const py::object& v) { p.scale = row_from_array(v, "scale"); })
      .def_property(
          "lower", [](const ResidualParams& p) { return row_to_array(p.lower); },
          [](ResidualParams& p, const py::object& v) { p.lower = row_from_array(v, "lower"); })
      .def_property(
          "upper", [](const ResidualParams& p) { return row_to_array(p.upper); },
          [](ResidualParams& p, const py::object& v) { p.upper = row_from_array(v, "upper"); })
      .def(
          "validate",
          [](const ResidualParams& p) {
            try {
              p.validate();
            } catch (const std::invalid_argument& e) {
              throw py::value_error(e.what());
            }
          },
          "Raises ValueError naming the offending field.");

  py::class_<ResidualIntegrator>(m, "ResidualIntegrator",
                                 "Batched residual integrator with const params; the caller owns the state.")
      .def(py::init([](const ResidualParams& p) {
             try {
               return ResidualIntegrator(p);
             } catch (const std::invalid_argument& e) {
               throw py::value_error(e.what());
             }
           }),
           py::arg("params"))
      .def_property_readonly("params", &ResidualIntegrator::params)
      .def(
          "step",
          [](const ResidualIntegrator& self, const py::array& u, py::array& u_filtered, py::array& delta,
             py::array& nonfinite) {
            py::ssize_t n = -1;
            const double* pu = input(u, "u", {kBatch, kResidualDim}, n, /*allow_nonfinite=*/true);
            input(u_filtered, "u_filtered", {kBatch, kResidualDim}, n);  // NaN in the state is a bug upstream
            input(delta, "delta", {kBatch, kResidualDim}, n);
            double* pf = output(u_filtered, "u_filtered", {kBatch, kResidualDim}, n);
            double* pd = output(delta, "delta", {kBatch, kResidualDim}, n);
            std::uint8_t* pflag = output_as<std::uint8_t>(nonfinite, "nonfinite", {kBatch}, n);
            check_no_alias(u, "u", u_filtered, "u_filtered");
            check_no_alias(u, "u", delta, "delta");
            check_no_alias(u_filtered, "u_filtered", delta, "delta");
            check_no_alias(u, "u", nonfinite, "nonfinite");
            check_no_alias(u_filtered, "u_filtered", nonfinite, "nonfinite");
            check_no_alias(delta, "delta", nonfinite, "nonfinite");
            py::gil_scoped_release release;
            self.step(pu, pf, pd, pflag, n);
          },
          py::arg("u"), py::arg("u_filtered"), py::arg("delta"), py::arg("nonfinite"),
          "u (N, 18) raw action (non-finite components count as 0); u_filtered, delta (N, 18) state updated in "
          "place (must be finite); nonfinite (N,) uint8 output, 1 where the row of u was not finite.")
      .def(
          "apply",
          [](const ResidualIntegrator& self, const py::array& wrist_pos_ref, const py::array& wrist_quat_ref,
             const py::array& fingertips_ref, const py::array& delta, py::array& wrist_pos, py::array& wrist_quat,
             py::array& fingertips) {
            py::ssize_t n = -1;
            const double* pp = input(wrist_pos_ref, "wrist_pos_ref", {kBatch, 3}, n);
            const double* pq = input(wrist_quat_ref, "wrist_quat_ref", {kBatch, 4}, n);
            const double* pt = input(fingertips_ref, "fingertips_ref", {kBatch, 3 * kResidualFingertips}, n);
            const double* pd = input(delta, "delta", {kBatch, kResidualDim}, n);
            check_nonzero_quaternions(pq, n, "wrist_quat_ref");
            double* op = output(wrist_pos, "wrist_pos", {kBatch, 3}, n);
            double* oq = output(wrist_quat, "wrist_quat", {kBatch, 4}, n);
            double* ot = output(fingertips, "fingertips", {kBatch, 3 * kResidualFingertips}, n);
            const std::pair<const py::array*, const char*> ins[] = {
                {&wrist_pos_ref, "wrist_pos_ref"}, {&wrist_quat_ref, "wrist_quat_ref"},
                {&fingertips_ref, "fingertips_ref"}, {&delta, "delta"}};
            for (const auto& [in, in_name] : ins) {
              check_no_alias(*in, in_name, wrist_pos, "wrist_pos");
              check_no_alias(*in, in_name, wrist_quat, "wrist_quat");
              check_no_alias(*in, in_name, fingertips, "fingertips");
            }
            py::gil_scoped_release release;
            self.apply(pp, pq, pt, pd, op, oq, ot, n);
          },
          py::arg("wrist_pos_ref"), py::arg("wrist_quat_ref"), py::arg("fingertips_ref"), py::arg("delta"),
          py::arg("wrist_pos"), py::arg("wrist_quat"), py::arg("fingertips"),
          "wrist_pos_ref (N, 3) world, wrist_quat_ref (N, 4) wxyz, fingertips_ref (N, 12) wrist frame, delta "
          "(N, 18) -> wrist_pos (N, 3), wrist_quat (N, 4) w >= 0, fingertips (N, 12).")
      .def_static(
          "reset",
          [](py::array& u_filtered, py::array& delta, const py::array& env_ids) {
            py::ssize_t n = -1;
            double* pf = output(u_filtered, "u_filtered", {kBatch, kResidualDim}, n);
            double* pd = output(delta, "delta", {kBatch, kResidualDim}, n);
            if (!py::isinstance<py::array_t<std::int64_t>>(env_ids) ||
                !env_ids.dtype().is(py::dtype::of<std::int64_t>()) || env_ids.ndim() != 1 ||
                !(env_ids.flags() & py::array::c_style)) {
              throw py::value_error("env_ids: expected a 1-D C-contiguous int64 array, got dtype " +
                                    std::string(py::str(env_ids.dtype())) + " and shape " + actual_shape(env_ids));
            }
            const auto* ids = static_cast<const std::int64_t*>(env_ids.data());
            const py::ssize_t count = env_ids.shape(0);
            for (py::ssize_t k = 0; k < count; ++k) {
              if (ids[k] < 0 || ids[k] >= n) {
                throw py::value_error("env_ids: id " + std::to_string(ids[k]) + " out of range [0, " +
                                      std::to_string(n) + ")");
              }
            }
            py::gil_scoped_release release;
            reset_residual_state(ids, count, pf, pd);
          },
          py::arg("u_filtered"), py::arg("delta"), py::arg("env_ids"),
          "Zeroes the rows env_ids (int64, in [0, N)) of u_filtered and delta (N, 18).");
}

}  // namespace dsr::bindings
