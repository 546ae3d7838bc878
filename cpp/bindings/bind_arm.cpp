// Bindings of the arm kinematics (dsr/arm_kinematics.hpp): the classes ArmIkSettings and ArmModel.
#include <pybind11/stl.h>

#include <optional>

#include "checks.hpp"
#include "dsr/arm_kinematics.hpp"
#include "dsr/rotation.hpp"

namespace dsr::bindings {

namespace {

Pose pose_from_arrays(const py::array& pos, const py::array& quat, const char* pos_name, const char* quat_name) {
  py::ssize_t unused = -1;
  const double* p = input(pos, pos_name, {3}, unused);
  const double* q = input(quat, quat_name, {4}, unused);
  const Vec4 quat_wxyz = Eigen::Map<const Vec4>(q);
  if (quat_wxyz.norm() < 1e-9) throw py::value_error(std::string(quat_name) + ": quaternion has zero norm");
  return Pose(quat_to_matrix(quat_wxyz), Eigen::Map<const Vec3>(p));
}


py::array_t<double> to_numpy(const ArmVector& v) {
  py::array_t<double> out(kArmJoints);
  std::copy(v.data(), v.data() + kArmJoints, out.mutable_data());
  return out;
}

ArmModel make_model(const py::array& a, const py::array& d, const py::array& alpha, const py::array& q_min,
                    const py::array& q_max, const py::array& flange_dh, const py::array& base_pos,
                    const py::array& base_quat, const py::array& tool_pos, const py::array& tool_quat) {
  py::ssize_t unused = -1;
  const double* pa = input(a, "a", {kArmJoints}, unused);
  const double* pd = input(d, "d", {kArmJoints}, unused);
  const double* palpha = input(alpha, "alpha", {kArmJoints}, unused);
  const double* plo = input(q_min, "q_min", {kArmJoints}, unused);
  const double* phi = input(q_max, "q_max", {kArmJoints}, unused);
  const double* pf = input(flange_dh, "flange_dh", {3}, unused);
  ArmDescription desc;
  for (int i = 0; i < kArmJoints; ++i) {
    if (!(plo[i] < phi[i])) {
      throw py::value_error("q_min, q_max: q_min[" + std::to_string(i) + "] must be < q_max[" + std::to_string(i) + "]");
    }
    desc.joints[i] = DHParameters{pa[i], pd[i], palpha[i]};
    desc.limits[i].q_min = plo[i];
    desc.limits[i].q_max = phi[i];
  }
  desc.flange = DHParameters{pf[0], pf[1], pf[2]};
  return ArmModel(desc, pose_from_arrays(base_pos, base_quat, "base_pos", "base_quat"),
                  pose_from_arrays(tool_pos, tool_quat, "tool_pos", "tool_quat"));
}

}  // namespace

void bind_arm(py::module_& m) {
  py::class_<ArmIkSettings>(m, "ArmIkSettings", "Settings of ArmModel.ik (see dsr/arm_kinematics.hpp).")
      .def(py::init<>())
      .def_readwrite("damping", &ArmIkSettings::damping, "floor of the damping lambda")
      .def_readwrite("error_damping", &ArmIkSettings::error_damping, "weight of |e|^2/2 in lambda^2")
      .def_readwrite("max_iterations", &ArmIkSettings::max_iterations, "cap on the updates per row")
      .def_readwrite("tol_position", &ArmIkSettings::tol_position, "position tolerance [m]")
      .def_readwrite("tol_rotation", &ArmIkSettings::tol_rotation, "rotation tolerance [rad]")
      .def_readwrite("max_step", &ArmIkSettings::max_step, "largest joint step of one update [rad]");

  py::class_<ArmModel>(m, "ArmModel",
                       "Franka arm kinematics (modified DH). All outputs in the world frame; quaternions wxyz.")
      .def(py::init(&make_model), py::arg("a"), py::arg("d"), py::arg("alpha"), py::arg("q_min"), py::arg("q_max"),
           py::arg("flange_dh"), py::arg("base_pos"), py::arg("base_quat"), py::arg("tool_pos"), py::arg("tool_quat"),
           "a, d, alpha, q_min, q_max (7,); flange_dh (3,) [a, d, alpha]; T_base_to_world as base_pos (3,), "
           "base_quat (4,); T_tool_to_flange as tool_pos (3,), tool_quat (4,).")
      .def_property_readonly("q_min", [](const ArmModel& self) { return to_numpy(self.q_min()); })
      .def_property_readonly("q_max", [](const ArmModel& self) { return to_numpy(self.q_max()); })
      .def(
          "fk",
          [](const ArmModel& self, const py::array& q, py::array& tool_pos, py::array& tool_quat,
             std::optional<py::array> flange_pos, std::optional<py::array> flange_quat) {
            py::ssize_t n = -1;
            const double* pq = input(q, "q", {kBatch, kArmJoints}, n);
            double* pp = output(tool_pos, "tool_pos", {kBatch, 3}, n);
            double* pquat = output(tool_quat, "tool_quat", {kBatch, 4}, n);
            double* pfp = flange_pos ? output(*flange_pos, "flange_pos", {kBatch, 3}, n) : nullptr;
            double* pfq = flange_quat ? output(*flange_quat, "flange_quat", {kBatch, 4}, n) : nullptr;
            check_no_alias(q, "q", tool_pos, "tool_pos");
            check_no_alias(q, "q", tool_quat, "tool_quat");
            py::gil_scoped_release release;
            self.fk(pq, pp, pquat, pfp, pfq, n);
          },
          py::arg("q"), py::arg("tool_pos"), py::arg("tool_quat"), py::arg("flange_pos") = py::none(),
          py::arg("flange_quat") = py::none(),
          "q (N, 7) -> tool_pos (N, 3), tool_quat (N, 4) and optionally flange_pos (N, 3), flange_quat (N, 4).")
      .def(
          "jacobian",
          [](const ArmModel& self, const py::array& q, py::array& out) {
            py::ssize_t n = -1;
            const double* pq = input(q, "q", {kBatch, kArmJoints}, n);
            double* pj = output(out, "out", {kBatch, 6, kArmJoints}, n);
            check_no_alias(q, "q", out, "out");
            py::gil_scoped_release release;
            self.jacobian(pq, pj, n);
          },
          py::arg("q"), py::arg("out"), "q (N, 7) -> out (N, 6, 7), rows [linear; angular], world frame.")
      .def(
          "ik",
          [](const ArmModel& self, const py::array& target_pos, const py::array& target_quat, const py::array& q_init,
             const ArmIkSettings& settings, py::array& q, py::array& pos_err, py::array& rot_err,
             py::array& iterations, py::array& converged) {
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
            for (const auto& [in, in_name] : {std::pair<const py::array*, const char*>{&target_pos, "target_pos"},
                                              {&target_quat, "target_quat"}, {&q_init, "q_init"}}) {
              check_no_alias(*in, in_name, q, "q");
              check_no_alias(*in, in_name, pos_err, "pos_err");
              check_no_alias(*in, in_name, rot_err, "rot_err");
              check_no_alias(*in, in_name, iterations, "iterations");
              check_no_alias(*in, in_name, converged, "converged");
            }
            py::gil_scoped_release release;
            self.ik(pp, pquat, pq0, settings, pq, pe, pr, pit, pc, n);
          },
          py::arg("target_pos"), py::arg("target_quat"), py::arg("q_init"), py::arg("settings"), py::arg("q"),
          py::arg("pos_err"), py::arg("rot_err"), py::arg("iterations"), py::arg("converged"),
          "Damped-least-squares IK of the tool frame. target_pos (N, 3), target_quat (N, 4) wxyz, q_init (N, 7) "
          "-> q (N, 7), pos_err (N,), rot_err (N,), iterations (N,) int32, converged (N,) uint8.");
}

}  // namespace dsr::bindings
