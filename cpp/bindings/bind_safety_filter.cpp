// Bindings of dsr/safety_filter.hpp: SafetyFilterModel (const), SafetyFilterState (preallocated), safety_filter_step.
#include <cstdint>
#include <stdexcept>
#include <string>

#include "checks.hpp"
#include "dsr/safety_filter.hpp"

namespace dsr::bindings {

namespace {

/// A read-only (rows, cols) NumPy view of memory owned by `owner` (kept alive by the view).
template <typename T>
py::array view(const T* data, py::ssize_t rows, py::ssize_t cols, py::handle owner) {
  py::array a(py::dtype::of<T>(), {rows, cols}, {static_cast<py::ssize_t>(sizeof(T)) * cols,
                                                  static_cast<py::ssize_t>(sizeof(T))}, data, owner);
  py::detail::array_proxy(a.ptr())->flags &= ~py::detail::npy_api::NPY_ARRAY_WRITEABLE_;
  return a;
}

const std::uint8_t* stop_flags(const py::array& a, py::ssize_t batch) {
  const bool byte_dtype = a.dtype().kind() == 'b' || (a.dtype().kind() == 'u' && a.itemsize() == 1);
  if (!byte_dtype) {
    throw py::value_error("stop: expected a bool (or uint8) array of shape (" + std::to_string(batch) +
                          ",), got dtype " + std::string(py::str(a.dtype())));
  }
  if (a.ndim() != 1 || a.shape(0) != batch) {
    throw py::value_error("stop: expected shape (" + std::to_string(batch) + ",), got " + actual_shape(a));
  }
  if (!(a.flags() & py::array::c_style)) throw py::value_error("stop: expected a C-contiguous array");
  return static_cast<const std::uint8_t*>(a.data());
}

}  // namespace

void bind_safety_filter(py::module_& m) {
  py::class_<SafetyFilterModel>(
      m, "SafetyFilterModel",
      "Const model of the safety layer's jerk-limited tracking filter: soft limits (enforced), hard limits (checked\n"
      "on every emitted command), the tracking gains and dt [s]. Limit arrays (n,) [rad, rad/s, rad/s^2, rad/s^3].")
      .def(py::init([](const py::array& q_min, const py::array& q_max, const py::array& v_max, const py::array& a_max,
                       const py::array& j_max, const py::array& hard_q_min, const py::array& hard_q_max,
                       const py::array& hard_v_max, const py::array& hard_a_max, double dt, double kq, double kv,
                       double sqrt_acc_fraction, double stop_kv, double stop_fraction, int bisection_steps) {
             if (q_min.ndim() != 1) throw py::value_error("q_min: expected shape (n,), got " + actual_shape(q_min));
             const py::ssize_t n = q_min.shape(0);
             py::ssize_t unused = -1;
             const double* p[9];
             const py::array* arrays[9] = {&q_min, &q_max, &v_max, &a_max, &j_max,
                                           &hard_q_min, &hard_q_max, &hard_v_max, &hard_a_max};
             const char* names[9] = {"q_min", "q_max", "v_max", "a_max", "j_max",
                                     "hard_q_min", "hard_q_max", "hard_v_max", "hard_a_max"};
             for (int k = 0; k < 9; ++k) p[k] = input(*arrays[k], names[k], {n}, unused);
             SafetyFilterGains gains;
             gains.kq = kq;
             gains.kv = kv;
             gains.sqrt_acc_fraction = sqrt_acc_fraction;
             gains.stop_kv = stop_kv;
             gains.stop_fraction = stop_fraction;
             gains.bisection_steps = bisection_steps;
             try {
               return SafetyFilterModel(n, p[0], p[1], p[2], p[3], p[4], p[5], p[6], p[7], p[8], gains, dt);
             } catch (const std::invalid_argument& e) {
               throw py::value_error(e.what());
             }
           }),
           py::arg("q_min"), py::arg("q_max"), py::arg("v_max"), py::arg("a_max"), py::arg("j_max"),
           py::arg("hard_q_min"), py::arg("hard_q_max"), py::arg("hard_v_max"), py::arg("hard_a_max"),
           py::arg("dt") = 0.001, py::arg("kq") = 20.0, py::arg("kv") = 100.0, py::arg("sqrt_acc_fraction") = 0.5,
           py::arg("stop_kv") = 50.0, py::arg("stop_fraction") = 0.5, py::arg("bisection_steps") = 6)
      .def_property_readonly("num_joints", &SafetyFilterModel::num_joints)
      .def_property_readonly("dt", &SafetyFilterModel::dt);

  py::class_<SafetyFilterState>(
      m, "SafetyFilterState",
      "Preallocated filter state of B robots (arrays (B, n), read-only views into it) and the last tick's hit counts:\n"
      "row_hits (1, 2) [nonfinite_command, stop_ticks] robots; joint_hits (7, n) robots per joint of\n"
      "[position_target_clipped, acceleration_limited, jerk_limited, velocity_braking, position_braking,\n"
      "braking_conflict, limit_violation].")
      .def(py::init([](const SafetyFilterModel& model, py::ssize_t batch) {
             if (batch < 1) throw py::value_error("batch: expected >= 1, got " + std::to_string(batch));
             return SafetyFilterState(model, batch);
           }),
           py::arg("model"), py::arg("batch"))
      .def(
          "reset",
          [](SafetyFilterState& st, const SafetyFilterModel& model, const py::array& q0) {
            if (model.num_joints() != st.num_joints) throw py::value_error("model: joint count differs from the state's");
            py::ssize_t unused = -1;
            const double* p = input(q0, "q0", {st.batch, st.num_joints}, unused);
            py::gil_scoped_release release;
            st.reset(model, p);
          },
          py::arg("model"), py::arg("q0"),
          "At rest at q0 (B, n) [rad]; each row's position limits = the soft ones widened to include q0.")
      .def_readonly("batch", &SafetyFilterState::batch)
      .def_readonly("num_joints", &SafetyFilterState::num_joints)
#define DSR_STATE_VIEW(name)                                                                           \
  .def_property_readonly(#name, [](py::object self) {                                                 \
    const auto& st = self.cast<const SafetyFilterState&>();                                           \
    return view(st.name.data(), st.batch, st.num_joints, self);                                       \
  })
      DSR_STATE_VIEW(q) DSR_STATE_VIEW(v) DSR_STATE_VIEW(a) DSR_STATE_VIEW(qd_prev) DSR_STATE_VIEW(vr_prev)
      DSR_STATE_VIEW(ar_prev) DSR_STATE_VIEW(q_min) DSR_STATE_VIEW(q_max)
#undef DSR_STATE_VIEW
      .def_property_readonly("row_hits",
                             [](py::object self) {
                               const auto& st = self.cast<const SafetyFilterState&>();
                               return view(st.row_hits, 1, kNumRowEvents, self);
                             })
      .def_property_readonly("joint_hits", [](py::object self) {
        const auto& st = self.cast<const SafetyFilterState&>();
        return view(st.joint_hits.data(), kNumJointEvents, st.num_joints, self);
      });

  m.def(
      "safety_filter_step",
      [](const SafetyFilterModel& model, SafetyFilterState& state, const py::object& q_cmd, const py::object& stop,
         py::array& q_out) {
        if (model.num_joints() != state.num_joints) throw py::value_error("state: joint count differs from the model's");
        const py::ssize_t B = state.batch, n = state.num_joints;
        py::ssize_t unused = -1;
        const double* pq = nullptr;
        py::array q_arr;
        if (!q_cmd.is_none()) {
          if (!py::isinstance<py::array>(q_cmd)) throw py::value_error("q_cmd: expected a float64 numpy array or None");
          q_arr = py::reinterpret_borrow<py::array>(q_cmd);
          if (B == 1 && q_arr.ndim() == 1) {
            pq = input(q_arr, "q_cmd", {n}, unused, /*allow_nonfinite=*/true);
          } else {
            pq = input(q_arr, "q_cmd", {B, n}, unused, /*allow_nonfinite=*/true);
          }
        }
        const std::uint8_t* ps = nullptr;
        if (!stop.is_none()) {
          if (!py::isinstance<py::array>(stop)) throw py::value_error("stop: expected a bool numpy array or None");
          ps = stop_flags(py::reinterpret_borrow<py::array>(stop), B);
        }
        double* po = output(q_out, "q_out", {B, n}, unused);
        if (pq != nullptr) check_no_alias(q_arr, "q_cmd", q_out, "q_out");
        py::gil_scoped_release release;
        return safety_filter_step(model, state, pq, ps, po);
      },
      py::arg("model"), py::arg("state"), py::arg("q_cmd"), py::arg("stop"), py::arg("q_out"),
      "One 1 kHz tick: q_cmd (B, n) [rad] (or (n,) when B = 1; NaN/Inf allowed: that robot holds and stops; None:\n"
      "hold), stop (B,) bool or None (smooth stop) -> q_out (B, n) the safe command. Returns the bitmask of this\n"
      "tick's events (bit 0 nonfinite_command, 1 stop_ticks, 2 + k joint event k of state.joint_hits).");
}

}  // namespace dsr::bindings
