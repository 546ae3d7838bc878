/// @file batched_kinematics.hpp
/// @brief Multi-threaded batched arm and hand kinematics, and the environment's task-space control glue.
///
/// BatchedKinematics owns copies of a const ArmModel and HandModel and a persistent ThreadPool; its batched
/// kernels split the N rows across the pool. Every row is computed by exactly the single-threaded model's code,
/// so the results are bit-identical to ArmModel::fk/ik and HandModel::forward/inverse for any thread count.
/// Per-row scratch lives on the worker's stack (fixed-size ArmData), so no call allocates.
///
/// The task-space control kernel replaces the environment's per-substep loop (dsr.sim.env): for each of the S
/// interpolated substeps of a policy step, the arm DLS IK of the wrist target warm-started from the previous
/// substep's solution (the first from q_init), and the hand's closed-form IK of the fingertip targets, written
/// straight into the position actuators' control array.
#pragma once

#include <cstdint>

#include "dsr/arm_kinematics.hpp"
#include "dsr/hand_kinematics.hpp"
#include "dsr/thread_pool.hpp"

namespace dsr {

/// Number of task-space position targets per substep: wrist position (3) then 4 fingertips (4 x 3).
constexpr int kTaskPositionDim = 3 + 3 * HandModel::kNumFingers;

/// Where the joint targets go in a row of the control array: actuator columns of the 7 arm joints and of the
/// 16 hand joints (hand order of docs/conventions.md), each in [0, nu).
struct ControlLayout {
  Index nu = 0;
  std::int64_t arm_cols[kArmJoints] = {};
  std::int64_t hand_cols[HandModel::kNumJoints] = {};
};

/// Where the robot's joints sit in a qpos row (nq entries), and the palm point of the hand.
struct ProprioceptionLayout {
  Index nq = 0;
  std::int64_t arm_qpos[kArmJoints] = {};          ///< addresses of the 7 arm joints, each in [0, nq)
  std::int64_t hand_qpos[HandModel::kNumJoints] = {};  ///< addresses of the 16 hand joints (hand order)
  Vec3 palm_in_wrist = Vec3::Zero();               ///< palm point in the wrist (hand root) frame [m]
};

/// Outputs of BatchedKinematics::proprioception, each (N, ...) row-major; wrist_angle_error may be null.
struct ProprioceptionOutputs {
  double* q_arm = nullptr;              ///< (N, 7) [rad]
  double* q_hand = nullptr;             ///< (N, 16) [rad]
  double* wrist_pos = nullptr;          ///< (N, 3) wrist position in the world [m]
  double* wrist_quat = nullptr;         ///< (N, 4) wrist orientation in the world, wxyz, w >= 0
  double* R_wrist_to_world = nullptr;   ///< (N, 3, 3) the rotation of wrist_quat
  double* wrist_rot6d = nullptr;        ///< (N, 6) its first two columns [R00, R10, R20, R01, R11, R21]
  double* tips_world = nullptr;         ///< (N, 4, 3) fingertips thumb, index, middle, ring in the world [m]
  double* palm_world = nullptr;         ///< (N, 3) palm point in the world [m]
  double* wrist_angle_error = nullptr;  ///< (N) geodesic angle between R_wrist_to_world and the reference [rad]
};

class BatchedKinematics {
 public:
  /// @param arm, hand   the models (copied; constant afterwards).
  /// @param num_threads threads per call, the caller included (>= 1; < 1 is treated as 1).
  BatchedKinematics(const ArmModel& arm, const HandModel& hand, int num_threads);

  const ArmModel& arm() const { return arm_; }
  const HandModel& hand() const { return hand_; }
  int num_threads() const { return pool_.num_threads(); }

  /// ArmModel::fk over the pool: q (N, 7) [rad] -> tool_pos (N, 3) [m], tool_quat (N, 4) wxyz, world frame.
  void arm_fk(const double* q, double* tool_pos, double* tool_quat, Index n);

  /// ArmModel::ik over the pool (same arguments and outputs, see arm_kinematics.hpp).
  void arm_ik(const double* target_pos, const double* target_quat, const double* q_init,
              const ArmIkSettings& settings, double* q, double* pos_err, double* rot_err, std::int32_t* iterations,
              std::uint8_t* converged, Index n);

  /// HandModel::forward over the pool: q (N, 16) [rad] -> tips (N, 4, 3) in the wrist frame [m].
  void hand_fk(const double* q, double* tips, Index n);

  /// HandModel::inverse over the pool: tips_target (N, 4, 3) wrist frame [m] -> q (N, 16), reach_error (N, 4).
  void hand_ik(const double* tips_target, double* q, double* reach_error, Index n);

  /// The robot part of the observations from the simulator's joint positions.
  ///
  /// @param qpos            (N, nq) joint positions; rows may be strided (row r starts at qpos + r *
  ///                        qpos_row_stride, stride >= nq), entries within a row are contiguous.
  /// @param ref_wrist_quat  (N, 4) wxyz reference wrist orientations (world), or null (then no angle error).
  /// The wrist rotation is the matrix of the FK's quaternion (the quaternion round trip the observations
  /// always had), fingertips and palm are mapped to the world with it: p_world = R p_wrist + wrist_pos.
  void proprioception(const double* qpos, Index qpos_row_stride, const ProprioceptionLayout& layout,
                      const double* ref_wrist_quat, const ProprioceptionOutputs& out, Index n);

  /// Joint targets of S substeps of N instances, written into the control array.
  ///
  /// @param positions  (N, S, 15) per substep the wrist target position in the world [m], then the 4 fingertip
  ///                   targets in the wrist frame [m] (thumb, index, middle, ring).
  /// @param quats      (N, S, 4) wrist target orientations in the world, wxyz (normalized by the IK).
  /// @param q_init     (N, 7) warm start of substep 0's arm IK [rad]; substep k > 0 starts from substep k - 1.
  /// @param settings   the arm IK settings, per substep.
  /// @param solve_hand false: leave the hand columns of ctrl untouched (the fingertip part of positions is
  ///                   then not read).
  /// @param layout     actuator columns of the arm and hand joints.
  /// @param ctrl       (N, S, nu) output: row (i, k) gets substep k's arm joints at layout.arm_cols and (with
  ///                   solve_hand) its hand joints at layout.hand_cols; other columns are left untouched.
  /// @param q_last     (N, 7) output: the last substep's arm joints (the next policy step's warm start).
  /// @param max_pos_err, max_rot_err  optional (N) outputs (may be null): the largest arm IK position [m] and
  ///                   rotation [rad] error over the S substeps.
  void task_space_controls(const double* positions, const double* quats, const double* q_init,
                           const ArmIkSettings& settings, bool solve_hand, const ControlLayout& layout,
                           double* ctrl, double* q_last, double* max_pos_err, double* max_rot_err, Index n,
                           int substeps);

 private:
  ArmModel arm_;
  HandModel hand_;
  ThreadPool pool_;
};

}  // namespace dsr
