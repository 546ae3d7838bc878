/// @file reward.hpp
/// @brief Batched teacher reward of the refinement policy (paper App. C.1, defaults of Table 5).
///
///   r = w_obj r_obj + w_hand r_hand + w_wrist r_wrist + w_contact r_contact + w_penalty (p_col + p_reg)
///
///   r_obj     = latched * [exp(-a_p^o d_p(o, o_hat)) + exp(-a_r^o d_r(o, o_hat))]         in [0, 2]
///   r_hand    = exp(-a_p^h d_p(h, h_hat)),  d_p = mean over the 4 tips of |h_k - h_hat_k|  in (0, 1]
///   r_wrist   = exp(-a_p^w d_p(w, w_hat)) + exp(-a_r^w d_r(w, w_hat))                     in (0, 2]
///   r_contact = number of contact sensors with b > 0.5                                     in {0..11}
///   p_col     = -sum_i |f_i| over hand (non-fingertip) sensors - sum_j |f_j| over arm segments  <= 0
///   p_reg     = -a_v |qdot|_2                                                              <= 0
///
/// d_p is the Euclidean distance (m), d_r the geodesic angle (rad, in [0, pi]) between the two orientations.
/// The object term is gated by a per-environment latch: it switches on at the first step where the palm is within
/// R + delta of the object centre and stays on until the caller clears the latch at the next episode start.
/// All inputs are in the world frame; quaternions are [w, x, y, z] and need not be normalized.
#pragma once

#include <cstdint>

#include "dsr/types.hpp"

namespace dsr {

/// Number of fingertips tracked by r_hand (thumb, index, middle, ring).
constexpr Index kRewardFingertips = 4;
/// Number of binary contact sensors on the hand counted by r_contact.
constexpr Index kRewardContactSensors = 11;
/// A contact sensor reading above this value counts as active (readings are 0/1 floats).
constexpr double kContactActiveThreshold = 0.5;

/// Columns of the (N, 6) terms output, all unweighted.
enum RewardTerm : Index {
  kRewardObject = 0,   ///< r_obj
  kRewardHand = 1,     ///< r_hand
  kRewardWrist = 2,    ///< r_wrist
  kRewardContact = 3,  ///< r_contact
  kRewardCollision = 4,  ///< p_col
  kRewardRegularization = 5,  ///< p_reg (already scaled by a_v)
  kRewardTermCount = 6,
};

/// Weights and scaling coefficients of the teacher reward; the defaults are the paper's Table 5.
/// Every field must be finite and non-negative (validate()).
struct RewardParams {
  double w_obj = 20.0;       ///< weight of r_obj
  double w_hand = 5.0;       ///< weight of r_hand
  double w_wrist = 2.0;      ///< weight of r_wrist
  double w_contact = 1.0;    ///< weight of r_contact
  double w_penalty = 0.1;    ///< weight of p_col + p_reg
  double a_p_obj = 40.0;     ///< object position scale (1/m)
  double a_r_obj = 0.5;      ///< object rotation scale (1/rad)
  double a_p_hand = 10.0;    ///< fingertip position scale (1/m)
  double a_p_wrist = 20.0;   ///< wrist position scale (1/m)
  double a_r_wrist = 2.0;    ///< wrist rotation scale (1/rad)
  double a_v = 0.3;          ///< joint velocity penalty scale (s/rad)
  double delta = 0.10;       ///< palm proximity margin beyond the bounding-sphere radius (m)

  /// Throws std::invalid_argument naming the first field that is NaN, infinite or negative.
  void validate() const;
};

/// One batch of reward inputs: N environments, world frame, float64 row-major contiguous arrays.
/// Array widths hand_force_count (Kh), arm_force_count (Ka) and joint_count (J) are runtime and may be 0
/// (the matching pointer may then be null).
struct RewardBatch {
  Index n = 0;                 ///< N, number of environments
  Index hand_force_count = 0;  ///< Kh, contact sensors on non-fingertip hand links
  Index arm_force_count = 0;   ///< Ka, arm body segments with contact forces
  Index joint_count = 0;       ///< J, joint velocities entering p_reg

  const double* object_pos = nullptr;              ///< (N, 3) object position, m
  const double* object_quat_wxyz = nullptr;        ///< (N, 4) object orientation
  const double* ref_object_pos = nullptr;          ///< (N, 3) reference object position, m
  const double* ref_object_quat_wxyz = nullptr;    ///< (N, 4) reference object orientation
  const double* fingertip_pos = nullptr;           ///< (N, 4, 3) fingertip positions, m
  const double* ref_fingertip_pos = nullptr;       ///< (N, 4, 3) reference fingertip positions, m
  const double* wrist_pos = nullptr;               ///< (N, 3) wrist position, m
  const double* wrist_quat_wxyz = nullptr;         ///< (N, 4) wrist orientation
  const double* ref_wrist_pos = nullptr;           ///< (N, 3) reference wrist position, m
  const double* ref_wrist_quat_wxyz = nullptr;     ///< (N, 4) reference wrist orientation
  const double* palm_pos = nullptr;                ///< (N, 3) palm position, m
  const double* object_center = nullptr;           ///< (N, 3) centre of the object's bounding sphere, m
  const double* object_radius = nullptr;           ///< (N,) radius of the object's bounding sphere, m
  const double* contact = nullptr;                 ///< (N, 11) binary contact sensors as 0/1 floats
  const double* hand_contact_forces = nullptr;     ///< (N, Kh, 3) forces on non-fingertip hand links, N
  const double* arm_contact_forces = nullptr;      ///< (N, Ka, 3) forces on arm body segments, N
  const double* joint_vel = nullptr;               ///< (N, J) joint velocities, rad/s
};

/// Computes the teacher reward of N environments. Allocation-free; rows are independent.
///
/// @param params  validated weights and scales (validate() is called; throws std::invalid_argument).
/// @param batch   the inputs, see RewardBatch.
/// @param object_latch  (N,) in/out: nonzero on entry means the object term was already active in this episode;
///                on exit 1 where it is active at this step (entry latch or palm condition now met), else 0.
///                The caller resets it to 0 at episode start.
/// @param total   (N,) out: the weighted reward.
/// @param terms   (N, 6) out: unweighted [r_obj, r_hand, r_wrist, r_contact, p_col, p_reg].
void teacher_reward(const RewardParams& params, const RewardBatch& batch, std::uint8_t* object_latch, double* total,
                    double* terms);

}  // namespace dsr
