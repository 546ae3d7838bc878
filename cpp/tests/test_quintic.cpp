#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <random>
#include <stdexcept>
#include <vector>

#include "dsr/quintic.hpp"
#include "dsr/rotation.hpp"

namespace dsr {
namespace {

Mat3 quat_at(const std::vector<double>& q, Index row) { return quat_to_matrix(Eigen::Map<const Vec4>(&q[4 * row])); }

TEST(Quintic, TimingValidation) {
  QuinticTiming t;
  EXPECT_NO_THROW(t.validate());
  t.duration = 0.0;
  EXPECT_THROW(t.validate(), std::invalid_argument);
  t = QuinticTiming();
  t.substeps = 0;
  EXPECT_THROW(t.validate(), std::invalid_argument);
}

// Finite differences are checked by their convergence: the error of a second-order difference must fall by
// about 4 when the step halves, which a wrong derivative (an O(1) error) cannot do.
constexpr double kSecondOrderRatio = 0.3;

struct PositionCase {
  static constexpr Index n = 20, D = 5;
  std::vector<double> p0, v0, p1;
  PositionCase() : p0(n * D), v0(n * D), p1(n * D) {
    std::mt19937 rng(0);
    std::normal_distribution<double> g;
    for (Index k = 0; k < n * D; ++k) p0[k] = g(rng), v0[k] = g(rng), p1[k] = p0[k] + 0.1 * g(rng);
  }
};

struct FdErrors {
  double vel = 0.0, acc = 0.0;
};

// Runs one segment on S samples, checks the boundary conditions, returns the largest central-difference errors.
FdErrors check_position_segment(const PositionCase& c, Index S) {
  const Index n = c.n, D = c.D;
  QuinticTiming timing;
  timing.substeps = S;
  const double T = timing.duration, h = T / S;
  std::vector<double> pos(n * S * D), vel(n * S * D), acc(n * S * D), v1(n * D);
  quintic_positions(c.p0.data(), c.v0.data(), c.p1.data(), n, D, timing, pos.data(), vel.data(), acc.data(),
                    v1.data());
  FdErrors err;
  for (Index i = 0; i < n; ++i) {
    for (Index d = 0; d < D; ++d) {
      auto at = [&](const std::vector<double>& a, Index k) { return a[(S * i + k - 1) * D + d]; };
      const Index j = i * D + d;
      EXPECT_NEAR(at(pos, S), c.p1[j], 1e-12);
      EXPECT_NEAR(v1[j], (c.p1[j] - c.p0[j]) / T, 1e-12);
      EXPECT_NEAR(at(vel, S), v1[j], 1e-12);
      EXPECT_NEAR(at(acc, S), 0.0, 1e-9);
      // At the start, with a(0) = 0: v(h) - v0 = j0 h^2 / 2 + O(h^3) and a(h) = j0 h + O(h^2), so
      // (v(h) - v0) / (h a(h) / 2) = 1 + O(h / T); a non-zero a(0) would make this ratio about 2.
      if (S >= 100) {
        EXPECT_NEAR(at(vel, 1) - c.v0[j], 0.5 * h * at(acc, 1), (2.0 / S) * 0.5 * h * std::abs(at(acc, 1)) + 1e-12);
      }
      for (Index k = 2; k < S; ++k) {
        err.vel = std::max(err.vel, std::abs((at(pos, k + 1) - at(pos, k - 1)) / (2 * h) - at(vel, k)));
        err.acc = std::max(err.acc, std::abs((at(vel, k + 1) - at(vel, k - 1)) / (2 * h) - at(acc, k)));
      }
    }
  }
  return err;
}

TEST(Quintic, PositionBoundaryConditionsAndDerivatives) {
  const PositionCase c;
  const FdErrors coarse = check_position_segment(c, 200), fine = check_position_segment(c, 400);
  EXPECT_LT(fine.vel, kSecondOrderRatio * coarse.vel);
  EXPECT_LT(fine.acc, kSecondOrderRatio * coarse.acc);
  EXPECT_LT(fine.vel, 1e-2);
  const FdErrors nominal = check_position_segment(c, 6);  // the 120 Hz grid: boundary conditions only
  (void)nominal;
}

struct RotationCase {
  static constexpr Index n = 20;
  std::vector<double> q0, w0, q1;
  RotationCase() : q0(4 * n), w0(3 * n), q1(4 * n) {
    std::mt19937 rng(1);
    std::normal_distribution<double> g;
    for (Index i = 0; i < n; ++i) {
      const Mat3 R0 = quat_to_matrix(Vec4(g(rng), g(rng), g(rng), g(rng)));
      const Mat3 R1 = R0 * axis_angle_to_matrix(Vec3(g(rng), g(rng), g(rng)) * 0.5);
      Eigen::Map<Vec4> q0_row(&q0[4 * i]), q1_row(&q1[4 * i]);
      q0_row = matrix_to_quat(R0);
      q1_row = matrix_to_quat(R1);
      for (int j = 0; j < 3; ++j) w0[3 * i + j] = 2.0 * g(rng);
    }
  }
};

// Body angular velocity by central differences: log(R(t - h)^T R(t + h)) / (2 h) = w(t) + O(h^2).
double check_rotation_segment(const RotationCase& c, Index S) {
  const Index n = c.n;
  QuinticTiming timing;
  timing.substeps = S;
  const double T = timing.duration, h = T / S;
  std::vector<double> quat(4 * n * S), ang(3 * n * S), w1(3 * n);
  quintic_rotations(c.q0.data(), c.w0.data(), c.q1.data(), n, timing, quat.data(), ang.data(), w1.data());
  double err = 0.0;
  for (Index i = 0; i < n; ++i) {
    const Mat3 R0 = quat_at(c.q0, i), R1 = quat_at(c.q1, i);
    for (Index k = 0; k < S; ++k) {
      EXPECT_NEAR(Eigen::Map<const Vec4>(&quat[4 * (S * i + k)]).norm(), 1.0, 1e-12);
      EXPECT_GE(quat[4 * (S * i + k)], 0.0);
    }
    EXPECT_LT((quat_at(quat, S * i + S - 1) - R1).norm(), 1e-12);
    const Vec3 w_end = Eigen::Map<const Vec3>(&w1[3 * i]);
    EXPECT_LT((w_end - matrix_to_axis_angle(R0.transpose() * R1) / T).norm(), 1e-12);
    EXPECT_LT((Eigen::Map<const Vec3>(&ang[3 * (S * i + S - 1)]) - w_end).norm(), 1e-9);
    // The start is the sample k = 0 = R0 (not in the output): central difference around the first sample.
    for (Index k = 0; k + 1 < S; ++k) {
      const Mat3 before = k == 0 ? R0 : quat_at(quat, S * i + k - 1);
      const Vec3 fd = matrix_to_axis_angle(before.transpose() * quat_at(quat, S * i + k + 1)) / (2 * h);
      err = std::max(err, (fd - Eigen::Map<const Vec3>(&ang[3 * (S * i + k)])).norm());
    }
  }
  return err;
}

TEST(Quintic, RotationEndpointsUnitQuaternionsAndFiniteDifferences) {
  const RotationCase c;
  const double coarse = check_rotation_segment(c, 200), fine = check_rotation_segment(c, 400);
  EXPECT_LT(fine, kSecondOrderRatio * coarse);
  EXPECT_LT(fine, 1e-2);
  check_rotation_segment(c, 6);
}

TEST(Quintic, RotationStartVelocityIsW0) {
  // phi(t) = w0 t + O(t^3) near 0 (phi''(0) = 0), so log(R0^T R(h)) / h - w0 = O(h^2).
  const RotationCase c;
  auto start_error = [&](Index S) {
    QuinticTiming timing;
    timing.substeps = S;
    const double h = timing.duration / S;
    std::vector<double> quat(4 * c.n * S), ang(3 * c.n * S), w1(3 * c.n);
    quintic_rotations(c.q0.data(), c.w0.data(), c.q1.data(), c.n, timing, quat.data(), ang.data(), w1.data());
    double err = 0.0;
    for (Index i = 0; i < c.n; ++i) {
      const Vec3 fd = matrix_to_axis_angle(quat_at(c.q0, i).transpose() * quat_at(quat, S * i)) / h;
      err = std::max(err, (fd - Eigen::Map<const Vec3>(&c.w0[3 * i])).norm());
    }
    return err;
  };
  EXPECT_LT(start_error(400), kSecondOrderRatio * start_error(200));
}

// Knot errors of five consecutive segments on S samples: |central difference across the knot - fed-back velocity|.
FdErrors knot_errors(Index S) {
  std::mt19937 rng(2);
  std::normal_distribution<double> g;
  QuinticTiming timing;
  timing.substeps = S;
  const double h = timing.duration / S;
  Vec3 p_start(0.3, -0.1, 0.5), v_start = Vec3::Zero(), w_start = Vec3::Zero();
  Mat3 R_start = Mat3::Identity();
  std::vector<double> pos(3 * S), vel(3 * S), acc(3 * S), quat(4 * S), ang(3 * S);
  std::vector<double> prev_pos, prev_quat;
  Vec3 prev_vel_end, prev_w_end;
  FdErrors err;  // .vel: linear velocity, .acc: angular velocity
  for (int seg = 0; seg < 5; ++seg) {
    const Vec3 p_target = p_start + 0.05 * Vec3(g(rng), g(rng), g(rng));
    const Mat3 R_target = R_start * axis_angle_to_matrix(0.2 * Vec3(g(rng), g(rng), g(rng)));
    const Vec4 q_start = matrix_to_quat(R_start), q_target = matrix_to_quat(R_target);
    Vec3 v_end, w_end;
    quintic_positions(p_start.data(), v_start.data(), p_target.data(), 1, 3, timing, pos.data(), vel.data(),
                      acc.data(), v_end.data());
    quintic_rotations(q_start.data(), w_start.data(), q_target.data(), 1, timing, quat.data(), ang.data(),
                      w_end.data());
    EXPECT_LT((Eigen::Map<const Vec3>(&pos[3 * (S - 1)]) - p_target).norm(), 1e-12);
    if (seg > 0) {
      const Vec3 v_fd = (Eigen::Map<const Vec3>(&pos[0]) - Eigen::Map<const Vec3>(&prev_pos[3 * (S - 2)])) / (2 * h);
      err.vel = std::max(err.vel, (v_fd - prev_vel_end).norm());
      const Mat3 R_before = quat_at(prev_quat, S - 2), R_after = quat_at(quat, 0);
      err.acc = std::max(err.acc, (matrix_to_axis_angle(R_before.transpose() * R_after) / (2 * h) - prev_w_end).norm());
    }
    prev_pos = pos;
    prev_quat = quat;
    prev_vel_end = v_end;
    prev_w_end = w_end;
    p_start = p_target;
    v_start = v_end;
    w_start = w_end;
    R_start = R_target;
  }
  return err;
}

TEST(Quintic, ConsecutiveSegmentsAreContinuous) {
  const FdErrors coarse = knot_errors(100), fine = knot_errors(200);
  EXPECT_LT(fine.vel, kSecondOrderRatio * coarse.vel);
  EXPECT_LT(fine.acc, kSecondOrderRatio * coarse.acc);
  EXPECT_LT(fine.vel, 1e-3);
  EXPECT_LT(fine.acc, 1e-2);
}

}  // namespace
}  // namespace dsr
