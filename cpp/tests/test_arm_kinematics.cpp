#include <gtest/gtest.h>

#include <cmath>
#include <random>
#include <vector>

#include "dsr/arm_kinematics.hpp"
#include "dsr/default_description.hpp"
#include "dsr/rotation.hpp"

namespace dsr {
namespace {

Pose random_pose(std::mt19937& rng) {
  std::normal_distribution<double> g;
  return Pose(quat_to_matrix(Vec4(g(rng), g(rng), g(rng), g(rng))), Vec3(g(rng), g(rng), g(rng)) * 0.3);
}

ArmVector random_q(const ArmModel& model, std::mt19937& rng, double margin = 0.0) {
  std::uniform_real_distribution<double> u(0.0, 1.0);
  ArmVector q;
  for (int j = 0; j < kArmJoints; ++j) {
    const double lo = model.q_min()[j] + margin, hi = model.q_max()[j] - margin;
    q[j] = lo + (hi - lo) * u(rng);
  }
  return q;
}

ArmModel offset_model(std::mt19937& rng) {
  return ArmModel(default_arm_description(), random_pose(rng), random_pose(rng));
}

TEST(ArmKinematics, JacobianMatchesCentralDifferences) {
  std::mt19937 rng(0);
  const ArmModel model = offset_model(rng);
  ArmData data, plus, minus;
  ArmJacobian J;
  const double h = 1e-6;
  for (int trial = 0; trial < 100; ++trial) {
    const ArmVector q = random_q(model, rng);
    model.forward_kinematics(q, data);
    model.jacobian(data, J);
    for (int j = 0; j < kArmJoints; ++j) {
      ArmVector qp = q, qm = q;
      qp[j] += h;
      qm[j] -= h;
      model.forward_kinematics(qp, plus);
      model.forward_kinematics(qm, minus);
      const Vec3 v = (plus.T_tool_to_world.t - minus.T_tool_to_world.t) / (2 * h);
      // World-frame angular velocity: log(R(q + h) R(q - h)^T) / 2h.
      const Vec3 w = matrix_to_axis_angle(plus.T_tool_to_world.R * minus.T_tool_to_world.R.transpose()) / (2 * h);
      EXPECT_LT((J.block<3, 1>(0, j) - v).norm(), 1e-7) << "joint " << j;
      EXPECT_LT((J.block<3, 1>(3, j) - w).norm(), 1e-7) << "joint " << j;
    }
  }
}

TEST(ArmKinematics, BaseAndToolPosesCompose) {
  std::mt19937 rng(1);
  const Pose T_base_to_world = random_pose(rng), T_tool_to_flange = random_pose(rng);
  const ArmModel plain(default_arm_description());
  const ArmModel placed(default_arm_description(), T_base_to_world, T_tool_to_flange);
  ArmData d0, d1;
  for (int trial = 0; trial < 100; ++trial) {
    const ArmVector q = random_q(plain, rng);
    plain.forward_kinematics(q, d0);
    placed.forward_kinematics(q, d1);
    EXPECT_LT((d0.T_tool_to_world.t - d0.T_flange_to_world.t).norm(), 1e-15);
    const Pose flange = T_base_to_world * d0.T_flange_to_world;
    const Pose tool = flange * T_tool_to_flange;
    EXPECT_LT((d1.T_flange_to_world.R - flange.R).norm(), 1e-12);
    EXPECT_LT((d1.T_flange_to_world.t - flange.t).norm(), 1e-12);
    EXPECT_LT((d1.T_tool_to_world.R - tool.R).norm(), 1e-12);
    EXPECT_LT((d1.T_tool_to_world.t - tool.t).norm(), 1e-12);
  }
}

TEST(ArmKinematics, ZeroConfigurationFollowsTheDhTable) {
  // At q = 0 the Panda's twists fold every offset into the x-z plane: x gathers the a's of joints 4, 5, 7, z the
  // d's of joints 1, 3, 5 (pointing up) minus the flange's (the last z axis points down).
  const ArmDescription desc = default_arm_description();
  const ArmModel model(desc);
  ArmData data;
  model.forward_kinematics(ArmVector::Zero(), data);
  const double x = desc.joints[3].a + desc.joints[4].a + desc.joints[6].a;
  const double z = desc.joints[0].d + desc.joints[2].d + desc.joints[4].d - desc.flange.d;
  EXPECT_LT((data.T_flange_to_world.t - Vec3(x, 0.0, z)).norm(), 1e-12);
  // The twists sum to pi about x: the flange is the base turned half a turn about x.
  EXPECT_LT((data.T_flange_to_world.R - Vec3(1.0, -1.0, -1.0).asDiagonal().toDenseMatrix()).norm(), 1e-12);
}

TEST(ArmKinematics, RotationsStayOrthonormal) {
  std::mt19937 rng(2);
  const ArmModel model = offset_model(rng);
  ArmData data;
  for (int trial = 0; trial < 200; ++trial) {
    model.forward_kinematics(random_q(model, rng), data);
    const Mat3& R = data.T_tool_to_world.R;
    EXPECT_LT((R.transpose() * R - Mat3::Identity()).norm(), 1e-12);
    EXPECT_NEAR(R.determinant(), 1.0, 1e-12);
  }
}

TEST(ArmKinematics, BatchedMatchesSingle) {
  std::mt19937 rng(3);
  const ArmModel model = offset_model(rng);
  const Index n = 20;
  std::vector<double> q(n * kArmJoints), pos(n * 3), quat(n * 4), fpos(n * 3), fquat(n * 4), J(n * 42);
  for (Index i = 0; i < n; ++i) Eigen::Map<ArmVector>(q.data() + 7 * i) = random_q(model, rng);
  model.fk(q.data(), pos.data(), quat.data(), fpos.data(), fquat.data(), n);
  model.jacobian(q.data(), J.data(), n);
  ArmData data;
  ArmJacobian Ji;
  for (Index i = 0; i < n; ++i) {
    model.forward_kinematics(Eigen::Map<const ArmVector>(q.data() + 7 * i), data);
    model.jacobian(data, Ji);
    EXPECT_LT((Eigen::Map<const Vec3>(pos.data() + 3 * i) - data.T_tool_to_world.t).norm(), 1e-15);
    EXPECT_LT((quat_to_matrix(Eigen::Map<const Vec4>(quat.data() + 4 * i)) - data.T_tool_to_world.R).norm(), 1e-12);
    EXPECT_LT((Eigen::Map<const Vec3>(fpos.data() + 3 * i) - data.T_flange_to_world.t).norm(), 1e-15);
    EXPECT_LT((quat_to_matrix(Eigen::Map<const Vec4>(fquat.data() + 4 * i)) - data.T_flange_to_world.R).norm(),
              1e-12);
    for (int r = 0; r < 6; ++r)
      for (int c = 0; c < 7; ++c) EXPECT_EQ(J[42 * i + 7 * r + c], Ji(r, c));
  }
}

TEST(ArmKinematics, IkReachesReachablePosesWithinLimits) {
  std::mt19937 rng(4);
  const ArmModel model = offset_model(rng);
  const ArmIkSettings settings;
  std::uniform_real_distribution<double> perturb(-0.3, 0.3);
  ArmData data;
  int converged = 0;
  const int trials = 1000;
  for (int trial = 0; trial < trials; ++trial) {
    const ArmVector q_true = random_q(model, rng);
    model.forward_kinematics(q_true, data);
    const Pose target = data.T_tool_to_world;
    ArmVector q = q_true;
    for (int j = 0; j < kArmJoints; ++j) q[j] += perturb(rng);
    const ArmIkResult r = model.solve_ik(target.R, target.t, q, data, settings);
    EXPECT_TRUE(((q - model.q_min()).array() >= 0.0).all() && ((model.q_max() - q).array() >= 0.0).all());
    if (!r.converged) continue;
    ++converged;
    EXPECT_LT(r.position_error, settings.tol_position);
    EXPECT_LT(r.rotation_error, settings.tol_rotation);
    // The reported errors are those of the returned q.
    model.forward_kinematics(q, data);
    EXPECT_NEAR((data.T_tool_to_world.t - target.t).norm(), r.position_error, 1e-12);
    EXPECT_NEAR(geodesic_angle(data.T_tool_to_world.R, target.R), r.rotation_error, 1e-9);
  }
  EXPECT_GE(converged, 0.99 * trials);
}

TEST(ArmKinematics, IkAtTheSolutionTakesNoStep) {
  std::mt19937 rng(5);
  const ArmModel model = offset_model(rng);
  ArmData data;
  const ArmVector q_true = random_q(model, rng, 0.1);
  model.forward_kinematics(q_true, data);
  const Pose target = data.T_tool_to_world;
  ArmVector q = q_true;
  const ArmIkResult r = model.solve_ik(target.R, target.t, q, data, ArmIkSettings());
  EXPECT_TRUE(r.converged);
  EXPECT_EQ(r.iterations, 0);
  EXPECT_EQ((q - q_true).norm(), 0.0);
}

TEST(ArmKinematics, IkRespectsTheIterationCapAndLimitsOnUnreachableTargets) {
  std::mt19937 rng(6);
  const ArmModel model(default_arm_description());
  ArmIkSettings settings;
  settings.max_iterations = 7;
  ArmData data;
  ArmVector q = random_q(model, rng);
  // 5 m away: out of reach.
  const ArmIkResult r = model.solve_ik(Mat3::Identity(), Vec3(5.0, 0.0, 0.0), q, data, settings);
  EXPECT_FALSE(r.converged);
  EXPECT_EQ(r.iterations, 7);
  EXPECT_GT(r.position_error, 3.0);
  EXPECT_TRUE(((q - model.q_min()).array() >= 0.0).all() && ((model.q_max() - q).array() >= 0.0).all());
}

}  // namespace
}  // namespace dsr
