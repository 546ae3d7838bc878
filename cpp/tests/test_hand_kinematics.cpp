#include <gtest/gtest.h>

#include <cmath>
#include <random>
#include <stdexcept>
#include <vector>

#include "dsr/default_description.hpp"
#include "dsr/hand_kinematics.hpp"
#include "dsr/rotation.hpp"

namespace dsr {
namespace {

constexpr int kJ = HandModel::kNumJoints;
constexpr int kF = HandModel::kNumFingers;

const HandModel& model() {
  static const HandModel m(default_hand_description());
  return m;
}

std::vector<double> random_joints(std::mt19937& rng, int n) {
  std::vector<double> q(static_cast<size_t>(n) * kJ);
  for (int i = 0; i < n; ++i) {
    for (int j = 0; j < kJ; ++j) {
      std::uniform_real_distribution<double> u(model().q_min()[j], model().q_max()[j]);
      q[static_cast<size_t>(i) * kJ + j] = u(rng);
    }
  }
  return q;
}

Pose base_pose(int f) {
  const PoseDescription& p = model().description().fingers[f].T_base_to_root;
  return Pose(quat_to_matrix(Vec4(p.quat_wxyz[0], p.quat_wxyz[1], p.quat_wxyz[2], p.quat_wxyz[3])),
              Vec3(p.pos[0], p.pos[1], p.pos[2]));
}

TEST(HandKinematics, ZeroJointsStackTheOffsets) {
  const HandDescription d = default_hand_description();
  const double q[4] = {0, 0, 0, 0};
  for (int f = 0; f < kF; ++f) {
    Vec3 sum = Vec3(d.fingers[f].tip[0], d.fingers[f].tip[1], d.fingers[f].tip[2]);
    for (const auto& j : d.fingers[f].joints) sum += Vec3(j.pos[0], j.pos[1], j.pos[2]);
    EXPECT_LT((model().finger_tip(f, q) - base_pose(f) * sum).norm(), 1e-15) << f;
  }
}

TEST(HandKinematics, Joint0DerivativeIsAxisCrossLever) {
  // d tip / d q0 = w x (tip - o) for the joint-0 axis w through the base origin o (wrist frame).
  std::mt19937 rng(3);
  const std::vector<double> q = random_joints(rng, 50);
  const double h = 1e-6;
  for (int i = 0; i < 50; ++i) {
    for (int f = 0; f < kF; ++f) {
      const double* q4 = q.data() + kJ * i + 4 * f;
      double qp[4] = {q4[0] + h, q4[1], q4[2], q4[3]}, qm[4] = {q4[0] - h, q4[1], q4[2], q4[3]};
      const Vec3 fd = (model().finger_tip(f, qp) - model().finger_tip(f, qm)) / (2 * h);
      const auto& a = model().description().fingers[f].joints[0].axis;
      const Pose T = base_pose(f);
      const Vec3 w = T.R * Vec3(a[0], a[1], a[2]);
      const Vec3 analytic = w.cross(model().finger_tip(f, q4) - T.t);
      EXPECT_LT((fd - analytic).norm(), 1e-9) << "finger " << f;
    }
  }
}

TEST(HandKinematics, FlexionKeepsTipDistanceToAbductionAxis) {
  // Rotating joint 0 moves the tip on a circle about the joint-0 axis.
  std::mt19937 rng(4);
  const std::vector<double> q = random_joints(rng, 50);
  for (int i = 0; i < 50; ++i) {
    for (int f = 0; f < kF; ++f) {
      double q4[4] = {q[kJ * i + 4 * f], q[kJ * i + 4 * f + 1], q[kJ * i + 4 * f + 2], q[kJ * i + 4 * f + 3]};
      const Pose T = base_pose(f);
      const auto& a = model().description().fingers[f].joints[0].axis;
      const Vec3 w = T.R * Vec3(a[0], a[1], a[2]);
      auto radius = [&](const Vec3& p) { return ((p - T.t) - w.dot(p - T.t) * w).norm(); };
      const double r0 = radius(model().finger_tip(f, q4));
      q4[0] += 0.3;
      EXPECT_NEAR(radius(model().finger_tip(f, q4)), r0, 1e-15);
    }
  }
}

TEST(HandKinematics, CoupledFingersRoundTrip) {
  // Index/middle/ring targets from q3 = q2 >= 0 within limits: IK recovers joints and tips.
  std::mt19937 rng(5);
  std::uniform_real_distribution<double> unit(0.0, 1.0);
  const HandDescription& d = model().description();
  for (int i = 0; i < 2000; ++i) {
    for (int f = 1; f < kF; ++f) {
      const auto& J = d.fingers[f].joints;
      const double lo = std::max({0.0, J[2].q_min, J[3].q_min}), hi = std::min(J[2].q_max, J[3].q_max);
      double q[4];
      q[0] = J[0].q_min + unit(rng) * (J[0].q_max - J[0].q_min);
      q[1] = J[1].q_min + unit(rng) * (J[1].q_max - J[1].q_min);
      q[2] = q[3] = lo + unit(rng) * (hi - lo);
      const Vec3 target = model().finger_tip(f, q);
      double back[4];
      model().finger_inverse(f, target, back);
      for (int k = 0; k < 4; ++k) EXPECT_NEAR(back[k], q[k], 1e-9) << "finger " << f << " joint " << k;
      EXPECT_LT((model().finger_tip(f, back) - target).norm(), 1e-12);
    }
  }
}

const double kNearFold[] = {0.0, 1e-8, 3e-8, 6e-8, 1e-7, 2e-7, 1e-6};

TEST(HandKinematics, NearlyStraightFingerWithClampedProximalJointIsReached) {
  // q2 = q3 within ~1e-7 rad of the fold (straight chain) and q1 at a limit: q1 cannot absorb the ~1e-16 / q2
  // uncertainty of q2 from the radial equation alone, so the tip tests the angular recovery.
  const HandDescription& d = model().description();
  for (int f = 1; f < kF; ++f) {
    const auto& J = d.fingers[f].joints;
    for (const double q1 : {J[1].q_min, J[1].q_max}) {
      for (const double q2 : kNearFold) {
        const double q[4] = {0.5 * (J[0].q_min + J[0].q_max), q1, q2, q2};
        const Vec3 target = model().finger_tip(f, q);
        double back[4];
        model().finger_inverse(f, target, back);
        EXPECT_LT((model().finger_tip(f, back) - target).norm(), 1e-12) << "finger " << f << " q1 " << q1
                                                                        << " q2 " << q2;
      }
    }
  }
}

TEST(HandKinematics, NearlyStraightThumbWithClampedThj2IsReached) {
  // thj3 near 0 and thj2 at its upper limit; thj1 found by scan and bisection so that the tip's polar angle
  // about the thj0 axis (in the thj0 link frame: thj0 = 0) is the rule's psi0.
  const auto& J = model().description().fingers[0].joints;
  const Pose T_link0_to_root = base_pose(0) * Pose(Mat3::Identity(), Vec3(J[0].pos[0], J[0].pos[1], J[0].pos[2]));
  for (const double q3 : kNearFold) {
    auto rule_residual = [&](double q1) {
      const double q[4] = {0.0, q1, J[2].q_max, q3};
      const Vec3 p = T_link0_to_root.inverse() * model().finger_tip(0, q);
      return std::remainder(std::atan2(p.z(), p.y()) - model().thumb_polar_angle(), 2.0 * 3.14159265358979323846);
    };
    const int n_scan = 2000;
    double lo = J[1].q_min, hi = lo;
    bool bracketed = false;
    for (int i = 1; i <= n_scan && !bracketed; ++i) {
      lo = hi;
      hi = J[1].q_min + (J[1].q_max - J[1].q_min) * i / n_scan;
      bracketed = (rule_residual(lo) <= 0.0) != (rule_residual(hi) <= 0.0);
    }
    ASSERT_TRUE(bracketed) << "thj2 at its upper limit and a straight thj3 should admit the rule";
    for (int it = 0; it < 200 && hi - lo > 1e-15; ++it) {
      const double mid = 0.5 * (lo + hi);
      ((rule_residual(mid) <= 0.0) == (rule_residual(lo) <= 0.0) ? lo : hi) = mid;
    }
    const double q[4] = {0.5 * (J[0].q_min + J[0].q_max), 0.5 * (lo + hi), J[2].q_max, q3};
    const Vec3 target = model().finger_tip(0, q);
    double back[4];
    model().finger_inverse(0, target, back);
    EXPECT_LT((model().finger_tip(0, back) - target).norm(), 1e-12) << "thumb q3 " << q3;
  }
}

TEST(HandKinematics, IkSolutionsAreFixedPoints) {
  // Where IK reaches a target, its solution satisfies the rule, so IK(FK(q*)) = q* (covers the thumb rule).
  std::mt19937 rng(6);
  const int n = 2000;
  const std::vector<double> q = random_joints(rng, n);
  std::vector<double> tips(n * 12), q_star(n * kJ), err(n * kF), tips2(n * 12), q2(n * kJ), err2(n * kF);
  model().forward(q.data(), tips.data(), n);
  model().inverse(tips.data(), q_star.data(), err.data(), n);
  model().forward(q_star.data(), tips2.data(), n);
  model().inverse(tips2.data(), q2.data(), err2.data(), n);
  int reached = 0;
  for (int i = 0; i < n; ++i) {
    for (int f = 0; f < kF; ++f) {
      if (err[kF * i + f] > 1e-12) continue;
      ++reached;
      EXPECT_LT(err2[kF * i + f], 1e-12);
      for (int k = 0; k < 4; ++k) EXPECT_NEAR(q2[kJ * i + 4 * f + k], q_star[kJ * i + 4 * f + k], 1e-9);
    }
  }
  EXPECT_GT(reached, n);  // most fingers of random configurations are reachable under the rule
}

TEST(HandKinematics, UnreachableTargetsStayInLimits) {
  std::mt19937 rng(7);
  std::normal_distribution<double> g(0.0, 0.3);
  const int n = 1000;
  std::vector<double> tips(n * 12), q(n * kJ), err(n * kF), fk(n * 12);
  for (double& t : tips) t = g(rng);
  for (int k = 0; k < 12; ++k) tips[k] = 0.0;  // row 0: the wrist origin
  model().inverse(tips.data(), q.data(), err.data(), n);
  model().forward(q.data(), fk.data(), n);
  for (int i = 0; i < n; ++i) {
    for (int j = 0; j < kJ; ++j) {
      ASSERT_TRUE(std::isfinite(q[kJ * i + j]));
      EXPECT_GE(q[kJ * i + j], model().q_min()[j]);
      EXPECT_LE(q[kJ * i + j], model().q_max()[j]);
    }
    for (int f = 0; f < kF; ++f) {
      const double e = (Eigen::Map<const Vec3>(fk.data() + 12 * i + 3 * f) -
                        Eigen::Map<const Vec3>(tips.data() + 12 * i + 3 * f)).norm();
      EXPECT_NEAR(err[kF * i + f], e, 1e-15);
      if (i == 0) EXPECT_GT(err[f], 1e-3);
    }
  }
}

TEST(HandKinematics, RejectsStructuresTheAnalyticIkCannotSolve) {
  HandDescription d = default_hand_description();
  d.fingers[2].joints[1].axis = {1.0, 0.0, 0.0};
  EXPECT_THROW(HandModel{d}, std::invalid_argument);
  d = default_hand_description();
  d.fingers[0].joints[2].q_min = d.fingers[0].joints[2].q_max;
  EXPECT_THROW(HandModel{d}, std::invalid_argument);
  d = default_hand_description();
  d.fingers[1].joints[3].q_max = -0.1;  // no common range with q2 = q3 >= 0
  EXPECT_THROW(HandModel{d}, std::invalid_argument);
}

}  // namespace
}  // namespace dsr
