#include "dsr/reward.hpp"

#include <cmath>
#include <stdexcept>
#include <string>

#include "dsr/rotation.hpp"

namespace dsr {
namespace {

inline Vec3 load_vec3(const double* p) { return Eigen::Map<const Vec3>(p); }
inline Vec4 load_vec4(const double* p) { return Eigen::Map<const Vec4>(p); }

inline double rotation_distance(const double* q_wxyz, const double* ref_q_wxyz) {
  return geodesic_angle(quat_to_matrix(load_vec4(q_wxyz)), quat_to_matrix(load_vec4(ref_q_wxyz)));
}

// Sum of the Euclidean norms of `count` consecutive 3-vectors.
inline double sum_of_norms(const double* forces, Index count) {
  double sum = 0.0;
  for (Index k = 0; k < count; ++k) sum += load_vec3(forces + 3 * k).norm();
  return sum;
}

void check_field(const char* name, double value) {
  if (!std::isfinite(value) || value < 0.0) {
    throw std::invalid_argument(std::string("RewardParams.") + name + ": must be finite and non-negative, got " +
                                std::to_string(value));
  }
}

}  // namespace

void RewardParams::validate() const {
  check_field("w_obj", w_obj);
  check_field("w_hand", w_hand);
  check_field("w_wrist", w_wrist);
  check_field("w_contact", w_contact);
  check_field("w_penalty", w_penalty);
  check_field("a_p_obj", a_p_obj);
  check_field("a_r_obj", a_r_obj);
  check_field("a_p_hand", a_p_hand);
  check_field("a_p_wrist", a_p_wrist);
  check_field("a_r_wrist", a_r_wrist);
  check_field("a_v", a_v);
  check_field("delta", delta);
}

void teacher_reward(const RewardParams& params, const RewardBatch& batch, std::uint8_t* object_latch, double* total,
                    double* terms) {
  params.validate();
  const Index kh = batch.hand_force_count, ka = batch.arm_force_count, nj = batch.joint_count;
  for (Index i = 0; i < batch.n; ++i) {
    // Latch first, so that the step at which the palm first gets close already earns the object term (t >= t*).
    const double palm_to_center = (load_vec3(batch.palm_pos + 3 * i) - load_vec3(batch.object_center + 3 * i)).norm();
    const bool latched = object_latch[i] != 0 || palm_to_center <= batch.object_radius[i] + params.delta;
    object_latch[i] = latched ? 1 : 0;

    double r_obj = 0.0;
    if (latched) {
      const double d_pos = (load_vec3(batch.object_pos + 3 * i) - load_vec3(batch.ref_object_pos + 3 * i)).norm();
      const double d_rot = rotation_distance(batch.object_quat_wxyz + 4 * i, batch.ref_object_quat_wxyz + 4 * i);
      r_obj = std::exp(-params.a_p_obj * d_pos) + std::exp(-params.a_r_obj * d_rot);
    }

    const double* tips = batch.fingertip_pos + 3 * kRewardFingertips * i;
    const double* ref_tips = batch.ref_fingertip_pos + 3 * kRewardFingertips * i;
    double tip_distance_sum = 0.0;
    for (Index k = 0; k < kRewardFingertips; ++k) {
      tip_distance_sum += (load_vec3(tips + 3 * k) - load_vec3(ref_tips + 3 * k)).norm();
    }
    const double r_hand = std::exp(-params.a_p_hand * (tip_distance_sum / static_cast<double>(kRewardFingertips)));

    const double d_wrist_pos = (load_vec3(batch.wrist_pos + 3 * i) - load_vec3(batch.ref_wrist_pos + 3 * i)).norm();
    const double d_wrist_rot = rotation_distance(batch.wrist_quat_wxyz + 4 * i, batch.ref_wrist_quat_wxyz + 4 * i);
    const double r_wrist = std::exp(-params.a_p_wrist * d_wrist_pos) + std::exp(-params.a_r_wrist * d_wrist_rot);

    const double* contact = batch.contact + kRewardContactSensors * i;
    double r_contact = 0.0;
    for (Index k = 0; k < kRewardContactSensors; ++k) r_contact += contact[k] > kContactActiveThreshold ? 1.0 : 0.0;

    double p_col = 0.0;
    if (kh > 0) p_col -= sum_of_norms(batch.hand_contact_forces + 3 * kh * i, kh);
    if (ka > 0) p_col -= sum_of_norms(batch.arm_contact_forces + 3 * ka * i, ka);

    double p_reg = 0.0;
    if (nj > 0) p_reg = -params.a_v * Eigen::Map<const Eigen::VectorXd>(batch.joint_vel + nj * i, nj).norm();

    double* row = terms + kRewardTermCount * i;
    row[kRewardObject] = r_obj;
    row[kRewardHand] = r_hand;
    row[kRewardWrist] = r_wrist;
    row[kRewardContact] = r_contact;
    row[kRewardCollision] = p_col;
    row[kRewardRegularization] = p_reg;
    total[i] = params.w_obj * r_obj + params.w_hand * r_hand + params.w_wrist * r_wrist +
               params.w_contact * r_contact + params.w_penalty * (p_col + p_reg);
  }
}

}  // namespace dsr
