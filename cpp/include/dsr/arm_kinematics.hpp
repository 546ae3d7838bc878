/// @file arm_kinematics.hpp
/// @brief Franka Panda arm kinematics: batched forward kinematics, geometric Jacobian and damped-least-squares IK.
///
/// Chain (all frames right-handed, lengths in m, angles in rad):
///   T_tool_to_world = T_base_to_world * prod_{i=1..7} [RotX(alpha_i) TransX(a_i) RotZ(q_i) TransZ(d_i)]
///                     * [RotX(alpha_f) TransX(a_f) TransZ(d_f)]  (the flange step, q = 0)
///                     * T_tool_to_flange
/// i.e. modified (Craig) DH parameters from an ArmDescription. Every output is expressed in the world frame.
/// Quaternions are [w, x, y, z] with w >= 0 (see rotation.hpp).
///
/// Pattern (pinocchio style): an ArmModel is constant after construction; per-call scratch lives in an ArmData,
/// a fixed-size value type (no heap), so the batched kernels allocate nothing.
#pragma once

#include <cstdint>

#include "dsr/robot_description.hpp"
#include "dsr/types.hpp"

namespace dsr {

constexpr int kArmJoints = ArmDescription::kNumJoints;
using ArmVector = Eigen::Matrix<double, kArmJoints, 1>;
/// Geometric Jacobian, rows [linear velocity (3); angular velocity (3)], one column per joint.
using ArmJacobian = Eigen::Matrix<double, 6, kArmJoints>;

/// Settings of ArmModel::solve_ik.
///
/// Each iteration solves (J J^T + lambda^2 I) y = e by a 6x6 Cholesky factorization and steps dq = J^T y, with
/// the adaptive damping lambda^2 = damping^2 + error_damping * |e|^2 / 2 (Levenberg-Marquardt style, after
/// Sugihara 2011): strong far from the target, vanishing near it, so the last steps are Gauss-Newton.
struct ArmIkSettings {
  double damping = 1e-3;       ///< floor of lambda; keeps the system positive definite at singularities [-]
  double error_damping = 1.0;  ///< weight of the squared error |e|^2 / 2 in lambda^2
  int max_iterations = 50;     ///< cap on the number of updates per solve
  double tol_position = 1e-5;  ///< converged when |p_target - p_tool| < tol_position [m] ...
  double tol_rotation = 1e-4;  ///< ... and |log(R_target R_tool^T)| < tol_rotation [rad]
  double max_step = 0.5;       ///< largest |dq_j| of one update; a longer step is scaled down uniformly [rad]
};

/// Outcome of one IK solve.
struct ArmIkResult {
  double position_error = 0.0;  ///< |p_target - p_tool| at the returned q [m]
  double rotation_error = 0.0;  ///< |log(R_target R_tool^T)| at the returned q [rad]
  int iterations = 0;           ///< updates applied
  bool converged = false;       ///< both errors below their tolerances
};

/// Scratch of one evaluation: all frames in the world. Filled by ArmModel::forward_kinematics.
struct ArmData {
  Eigen::Matrix<double, 3, kArmJoints> joint_axes;     ///< z axis of joint frame i, column i
  Eigen::Matrix<double, 3, kArmJoints> joint_origins;  ///< origin of joint frame i, column i [m]
  Pose T_flange_to_world;
  Pose T_tool_to_world;
};

/// The arm's kinematic model. Constant after construction; safe to share between threads.
class ArmModel {
 public:
  /// @param description      DH table, joint limits and flange step.
  /// @param T_base_to_world  where the arm's base (DH frame 0) sits in the world.
  /// @param T_tool_to_flange the tool frame (for example the hand's wrist) in the flange frame.
  explicit ArmModel(const ArmDescription& description, const Pose& T_base_to_world = Pose(),
                    const Pose& T_tool_to_flange = Pose());

  const ArmVector& q_min() const { return q_min_; }  ///< lower joint limits [rad]
  const ArmVector& q_max() const { return q_max_; }  ///< upper joint limits [rad]
  const Pose& T_base_to_world() const { return T_base_to_world_; }
  const Pose& T_tool_to_flange() const { return T_tool_to_flange_; }

  // ---- single configuration ---------------------------------------------------------------------------------

  /// Fills data with every frame of configuration q (7) [rad].
  void forward_kinematics(const ArmVector& q, ArmData& data) const;

  /// Geometric Jacobian of the tool frame in the world, from data filled by forward_kinematics.
  void jacobian(const ArmData& data, ArmJacobian& J) const;

  /// Damped-least-squares IK of the tool frame to T_target_to_world, starting from q (clamped to the limits
  /// first) and overwriting it with the solution; every update is clamped to the limits. A joint at a limit that
  /// the step would push further out is locked for that step (its column removed and the step re-solved), so
  /// the remaining joints take up the motion instead of stalling against the limit.
  /// On return data holds forward_kinematics(q) of the returned q. With data_holds_q the caller asserts that
  /// it already does on entry, for a q within the limits (for example the previous solve's output, when solves
  /// are chained), and the first evaluation is skipped; the result is the same bit for bit.
  ArmIkResult solve_ik(const Mat3& R_target_to_world, const Vec3& p_target_in_world, ArmVector& q, ArmData& data,
                       const ArmIkSettings& settings, bool data_holds_q = false) const;

  // ---- batched over N configurations (row-major, contiguous) --------------------------------------------------

  /// q (N, 7) [rad] -> tool_pos (N, 3) [m], tool_quat (N, 4) wxyz, and optionally (non-null) the flange pose
  /// flange_pos (N, 3), flange_quat (N, 4). All in the world.
  void fk(const double* q, double* tool_pos, double* tool_quat, double* flange_pos, double* flange_quat,
          Index n) const;

  /// q (N, 7) -> J (N, 6, 7), the tool frame's geometric Jacobian in the world, rows [linear; angular].
  void jacobian(const double* q, double* J, Index n) const;

  /// IK of N rows: target_pos (N, 3) [m], target_quat (N, 4) wxyz (normalized here), q_init (N, 7) warm start
  /// -> q (N, 7), pos_err (N) [m], rot_err (N) [rad], iterations (N), converged (N, 0 or 1).
  void ik(const double* target_pos, const double* target_quat, const double* q_init, const ArmIkSettings& settings,
          double* q, double* pos_err, double* rot_err, std::int32_t* iterations, std::uint8_t* converged,
          Index n) const;

 private:
  ArmVector a_, d_, cos_alpha_, sin_alpha_, q_min_, q_max_;
  double flange_a_, flange_d_, flange_cos_alpha_, flange_sin_alpha_;
  Pose T_base_to_world_;
  Pose T_tool_to_flange_;
};

}  // namespace dsr
