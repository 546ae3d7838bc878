// Teacher reward binding: RewardParams (validated on construction, read-only) and teacher_reward(...).
#include <cstdint>
#include <utility>

#include "checks.hpp"
#include "dsr/reward.hpp"

namespace dsr::bindings {

namespace {

// The runtime width K of an (N, K, 3) or (N, K) argument, read before the shape check so that the check can
// name the whole expected shape; an array of the wrong rank gets a clear error here.
py::ssize_t runtime_width(const py::array& a, const char* name, py::ssize_t ndim, const char* expected) {
  if (a.ndim() != ndim) {
    throw py::value_error(std::string(name) + ": expected shape " + expected + ", got " + actual_shape(a));
  }
  return a.shape(1);
}


void check_non_negative(const double* x, py::ssize_t n, const char* name) {
  for (py::ssize_t i = 0; i < n; ++i) {
    if (x[i] < 0.0) throw py::value_error(std::string(name) + ": must be non-negative, got a negative value at row " +
                                          std::to_string(i));
  }
}

}  // namespace

void bind_reward(py::module_& m) {
  py::class_<RewardParams>(m, "RewardParams",
                           "Teacher reward weights and scales (paper Table 5 defaults); validated, read-only.")
      .def(py::init([](double w_obj, double w_hand, double w_wrist, double w_contact, double w_penalty,
                       double a_p_obj, double a_r_obj, double a_p_hand, double a_p_wrist, double a_r_wrist,
                       double a_v, double delta) {
             RewardParams p;
             p.w_obj = w_obj;
             p.w_hand = w_hand;
             p.w_wrist = w_wrist;
             p.w_contact = w_contact;
             p.w_penalty = w_penalty;
             p.a_p_obj = a_p_obj;
             p.a_r_obj = a_r_obj;
             p.a_p_hand = a_p_hand;
             p.a_p_wrist = a_p_wrist;
             p.a_r_wrist = a_r_wrist;
             p.a_v = a_v;
             p.delta = delta;
             p.validate();  // std::invalid_argument -> ValueError
             return p;
           }),
           py::kw_only(), py::arg("w_obj") = 20.0, py::arg("w_hand") = 5.0, py::arg("w_wrist") = 2.0,
           py::arg("w_contact") = 1.0, py::arg("w_penalty") = 0.1, py::arg("a_p_obj") = 40.0,
           py::arg("a_r_obj") = 0.5, py::arg("a_p_hand") = 10.0, py::arg("a_p_wrist") = 20.0,
           py::arg("a_r_wrist") = 2.0, py::arg("a_v") = 0.3, py::arg("delta") = 0.10)
      .def_readonly("w_obj", &RewardParams::w_obj)
      .def_readonly("w_hand", &RewardParams::w_hand)
      .def_readonly("w_wrist", &RewardParams::w_wrist)
      .def_readonly("w_contact", &RewardParams::w_contact)
      .def_readonly("w_penalty", &RewardParams::w_penalty)
      .def_readonly("a_p_obj", &RewardParams::a_p_obj)
      .def_readonly("a_r_obj", &RewardParams::a_r_obj)
      .def_readonly("a_p_hand", &RewardParams::a_p_hand)
      .def_readonly("a_p_wrist", &RewardParams::a_p_wrist)
      .def_readonly("a_r_wrist", &RewardParams::a_r_wrist)
      .def_readonly("a_v", &RewardParams::a_v)
      .def_readonly("delta", &RewardParams::delta);

  m.attr("REWARD_TERM_COUNT") = static_cast<int>(kRewardTermCount);
  m.attr("REWARD_CONTACT_THRESHOLD") = kContactActiveThreshold;

  m.def(
      "teacher_reward",
      [](const RewardParams& params, const py::array& object_pos, const py::array& object_quat_wxyz,
         const py::array& ref_object_pos, const py::array& ref_object_quat_wxyz, const py::array& fingertip_pos,
         const py::array& ref_fingertip_pos, const py::array& wrist_pos, const py::array& wrist_quat_wxyz,
         const py::array& ref_wrist_pos, const py::array& ref_wrist_quat_wxyz, const py::array& palm_pos,
         const py::array& object_center, const py::array& object_radius, const py::array& contact,
         const py::array& hand_contact_forces, const py::array& arm_contact_forces, const py::array& joint_vel,
         py::array& latch, py::array& total, py::array& terms) {
        py::ssize_t n = -1;
        RewardBatch b;
        b.object_pos = input(object_pos, "object_pos", {kBatch, 3}, n);
        b.object_quat_wxyz = input(object_quat_wxyz, "object_quat_wxyz", {kBatch, 4}, n);
        b.ref_object_pos = input(ref_object_pos, "ref_object_pos", {kBatch, 3}, n);
        b.ref_object_quat_wxyz = input(ref_object_quat_wxyz, "ref_object_quat_wxyz", {kBatch, 4}, n);
        b.fingertip_pos = input(fingertip_pos, "fingertip_pos", {kBatch, kRewardFingertips, 3}, n);
        b.ref_fingertip_pos = input(ref_fingertip_pos, "ref_fingertip_pos", {kBatch, kRewardFingertips, 3}, n);
        b.wrist_pos = input(wrist_pos, "wrist_pos", {kBatch, 3}, n);
        b.wrist_quat_wxyz = input(wrist_quat_wxyz, "wrist_quat_wxyz", {kBatch, 4}, n);
        b.ref_wrist_pos = input(ref_wrist_pos, "ref_wrist_pos", {kBatch, 3}, n);
        b.ref_wrist_quat_wxyz = input(ref_wrist_quat_wxyz, "ref_wrist_quat_wxyz", {kBatch, 4}, n);
        b.palm_pos = input(palm_pos, "palm_pos", {kBatch, 3}, n);
        b.object_center = input(object_center, "object_center", {kBatch, 3}, n);
        b.object_radius = input(object_radius, "object_radius", {kBatch}, n);
        b.contact = input(contact, "contact", {kBatch, kRewardContactSensors}, n);
        const py::ssize_t kh = runtime_width(hand_contact_forces, "hand_contact_forces", 3, "(N, Kh, 3)");
        b.hand_contact_forces = input(hand_contact_forces, "hand_contact_forces", {kBatch, kh, 3}, n);
        const py::ssize_t ka = runtime_width(arm_contact_forces, "arm_contact_forces", 3, "(N, Ka, 3)");
        b.arm_contact_forces = input(arm_contact_forces, "arm_contact_forces", {kBatch, ka, 3}, n);
        const py::ssize_t nj = runtime_width(joint_vel, "joint_vel", 2, "(N, J)");
        b.joint_vel = input(joint_vel, "joint_vel", {kBatch, nj}, n);
        std::uint8_t* platch = output_as<std::uint8_t>(latch, "latch", {kBatch}, n);
        double* ptotal = output(total, "total", {kBatch}, n);
        double* pterms = output(terms, "terms", {kBatch, kRewardTermCount}, n);

        check_nonzero_quaternions(b.object_quat_wxyz, n, "object_quat_wxyz");
        check_nonzero_quaternions(b.ref_object_quat_wxyz, n, "ref_object_quat_wxyz");
        check_nonzero_quaternions(b.wrist_quat_wxyz, n, "wrist_quat_wxyz");
        check_nonzero_quaternions(b.ref_wrist_quat_wxyz, n, "ref_wrist_quat_wxyz");
        check_non_negative(b.object_radius, n, "object_radius");

        const std::pair<const py::array*, const char*> inputs[] = {
            {&object_pos, "object_pos"}, {&object_quat_wxyz, "object_quat_wxyz"},
            {&ref_object_pos, "ref_object_pos"}, {&ref_object_quat_wxyz, "ref_object_quat_wxyz"},
            {&fingertip_pos, "fingertip_pos"}, {&ref_fingertip_pos, "ref_fingertip_pos"},
            {&wrist_pos, "wrist_pos"}, {&wrist_quat_wxyz, "wrist_quat_wxyz"},
            {&ref_wrist_pos, "ref_wrist_pos"}, {&ref_wrist_quat_wxyz, "ref_wrist_quat_wxyz"},
            {&palm_pos, "palm_pos"}, {&object_center, "object_center"},
            {&object_radius, "object_radius"}, {&contact, "contact"},
            {&hand_contact_forces, "hand_contact_forces"}, {&arm_contact_forces, "arm_contact_forces"},
            {&joint_vel, "joint_vel"}};
        for (const auto& [array, name] : inputs) {
          if (array->nbytes() == 0) continue;  // an empty (N, 0, 3) array owns no memory to alias
          check_no_alias(*array, name, latch, "latch");
          check_no_alias(*array, name, total, "total");
          check_no_alias(*array, name, terms, "terms");
        }
        check_no_alias(total, "total", terms, "terms");
        check_no_alias(latch, "latch", total, "total");
        check_no_alias(latch, "latch", terms, "terms");

        b.n = n;
        b.hand_force_count = kh;
        b.arm_force_count = ka;
        b.joint_count = nj;
        py::gil_scoped_release release;
        teacher_reward(params, b, platch, ptotal, pterms);
      },
      py::arg("params"), py::arg("object_pos"), py::arg("object_quat_wxyz"), py::arg("ref_object_pos"),
      py::arg("ref_object_quat_wxyz"), py::arg("fingertip_pos"), py::arg("ref_fingertip_pos"), py::arg("wrist_pos"),
      py::arg("wrist_quat_wxyz"), py::arg("ref_wrist_pos"), py::arg("ref_wrist_quat_wxyz"), py::arg("palm_pos"),
      py::arg("object_center"), py::arg("object_radius"), py::arg("contact"), py::arg("hand_contact_forces"),
      py::arg("arm_contact_forces"), py::arg("joint_vel"), py::arg("latch"), py::arg("total"), py::arg("terms"),
      "Teacher reward of N environments (world frame; see dsr/reward.hpp). Inputs: object_pos (N, 3), "
      "object_quat_wxyz (N, 4), ref_object_pos (N, 3), ref_object_quat_wxyz (N, 4), fingertip_pos (N, 4, 3), "
      "ref_fingertip_pos (N, 4, 3), wrist_pos (N, 3), wrist_quat_wxyz (N, 4), ref_wrist_pos (N, 3), "
      "ref_wrist_quat_wxyz (N, 4), palm_pos (N, 3), object_center (N, 3), object_radius (N,), contact (N, 11), "
      "hand_contact_forces (N, Kh, 3), arm_contact_forces (N, Ka, 3), joint_vel (N, J). In/out: latch (N,) uint8. "
      "Outputs: total (N,), terms (N, 6) = [r_obj, r_hand, r_wrist, r_contact, p_col, p_reg], unweighted.");
}

}  // namespace dsr::bindings
