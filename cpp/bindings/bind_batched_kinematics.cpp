// Bindings of dsr/batched_kinematics.hpp: the class BatchedKinematics (multi-threaded arm/hand kinematics and the
// task-space control kernel).
#include <pybind11/stl.h>

#include <cmath>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include "checks.hpp"
#include "dsr/batched_kinematics.hpp"

namespace dsr::bindings {

namespace {

constexpr int kF = HandModel::kNumFingers;
constexpr int kJ = HandModel::kNumJoints;

/// int64 actuator columns (count,), each in [0, nu).
void read_columns(const py::array& cols, const char* name, int count, py::ssize_t nu, std::int64_t* out) {
  if (!py::isinstance<py::array_t<std::int64_t>>(cols) || !cols.dtype().is(py::dtype::of<std::int64_t>())) {
    throw py::value_error(std::string(name) + ": expected an int64 array of shape (" + std::to_string(count) +
                          ",), got dtype " + std::string(py::str(cols.dtype())));
  }
  if (cols.ndim() != 1 || cols.shape(0) != count) {
    throw py::value_error(std::string(name) + ": expected shape (" + std::to_string(count) + ",), got " +
                          actual_shape(cols));
  }
  for (int j = 0; j < count; ++j) {
    const std::int64_t c = *static_cast<const std::int64_t*>(cols.data(j));
    if (c < 0 || c >= nu) {
      throw py::value_error(std::string(name) + ": column " + std::to_string(c) + " at " + std::to_string(j) +
                            " is outside [0, nu = " + std::to_string(nu) + ")");
    }
    out[j] = c;
  }
}

void check_outputs_apart(const std::vector<std::pair<const py::array*, const char*>>& inputs,
                         const std::vector<std::pair<const py::array*, const char*>>& outputs) {
  for (const auto& [out, out_name] : outputs) {
    for (const auto& [in, in_name] : inputs) check_no_alias(*in, in_name, *out, out_name);
  }
  for (size_t a = 0; a < outputs.size(); ++a) {
    for (size_t b = a + 1; b < outputs.size(); ++b) {
      check_no_alias(*outputs[a].first, outputs[a].second, *outputs[b].first, outputs[b].second);
    }
  }
}

/// A float64 (N, nq) array whose rows may be strided but whose entries within a row are contiguous (a column
/// slice of a wider state array); finite. Returns the row stride in elements.
const double* strided_rows_input(const py::array& a, const char* name, py::ssize_t& n, py::ssize_t& nq,
                                 py::ssize_t& row_stride) {
  if (!py::isinstance<py::array_t<double>>(a) || a.dtype().kind() != 'f' || a.itemsize() != 8) {
    throw py::value_error(std::string(name) + ": expected a float64 array of shape (N, nq), got dtype " +
                          std::string(py::str(a.dtype())));
  }
  if (a.ndim() != 2 || (n >= 0 && a.shape(0) != n)) {
    throw py::value_error(std::string(name) + ": expected shape (N, nq)" +
                          (n >= 0 ? " with N = " + std::to_string(n) : std::string()) + ", got " + actual_shape(a));
  }
  n = a.shape(0);
  nq = a.shape(1);
  const py::ssize_t s0 = a.strides(0), s1 = a.strides(1);
  if ((nq > 1 && s1 != 8) || s0 % 8 != 0 || (n > 1 && s0 < 8 * nq)) {
    throw py::value_error(std::string(name) + ": rows must be contiguous float64 entries with a forward row "
                          "stride (a column slice of a C-contiguous array); use numpy.ascontiguousarray");
  }
  row_stride = n > 1 ? s0 / 8 : nq;
  const double* p = static_cast<const double*>(a.data());
  for (py::ssize_t i = 0; i < n; ++i) {
    for (py::ssize_t j = 0; j < nq; ++j) {
      if (!std::isfinite(p[row_stride * i + j])) {
        throw py::value_error(std::string(name) + ": contains a non-finite value (NaN or inf) at row " +
                              std::to_string(i) + ", column " + std::to_string(j));
      }
    }
  }
  return p;
}

}  // namespace

void bind_batched_kinematics(py::module_& m) {
  py::class_<BatchedKinematics>(
      m, "BatchedKinematics",
      "Arm and hand kinematics split across a persistent thread pool (num_threads, the caller included), "
      "bit-identical to ArmModel / HandModel; and the task-space control kernel.")
      .def(py::init([](const ArmModel& arm, const HandModel& hand, int num_threads) {
             if (num_threads < 1 || num_threads > 256) {
               throw py::value_error("num_threads: expected an integer in [1, 256], got " +
                                     std::to_string(num_threads));
             }
             return new BatchedKinematics(arm, hand, num_threads);
           }),
           py::arg("arm"), py::arg("hand"), py::arg("num_threads"))
      .def_property_readonly("num_threads", &BatchedKinematics::num_threads)
      .def(
          "arm_fk",
          [](BatchedKinematics& self, const py::array& q, py::array& tool_pos, py::array& tool_quat) {
            py::ssize_t n = -1;
            const double* pq = input(q, "q", {kBatch, kArmJoints}, n);
            double* pp = output(tool_pos, "tool_pos", {kBatch, 3}, n);
            double* pquat = output(tool_quat, "tool_quat", {kBatch, 4}, n);
            check_outputs_apart({{&q, "q"}}, {{&tool_pos, "tool_pos"}, {&tool_quat, "tool_quat"}});
            py::gil_scoped_release release;
            self.arm_fk(pq, pp, pquat, n);
          },
          py::arg("q"), py::arg("tool_pos"), py::arg("tool_quat"),
          "q (N, 7) [rad] -> tool_pos (N, 3) [m], tool_quat (N, 4) wxyz, in the world.")
      .def(
          "arm_ik",
          [](BatchedKinematics& self, const py::array& target_pos, const py::array& target_quat,
             const py::array& q_init, const ArmIkSettings& settings, py::array& q, py::array& pos_err,
             py::array& rot_err, py::array& iterations, py::array& converged) {
            check_ik_settings(settings);
            py::ssize_t n = -1;
            const double* pp = input(target_pos, "target_pos", {kBatch, 3}, n);
            const double* pquat = input(target_quat, "target_quat", {kBatch, 4}, n);
            const double* pq0 = input(q_init, "q_init", {kBatch, kArmJoints}, n);
            check_nonzero_quaternions(pquat, n, "target_quat");
            double* pq = output(q, "q", {kBatch, kArmJoints}, n);
            double* pe = output(pos_err, "pos_err", {kBatch}, n);
            double* pr = output(rot_err, "rot_err", {kBatch}, n);
            auto* pit = output_as<std::int32_t>(iterations, "iterations", {kBatch}, n);
            auto* pc = output_as<std::uint8_t>(converged, "converged", {kBatch}, n);
            check_outputs_apart({{&target_pos, "target_pos"}, {&target_quat, "target_quat"}, {&q_init, "q_init"}},
                                {{&q, "q"}, {&pos_err, "pos_err"}, {&rot_err, "rot_err"},
                                 {&iterations, "iterations"}, {&converged, "converged"}});
            py::gil_scoped_release release;
            self.arm_ik(pp, pquat, pq0, settings, pq, pe, pr, pit, pc, n);
          },
          py::arg("target_pos"), py::arg("target_quat"), py::arg("q_init"), py::arg("settings"), py::arg("q"),
          py::arg("pos_err"), py::arg("rot_err"), py::arg("iterations"), py::arg("converged"),
          "ArmModel.ik over the pool: target_pos (N, 3), target_quat (N, 4) wxyz, q_init (N, 7) -> q (N, 7), "
          "pos_err (N,), rot_err (N,), iterations (N,) int32, converged (N,) uint8.")
      .def(
          "hand_fk",
          [](BatchedKinematics& self, const py::array& q, py::array& out) {
            py::ssize_t n = -1;
            const double* pq = input(q, "q", {kBatch, kJ}, n);
            double* po = output(out, "out", {kBatch, kF, 3}, n);
            check_outputs_apart({{&q, "q"}}, {{&out, "out"}});
            py::gil_scoped_release release;
            self.hand_fk(pq, po, n);
          },
          py::arg("q"), py::arg("out"), "q (N, 16) [rad] -> out (N, 4, 3) fingertips in the wrist frame [m].")
      .def(
          "hand_ik",
          [](BatchedKinematics& self, const py::array& tips_wrist, py::array& q_out, py::array& reach_error_out) {
            py::ssize_t n = -1;
            const double* pt = input(tips_wrist, "tips_wrist", {kBatch, kF, 3}, n);
            double* pq = output(q_out, "q_out", {kBatch, kJ}, n);
            double* pe = output(reach_error_out, "reach_error_out", {kBatch, kF}, n);
            check_outputs_apart({{&tips_wrist, "tips_wrist"}},
                                {{&q_out, "q_out"}, {&reach_error_out, "reach_error_out"}});
            py::gil_scoped_release release;
            self.hand_ik(pt, pq, pe, n);
          },
          py::arg("tips_wrist"), py::arg("q_out"), py::arg("reach_error_out"),
          "tips_wrist (N, 4, 3) [m] -> q_out (N, 16), reach_error_out (N, 4) [m].")
      .def(
          "proprioception",
          [](BatchedKinematics& self, const py::array& qpos, const py::array& arm_qpos, const py::array& hand_qpos,
             const py::array& palm_in_wrist, std::optional<py::array> ref_wrist_quat, py::array& q_arm,
             py::array& q_hand, py::array& wrist_pos, py::array& wrist_quat, py::array& R_wrist_to_world,
             py::array& wrist_rot6d, py::array& tips_world, py::array& palm_world,
             std::optional<py::array> wrist_angle_error) {
            py::ssize_t n = -1, nq = 0, stride = 0, unused = -1;
            const double* pq = strided_rows_input(qpos, "qpos", n, nq, stride);
            ProprioceptionLayout layout;
            layout.nq = nq;
            read_columns(arm_qpos, "arm_qpos", kArmJoints, nq, layout.arm_qpos);
            read_columns(hand_qpos, "hand_qpos", kJ, nq, layout.hand_qpos);
            layout.palm_in_wrist = Eigen::Map<const Vec3>(input(palm_in_wrist, "palm_in_wrist", {3}, unused));
            const double* pref = nullptr;
            if (ref_wrist_quat) {
              pref = input(*ref_wrist_quat, "ref_wrist_quat", {kBatch, 4}, n);
              check_nonzero_quaternions(pref, n, "ref_wrist_quat");
            }
            ProprioceptionOutputs out;
            out.q_arm = output(q_arm, "q_arm", {kBatch, kArmJoints}, n);
            out.q_hand = output(q_hand, "q_hand", {kBatch, kJ}, n);
            out.wrist_pos = output(wrist_pos, "wrist_pos", {kBatch, 3}, n);
            out.wrist_quat = output(wrist_quat, "wrist_quat", {kBatch, 4}, n);
            out.R_wrist_to_world = output(R_wrist_to_world, "R_wrist_to_world", {kBatch, 3, 3}, n);
            out.wrist_rot6d = output(wrist_rot6d, "wrist_rot6d", {kBatch, 6}, n);
            out.tips_world = output(tips_world, "tips_world", {kBatch, kF, 3}, n);
            out.palm_world = output(palm_world, "palm_world", {kBatch, 3}, n);
            if (wrist_angle_error) out.wrist_angle_error = output(*wrist_angle_error, "wrist_angle_error", {kBatch}, n);
            std::vector<std::pair<const py::array*, const char*>> ins{{&qpos, "qpos"}};
            if (ref_wrist_quat) ins.emplace_back(&*ref_wrist_quat, "ref_wrist_quat");
            std::vector<std::pair<const py::array*, const char*>> outs{
                {&q_arm, "q_arm"}, {&q_hand, "q_hand"}, {&wrist_pos, "wrist_pos"}, {&wrist_quat, "wrist_quat"},
                {&R_wrist_to_world, "R_wrist_to_world"}, {&wrist_rot6d, "wrist_rot6d"},
                {&tips_world, "tips_world"}, {&palm_world, "palm_world"}};
            if (wrist_angle_error) outs.emplace_back(&*wrist_angle_error, "wrist_angle_error");
            check_outputs_apart(ins, outs);
            py::gil_scoped_release release;
            self.proprioception(pq, stride, layout, pref, out, n);
          },
          py::arg("qpos"), py::arg("arm_qpos"), py::arg("hand_qpos"), py::arg("palm_in_wrist"),
          py::arg("ref_wrist_quat"), py::arg("q_arm"), py::arg("q_hand"), py::arg("wrist_pos"),
          py::arg("wrist_quat"), py::arg("R_wrist_to_world"), py::arg("wrist_rot6d"), py::arg("tips_world"),
          py::arg("palm_world"), py::arg("wrist_angle_error") = py::none(),
          "qpos (N, nq) (rows may be strided), arm_qpos (7,), hand_qpos (16,) int64 addresses, palm_in_wrist (3,), "
          "ref_wrist_quat (N, 4) or None -> q_arm (N, 7), q_hand (N, 16), wrist_pos (N, 3), wrist_quat (N, 4), "
          "R_wrist_to_world (N, 3, 3), wrist_rot6d (N, 6), tips_world (N, 4, 3), palm_world (N, 3) in the world, "
          "optional wrist_angle_error (N,) to the reference [rad].")
      .def(
          "task_space_controls",
          [](BatchedKinematics& self, const py::array& positions, const py::array& quats, const py::array& q_init,
             const ArmIkSettings& settings, bool solve_hand, const py::array& arm_cols, const py::array& hand_cols,
             py::array& ctrl, py::array& q_last, std::optional<py::array> max_pos_err,
             std::optional<py::array> max_rot_err) {
            check_ik_settings(settings);
            if (positions.ndim() != 3 || positions.shape(1) < 1) {
              throw py::value_error("positions: expected shape (N, S, " + std::to_string(kTaskPositionDim) +
                                    ") with S >= 1, got " + actual_shape(positions));
            }
            if (ctrl.ndim() != 3) throw py::value_error("ctrl: expected shape (N, S, nu), got " + actual_shape(ctrl));
            const py::ssize_t S = positions.shape(1), nu = ctrl.shape(2);
            py::ssize_t n = -1;
            const double* pp = input(positions, "positions", {kBatch, S, kTaskPositionDim}, n);
            const double* pquat = input(quats, "quats", {kBatch, S, 4}, n);
            const double* pq0 = input(q_init, "q_init", {kBatch, kArmJoints}, n);
            check_nonzero_quaternions(pquat, n * S, "quats");
            double* pc = output(ctrl, "ctrl", {kBatch, S, nu}, n);
            double* pl = output(q_last, "q_last", {kBatch, kArmJoints}, n);
            double* pe = max_pos_err ? output(*max_pos_err, "max_pos_err", {kBatch}, n) : nullptr;
            double* pr = max_rot_err ? output(*max_rot_err, "max_rot_err", {kBatch}, n) : nullptr;
            ControlLayout layout;
            layout.nu = nu;
            read_columns(arm_cols, "arm_cols", kArmJoints, nu, layout.arm_cols);
            read_columns(hand_cols, "hand_cols", kJ, nu, layout.hand_cols);
            std::vector<bool> used(static_cast<size_t>(nu), false);
            for (int j = 0; j < kArmJoints + (solve_hand ? kJ : 0); ++j) {
              const auto c = static_cast<size_t>(j < kArmJoints ? layout.arm_cols[j] : layout.hand_cols[j - kArmJoints]);
              if (used[c]) throw py::value_error("arm_cols, hand_cols: column " + std::to_string(c) + " appears twice");
              used[c] = true;
            }
            std::vector<std::pair<const py::array*, const char*>> outs{{&ctrl, "ctrl"}, {&q_last, "q_last"}};
            if (max_pos_err) outs.emplace_back(&*max_pos_err, "max_pos_err");
            if (max_rot_err) outs.emplace_back(&*max_rot_err, "max_rot_err");
            check_outputs_apart({{&positions, "positions"}, {&quats, "quats"}, {&q_init, "q_init"}}, outs);
            py::gil_scoped_release release;
            self.task_space_controls(pp, pquat, pq0, settings, solve_hand, layout, pc, pl, pe, pr, n,
                                     static_cast<int>(S));
          },
          py::arg("positions"), py::arg("quats"), py::arg("q_init"), py::arg("settings"), py::arg("solve_hand"),
          py::arg("arm_cols"), py::arg("hand_cols"), py::arg("ctrl"), py::arg("q_last"),
          py::arg("max_pos_err") = py::none(), py::arg("max_rot_err") = py::none(),
          "positions (N, S, 15) [wrist pos (world), 4 fingertips (wrist frame)], quats (N, S, 4) wxyz wrist "
          "targets, q_init (N, 7) warm start -> per substep arm IK (warm-started from the previous substep) and, "
          "with solve_hand, hand IK, written into ctrl (N, S, nu) at arm_cols (7,) / hand_cols (16,) int64; "
          "q_last (N, 7) the last substep's arm joints; optional max_pos_err, max_rot_err (N,) over the substeps.");
}

}  // namespace dsr::bindings
