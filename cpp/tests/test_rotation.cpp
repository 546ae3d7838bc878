#include <gtest/gtest.h>

#include <cmath>
#include <random>
#include <vector>

#include "dsr/rotation.hpp"

namespace dsr {
namespace {

Mat3 random_rotation(std::mt19937& rng) {
  std::normal_distribution<double> g;
  return quat_to_matrix(Vec4(g(rng), g(rng), g(rng), g(rng)));
}

TEST(Rotation, MatrixIsOrthonormal) {
  std::mt19937 rng(0);
  for (int i = 0; i < 200; ++i) {
    const Mat3 R = random_rotation(rng);
    EXPECT_LT((R.transpose() * R - Mat3::Identity()).norm(), 1e-12);
    EXPECT_NEAR(R.determinant(), 1.0, 1e-12);
  }
}

TEST(Rotation, QuaternionRoundTrip) {
  std::mt19937 rng(1);
  for (int i = 0; i < 500; ++i) {
    const Mat3 R = random_rotation(rng);
    EXPECT_LT((quat_to_matrix(matrix_to_quat(R)) - R).norm(), 1e-12);
    EXPECT_GE(matrix_to_quat(R)[0], 0.0);
  }
}

TEST(Rotation, Rot6dRoundTripAndGramSchmidt) {
  std::mt19937 rng(2);
  std::normal_distribution<double> g;
  for (int i = 0; i < 500; ++i) {
    const Mat3 R = random_rotation(rng);
    EXPECT_LT((rot6d_to_matrix(R.col(0), R.col(1)) - R).norm(), 1e-12);
    // Non-orthonormal columns decode to a proper rotation whose first column is a1's direction.
    const Vec3 a1(g(rng), g(rng), g(rng)), a2(g(rng), g(rng), g(rng));
    const Mat3 Q = rot6d_to_matrix(a1, a2);
    EXPECT_LT((Q.transpose() * Q - Mat3::Identity()).norm(), 1e-12);
    EXPECT_LT((Q.col(0) - a1.normalized()).norm(), 1e-12);
  }
}

TEST(Rotation, ExpLogRoundTripIncludingSmallAndNearPi) {
  std::mt19937 rng(3);
  std::normal_distribution<double> g;
  std::uniform_real_distribution<double> u(0.0, 1.0);
  const std::vector<double> angles = {0.0, 1e-12, 1e-7, 1e-4, 0.3, 1.0, 2.0, 3.0, M_PI - 1e-3, M_PI - 1e-7};
  for (double theta : angles) {
    for (int i = 0; i < 50; ++i) {
      const Vec3 axis = Vec3(g(rng), g(rng), g(rng)).normalized();
      const Vec3 v = theta * axis;
      const Vec3 back = matrix_to_axis_angle(axis_angle_to_matrix(v));
      EXPECT_LT((back - v).norm(), 1e-9) << "theta=" << theta;
    }
  }
  for (int i = 0; i < 500; ++i) {
    const Mat3 R = random_rotation(rng);
    EXPECT_LT((axis_angle_to_matrix(matrix_to_axis_angle(R)) - R).norm(), 1e-10);
  }
  (void)u;
}

TEST(Rotation, ExpMatchesEigenAngleAxis) {
  std::mt19937 rng(4);
  std::normal_distribution<double> g;
  for (int i = 0; i < 200; ++i) {
    const Vec3 v(g(rng), g(rng), g(rng));
    const Mat3 expected = Eigen::AngleAxisd(v.norm(), v.normalized()).toRotationMatrix();
    EXPECT_LT((axis_angle_to_matrix(v) - expected).norm(), 1e-12);
  }
}

TEST(Rotation, SlerpEndpointsMidpointAndGeodesic) {
  std::mt19937 rng(5);
  for (int i = 0; i < 200; ++i) {
    const Mat3 R0 = random_rotation(rng), R1 = random_rotation(rng);
    const Vec4 q0 = matrix_to_quat(R0), q1 = matrix_to_quat(R1);
    EXPECT_LT((quat_to_matrix(quat_slerp(q0, q1, 0.0)) - R0).norm(), 1e-12);
    EXPECT_LT((quat_to_matrix(quat_slerp(q0, q1, 1.0)) - R1).norm(), 1e-12);
    const Mat3 Rm = quat_to_matrix(quat_slerp(q0, q1, 0.5));
    const double total = geodesic_angle(R0, R1);
    EXPECT_NEAR(geodesic_angle(R0, Rm), 0.5 * total, 1e-9);
    EXPECT_NEAR(geodesic_angle(Rm, R1), 0.5 * total, 1e-9);
  }
}

TEST(Rotation, GeodesicAngleIsLogNorm) {
  std::mt19937 rng(6);
  for (int i = 0; i < 200; ++i) {
    const Mat3 R0 = random_rotation(rng), R1 = random_rotation(rng);
    EXPECT_NEAR(geodesic_angle(R0, R1), matrix_to_axis_angle(R0.transpose() * R1).norm(), 1e-9);
    EXPECT_NEAR(geodesic_angle(R0, R0), 0.0, 1e-7);
  }
}

TEST(Rotation, RightJacobianMatchesFiniteDifferences) {
  std::mt19937 rng(7);
  std::normal_distribution<double> g;
  for (int i = 0; i < 50; ++i) {
    const Vec3 phi(g(rng), g(rng), g(rng));
    const Mat3 Jr = so3_right_jacobian(phi);
    EXPECT_LT((Jr * so3_right_jacobian_inverse(phi) - Mat3::Identity()).norm(), 1e-10);
    const double h = 1e-6;
    for (int k = 0; k < 3; ++k) {
      Vec3 dphi = Vec3::Zero();
      dphi[k] = h;
      // exp(phi + dphi) ~= exp(phi) exp(Jr dphi)
      const Mat3 lhs = axis_angle_to_matrix(phi).transpose() * axis_angle_to_matrix(phi + dphi);
      const Vec3 w = matrix_to_axis_angle(lhs) / h;
      EXPECT_LT((w - Jr.col(k)).norm(), 1e-5);
    }
  }
}

TEST(Rotation, BatchedMatchesSingle) {
  std::mt19937 rng(8);
  const int n = 17;
  std::vector<double> R(9 * n), q(4 * n), R2(9 * n), v(3 * n), r6(6 * n);
  for (int i = 0; i < n; ++i) Eigen::Map<Mat3R>(R.data() + 9 * i) = random_rotation(rng);
  matrix_to_quat(R.data(), q.data(), n);
  quat_to_matrix(q.data(), R2.data(), n);
  matrix_to_axis_angle(R.data(), v.data(), n);
  matrix_to_rot6d(R.data(), r6.data(), n);
  for (int i = 0; i < n; ++i) {
    const Mat3 Ri = Eigen::Map<const Mat3R>(R.data() + 9 * i);
    EXPECT_LT((Eigen::Map<const Mat3R>(R2.data() + 9 * i) - Ri).norm(), 1e-12);
    EXPECT_LT((Eigen::Map<const Vec3>(v.data() + 3 * i) - matrix_to_axis_angle(Ri)).norm(), 1e-15);
    EXPECT_EQ(r6[6 * i + 1], Ri(1, 0));
    EXPECT_EQ(r6[6 * i + 3], Ri(0, 1));
  }
}

}  // namespace
}  // namespace dsr
