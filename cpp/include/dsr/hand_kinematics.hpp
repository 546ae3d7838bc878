/// @file hand_kinematics.hpp
/// @brief Batched forward kinematics and closed-form inverse kinematics of the 16-DoF four-finger hand
///        (Allegro Hand V3 layout), all in the hand's wrist (root) frame.
///
/// Layouts (docs/conventions.md): joints q (N, 16) = thumb 0-3, index 4-7, middle 8-11, ring 12-15, base to tip,
/// [rad]; fingertips (N, 4, 3) = thumb, index, middle, ring, points in the wrist frame [m]. The fingertip point
/// is the description's `tip` (for the Allegro: the centre of the end hemisphere of the fingertip collision
/// capsule).
///
/// Redundancy rule of the inverse kinematics (each finger has 4 joints for a 3-D target; see docs/hand_ik.md):
/// - index, middle, ring: the distal joint is coupled to the middle one, q3 = q2 >= 0. The tip's distance from
///   joint 1 then fixes q2 in closed form (1 - cos q2 solves a quadratic), q0 is the target's bearing about the
///   joint-0 axis (the branch inside the limits) and q1 the in-plane angle.
/// - thumb: the tip's polar angle about the thj0 axis, measured in the thj0 link frame, is the constant psi0
///   (its value with thj1..thj3 at mid-range), so thj0 = psi0 - psi(target); the remaining chain is an abduction
///   (thj1) and a planar two-link chain (thj2, thj3 >= 0) through the thj1 axis, solved in closed form.
/// Targets that the rule cannot reach exactly get the nearest-in-each-step joints, clamped to the limits, and
/// their reach error |FK(q) - target| is reported. Every step is closed form; no iteration.
#pragma once

#include <array>

#include "dsr/robot_description.hpp"
#include "dsr/types.hpp"

namespace dsr {

/// Constant kinematic model of the hand, built once from a HandDescription (pinocchio style: const model,
/// kernels that allocate nothing). Thread-safe for concurrent calls.
class HandModel {
 public:
  static constexpr int kNumFingers = HandDescription::kNumFingers;
  static constexpr int kJointsPerFinger = FingerDescription::kNumJoints;
  static constexpr int kNumJoints = HandDescription::kNumJoints;

  /// Builds the model. FK accepts any revolute chain; the analytic IK needs the Allegro structure (finger 0 the
  /// thumb: axes -x, z, y, y, offsets of joints 2, 3 and of the tip along z; fingers 1-3: axes z, y, y, y,
  /// offsets along z) and q_min < q_max with a non-empty coupled range for q2 = q3 >= 0.
  /// @throws std::invalid_argument naming the finger and field that break these requirements.
  explicit HandModel(const HandDescription& description);

  /// Forward kinematics. q (N, 16) [rad] -> tips (N, 4, 3), fingertip points in the wrist frame [m].
  void forward(const double* q, double* tips, Index n) const;

  /// Closed-form inverse kinematics under the redundancy rule above.
  /// @param tips_target  (N, 4, 3) fingertip targets in the wrist frame [m]
  /// @param q            (N, 16) output joints [rad], within [q_min, q_max]
  /// @param reach_error  (N, 4) output |FK(q) - target| per finger [m]; zero (to rounding) when reachable
  void inverse(const double* tips_target, double* q, double* reach_error, Index n) const;

  /// Fingertip of one finger in the wrist frame for its 4 joints.
  Vec3 finger_tip(int finger, const double* q4) const;

  /// Closed-form IK of one finger: writes its 4 joints for a target in the wrist frame.
  void finger_inverse(int finger, const Vec3& target_wrist, double* q4) const;

  const HandDescription& description() const { return description_; }
  const std::array<double, kNumJoints>& q_min() const { return q_min_; }
  const std::array<double, kNumJoints>& q_max() const { return q_max_; }
  /// The thumb rule's constant: polar angle psi0 [rad] of the thumb tip about the thj0 axis in the thj0 frame,
  /// measured as atan2(z, y) in that frame (the axis is -x).
  double thumb_polar_angle() const { return thumb_psi0_; }

 private:
  struct Chain {
    Pose T_base_to_root;  // pose of joint 0's frame (base pose then joint 0's offset) in the wrist frame
    Pose T_root_to_base;
    std::array<Vec3, kJointsPerFinger> pos;   // joint-body offsets; pos[0] is folded into T_base_to_root
    std::array<Vec3, kJointsPerFinger> axis;  // unit axes
    Vec3 tip;
  };

  /// cos and sin of a joint angle: the IK knows them algebraically, so its reach-error FK needs no trig.
  struct CosSin {
    double c, s;
  };

  /// Tip in the joint-0 frame from the joints' cos/sin: Rodrigues' formula on the tip point, tip to base.
  static Vec3 tip_in_base(const Chain& chain, const CosSin* cs4);
  Vec3 tip_in_base(const Chain& chain, const double* q4) const;
  void thumb_inverse(const Vec3& target_base, double* q4, CosSin* cs4) const;
  void finger_inverse_planar(int finger, const Vec3& target_base, double* q4, CosSin* cs4) const;
  void finger_inverse_base(int finger, const Vec3& target_base, double* q4, CosSin* cs4) const;

  HandDescription description_;
  std::array<Chain, kNumFingers> chains_;
  std::array<double, kNumJoints> q_min_{};
  std::array<double, kNumJoints> q_max_{};
  // Index/middle/ring: joint-1 height d1 along the joint-0 axis, links L1, L2, L3 (L3 includes the tip offset),
  // and the coupled range [lo, hi] of q2 = q3.
  std::array<double, kNumFingers> d1_{}, L1_{}, L2_{}, L3_{}, coupled_lo_{}, coupled_hi_{};
  // Thumb: thj1 origin o1 in the thj0 frame, then a (to thj2), b (to thj3), c (to the tip), and psi0.
  Vec3 thumb_o1_ = Vec3::Zero();
  double thumb_a_ = 0.0, thumb_b_ = 0.0, thumb_c_ = 0.0, thumb_psi0_ = 0.0, thumb_q3_lo_ = 0.0;
  CosSin thumb_psi0_cs_{1.0, 0.0};
  // cos/sin of each joint limit and of the coupled range ends, for the clamped branches of the IK.
  std::array<CosSin, kNumJoints> cs_min_{}, cs_max_{};
  std::array<CosSin, kNumFingers> cs_coupled_lo_{}, cs_coupled_hi_{};
  CosSin cs_thumb_q3_lo_{1.0, 0.0};
};

}  // namespace dsr
