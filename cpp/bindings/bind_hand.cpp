// Bindings of the hand kinematics: HandModel built from packed NumPy arrays (or the compiled-in description).
#include "checks.hpp"
#include "dsr/default_description.hpp"
#include "dsr/hand_kinematics.hpp"

namespace dsr::bindings {

namespace {

constexpr int kF = HandModel::kNumFingers;
constexpr int kJ = HandModel::kNumJoints;
constexpr int kPerFinger = HandModel::kJointsPerFinger;

void unpack_pose(const double* p, PoseDescription& pose) {
  for (int k = 0; k < 3; ++k) pose.pos[k] = p[k];
  for (int k = 0; k < 4; ++k) pose.quat_wxyz[k] = p[3 + k];
}

void pack_pose(const PoseDescription& pose, double* p) {
  for (int k = 0; k < 3; ++k) p[k] = pose.pos[k];
  for (int k = 0; k < 4; ++k) p[3 + k] = pose.quat_wxyz[k];
}

HandModel make_model(const py::array& base_pose, const py::array& joint_pos, const py::array& joint_axis,
                     const py::array& q_min, const py::array& q_max, const py::array& tip,
                     const py::array& T_hand_to_flange) {
  py::ssize_t unused = -1;
  const double* pb = input(base_pose, "base_pose", {kF, 7}, unused);
  const double* pp = input(joint_pos, "joint_pos", {kJ, 3}, unused);
  const double* pa = input(joint_axis, "joint_axis", {kJ, 3}, unused);
  const double* plo = input(q_min, "q_min", {kJ}, unused);
  const double* phi = input(q_max, "q_max", {kJ}, unused);
  const double* pt = input(tip, "tip", {kF, 3}, unused);
  const double* pm = input(T_hand_to_flange, "T_hand_to_flange", {7}, unused);
  HandDescription d;
  for (int f = 0; f < kF; ++f) {
    FingerDescription& fd = d.fingers[f];
    unpack_pose(pb + 7 * f, fd.T_base_to_root);
    for (int k = 0; k < 3; ++k) fd.tip[k] = pt[3 * f + k];
    for (int j = 0; j < kPerFinger; ++j) {
      const int i = kPerFinger * f + j;
      for (int k = 0; k < 3; ++k) {
        fd.joints[j].pos[k] = pp[3 * i + k];
        fd.joints[j].axis[k] = pa[3 * i + k];
      }
      fd.joints[j].q_min = plo[i];
      fd.joints[j].q_max = phi[i];
    }
  }
  unpack_pose(pm, d.T_hand_to_flange);
  return HandModel(d);  // std::invalid_argument becomes ValueError
}

py::dict description_arrays(const HandModel& model) {
  const HandDescription& d = model.description();
  py::array_t<double> base({kF, 7}), pos({kJ, 3}), axis({kJ, 3}), lo(kJ), hi(kJ), tip({kF, 3}), mount(7);
  for (int f = 0; f < kF; ++f) {
    const FingerDescription& fd = d.fingers[f];
    pack_pose(fd.T_base_to_root, base.mutable_data(f, 0));
    for (int k = 0; k < 3; ++k) tip.mutable_at(f, k) = fd.tip[k];
    for (int j = 0; j < kPerFinger; ++j) {
      const int i = kPerFinger * f + j;
      for (int k = 0; k < 3; ++k) {
        pos.mutable_at(i, k) = fd.joints[j].pos[k];
        axis.mutable_at(i, k) = fd.joints[j].axis[k];
      }
      lo.mutable_at(i) = fd.joints[j].q_min;
      hi.mutable_at(i) = fd.joints[j].q_max;
    }
  }
  pack_pose(d.T_hand_to_flange, mount.mutable_data());
  py::dict out;
  out["base_pose"] = base;
  out["joint_pos"] = pos;
  out["joint_axis"] = axis;
  out["q_min"] = lo;
  out["q_max"] = hi;
  out["tip"] = tip;
  out["T_hand_to_flange"] = mount;
  return out;
}

}  // namespace

void bind_hand(py::module_& m) {
  py::class_<HandModel>(m, "HandModel",
                        "Const hand kinematic model (16 joints: thumb, index, middle, ring; wrist frame).\n\n"
                        "Packing: base_pose (4, 7) = per finger the joint-0 body pose in the wrist frame\n"
                        "[x, y, z, qw, qx, qy, qz]; joint_pos, joint_axis (16, 3) = per joint its body offset in\n"
                        "the previous body's frame and its axis; q_min, q_max (16,); tip (4, 3) = fingertip point\n"
                        "in the last body's frame; T_hand_to_flange (7,) = [x, y, z, qw, qx, qy, qz].")
      .def(py::init(&make_model), py::arg("base_pose"), py::arg("joint_pos"), py::arg("joint_axis"),
           py::arg("q_min"), py::arg("q_max"), py::arg("tip"), py::arg("T_hand_to_flange"))
      .def_static(
          "compiled_default", []() { return HandModel(default_hand_description()); },
          "The model of the description compiled in by CMake.")
      .def(
          "fk",
          [](const HandModel& model, const py::array& q, py::array& out) {
            py::ssize_t n = -1;
            const double* pq = input(q, "q", {kBatch, kJ}, n);
            double* po = output(out, "out", {kBatch, kF, 3}, n);
            check_no_alias(q, "q", out, "out");
            py::gil_scoped_release release;
            model.forward(pq, po, n);
          },
          py::arg("q"), py::arg("out"), "q (N, 16) [rad] -> out (N, 4, 3) fingertips in the wrist frame [m].")
      .def(
          "ik",
          [](const HandModel& model, const py::array& tips_wrist, py::array& q_out, py::array& reach_error_out) {
            py::ssize_t n = -1;
            const double* pt = input(tips_wrist, "tips_wrist", {kBatch, kF, 3}, n);
            double* pq = output(q_out, "q_out", {kBatch, kJ}, n);
            double* pe = output(reach_error_out, "reach_error_out", {kBatch, kF}, n);
            check_no_alias(tips_wrist, "tips_wrist", q_out, "q_out");
            check_no_alias(tips_wrist, "tips_wrist", reach_error_out, "reach_error_out");
            check_no_alias(q_out, "q_out", reach_error_out, "reach_error_out");
            py::gil_scoped_release release;
            model.inverse(pt, pq, pe, n);
          },
          py::arg("tips_wrist"), py::arg("q_out"), py::arg("reach_error_out"),
          "tips_wrist (N, 4, 3) [m] -> q_out (N, 16) within limits, reach_error_out (N, 4) = |FK(q) - target|.")
      .def_property_readonly("q_min", [](const HandModel& m) { return py::array_t<double>(kJ, m.q_min().data()); })
      .def_property_readonly("q_max", [](const HandModel& m) { return py::array_t<double>(kJ, m.q_max().data()); })
      .def_property_readonly("thumb_polar_angle", &HandModel::thumb_polar_angle,
                             "psi0 [rad] of the thumb rule: atan2(z, y) of the tip in the thj0 link frame.")
      .def("description_arrays", &description_arrays, "The model's description in the constructor's packing.");
}

}  // namespace dsr::bindings
