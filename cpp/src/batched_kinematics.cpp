#include "dsr/batched_kinematics.hpp"

#include <algorithm>

#include "dsr/rotation.hpp"

namespace dsr {
namespace {

// Smallest share of rows worth handing to a worker. A wake-up costs some 10 us on a quiet machine, and on a
// loaded one a worker preempted inside its share stalls the caller until it runs again, so only work of a few
// hundred microseconds per share is split: an IK row costs about a microsecond per substep, an FK row (arm and
// hand) well under one.
constexpr Index kIkMinChunk = 8;
constexpr Index kFkMinChunk = 512;
constexpr Index kHandIkMinChunk = 128;

}  // namespace

BatchedKinematics::BatchedKinematics(const ArmModel& arm, const HandModel& hand, int num_threads)
    : arm_(arm), hand_(hand), pool_(num_threads) {}

void BatchedKinematics::arm_fk(const double* q, double* tool_pos, double* tool_quat, Index n) {
  pool_.parallel_for(n, kFkMinChunk, [&](Index b, Index e) {
    arm_.fk(q + kArmJoints * b, tool_pos + 3 * b, tool_quat + 4 * b, nullptr, nullptr, e - b);
  });
}

void BatchedKinematics::arm_ik(const double* target_pos, const double* target_quat, const double* q_init,
                               const ArmIkSettings& settings, double* q, double* pos_err, double* rot_err,
                               std::int32_t* iterations, std::uint8_t* converged, Index n) {
  pool_.parallel_for(n, kIkMinChunk, [&](Index b, Index e) {
    arm_.ik(target_pos + 3 * b, target_quat + 4 * b, q_init + kArmJoints * b, settings, q + kArmJoints * b,
            pos_err + b, rot_err + b, iterations + b, converged + b, e - b);
  });
}

void BatchedKinematics::hand_fk(const double* q, double* tips, Index n) {
  constexpr int J = HandModel::kNumJoints, F = HandModel::kNumFingers;
  pool_.parallel_for(n, kFkMinChunk, [&](Index b, Index e) { hand_.forward(q + J * b, tips + 3 * F * b, e - b); });
}

void BatchedKinematics::hand_ik(const double* tips_target, double* q, double* reach_error, Index n) {
  constexpr int J = HandModel::kNumJoints, F = HandModel::kNumFingers;
  pool_.parallel_for(n, kHandIkMinChunk, [&](Index b, Index e) {
    hand_.inverse(tips_target + 3 * F * b, q + J * b, reach_error + F * b, e - b);
  });
}

void BatchedKinematics::proprioception(const double* qpos, Index qpos_row_stride, const ProprioceptionLayout& layout,
                                       const double* ref_wrist_quat, const ProprioceptionOutputs& out, Index n) {
  constexpr int J = HandModel::kNumJoints, F = HandModel::kNumFingers;
  pool_.parallel_for(n, kFkMinChunk, [&](Index b, Index e) {
    double tips_wrist[3 * F];
    for (Index i = b; i < e; ++i) {
      const double* row = qpos + qpos_row_stride * i;
      double* q_arm = out.q_arm + kArmJoints * i;
      double* q_hand = out.q_hand + J * i;
      for (int j = 0; j < kArmJoints; ++j) q_arm[j] = row[layout.arm_qpos[j]];
      for (int j = 0; j < J; ++j) q_hand[j] = row[layout.hand_qpos[j]];
      double* p = out.wrist_pos + 3 * i;
      double* quat = out.wrist_quat + 4 * i;
      arm_.fk(q_arm, p, quat, nullptr, nullptr, 1);
      const Mat3 R = quat_to_matrix(Vec4(Eigen::Map<const Vec4>(quat)));
      double* Rw = out.R_wrist_to_world + 9 * i;
      for (int r = 0; r < 3; ++r) {
        for (int c = 0; c < 3; ++c) Rw[3 * r + c] = R(r, c);
      }
      double* r6 = out.wrist_rot6d + 6 * i;
      r6[0] = R(0, 0); r6[1] = R(1, 0); r6[2] = R(2, 0);
      r6[3] = R(0, 1); r6[4] = R(1, 1); r6[5] = R(2, 1);
      hand_.forward(q_hand, tips_wrist, 1);
      // Products summed left to right, then the translation added: the order of the NumPy expressions
      // (einsum over j, R @ v) that the observations were computed with before.
      double* tips = out.tips_world + 3 * F * i;
      for (int k = 0; k < F; ++k) {
        const double* t = tips_wrist + 3 * k;
        for (int r = 0; r < 3; ++r) tips[3 * k + r] = (R(r, 0) * t[0] + R(r, 1) * t[1] + R(r, 2) * t[2]) + p[r];
      }
      const Vec3& palm = layout.palm_in_wrist;
      double* palm_world = out.palm_world + 3 * i;
      for (int r = 0; r < 3; ++r) palm_world[r] = p[r] + (R(r, 0) * palm[0] + R(r, 1) * palm[1] + R(r, 2) * palm[2]);
      if (ref_wrist_quat && out.wrist_angle_error) {
        out.wrist_angle_error[i] = geodesic_angle(R, quat_to_matrix(Vec4(Eigen::Map<const Vec4>(ref_wrist_quat + 4 * i))));
      }
    }
  });
}

void BatchedKinematics::task_space_controls(const double* positions, const double* quats, const double* q_init,
                                            const ArmIkSettings& settings, bool solve_hand,
                                            const ControlLayout& layout, double* ctrl, double* q_last,
                                            double* max_pos_err, double* max_rot_err, Index n, int substeps) {
  constexpr int J = HandModel::kNumJoints, F = HandModel::kNumFingers;
  const Index S = substeps, nu = layout.nu;
  // One row carries its S substeps on one thread: the warm-start chain runs along the substeps, not the rows.
  // A solve leaves data = FK of its solution (within the limits), the next substep's start: its first FK is
  // skipped, which is a third of a warm-started solve that converges in one update.
  pool_.parallel_for(n, std::max<Index>(1, kIkMinChunk / std::max<Index>(1, S)), [&](Index b, Index e) {
    ArmData data;
    double hand_q[J], reach[F];
    for (Index i = b; i < e; ++i) {
      ArmVector q = Eigen::Map<const ArmVector>(q_init + kArmJoints * i);
      double worst_pos = 0.0, worst_rot = 0.0;
      for (Index k = 0; k < S; ++k) {
        const Index row = i * S + k;
        const double* p = positions + kTaskPositionDim * row;
        const ArmIkResult r = arm_.solve_ik(quat_to_matrix(Vec4(Eigen::Map<const Vec4>(quats + 4 * row))),
                                            Eigen::Map<const Vec3>(p), q, data, settings,
                                            /*data_holds_q=*/k > 0);
        worst_pos = std::max(worst_pos, r.position_error);
        worst_rot = std::max(worst_rot, r.rotation_error);
        double* c = ctrl + nu * row;
        for (int j = 0; j < kArmJoints; ++j) c[layout.arm_cols[j]] = q[j];
        if (solve_hand) {
          hand_.inverse(p + 3, hand_q, reach, 1);
          for (int j = 0; j < J; ++j) c[layout.hand_cols[j]] = hand_q[j];
        }
      }
      Eigen::Map<ArmVector>(q_last + kArmJoints * i) = q;
      if (max_pos_err) max_pos_err[i] = worst_pos;
      if (max_rot_err) max_rot_err[i] = worst_rot;
    }
  });
}

}  // namespace dsr
