#include "dsr/rotation.hpp"

#include <algorithm>
#include <cmath>

namespace dsr {
namespace {

inline Mat3 skew(const Vec3& v) {
  Mat3 K;
  K << 0.0, -v.z(), v.y(), v.z(), 0.0, -v.x(), -v.y(), v.x(), 0.0;
  return K;
}

inline Vec3 vee_antisymmetric(const Mat3& R) {
  return Vec3(R(2, 1) - R(1, 2), R(0, 2) - R(2, 0), R(1, 0) - R(0, 1));
}

inline Mat3 load_mat(const double* p) { return Eigen::Map<const Mat3R>(p); }
inline void store_mat(const Mat3& R, double* p) { Eigen::Map<Mat3R> m(p); m = R; }

// Below this angle the closed forms lose precision and the Taylor series are exact to double precision.
constexpr double kSmallAngle = 1e-4;

}  // namespace

Mat3 rot6d_to_matrix(const Vec3& a1, const Vec3& a2) {
  const Vec3 b1 = a1.normalized();
  const Vec3 b2 = (a2 - b1.dot(a2) * b1).normalized();
  Mat3 R;
  R.col(0) = b1;
  R.col(1) = b2;
  R.col(2) = b1.cross(b2);
  return R;
}

Mat3 quat_to_matrix(const Vec4& q_wxyz) {
  const Vec4 q = q_wxyz.normalized();
  const double w = q[0], x = q[1], y = q[2], z = q[3];
  Mat3 R;
  R << 1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),  //
      2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),   //
      2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y);
  return R;
}

Vec4 matrix_to_quat(const Mat3& R) {
  const double trace = R.trace();
  Vec4 q;
  if (trace >= R(0, 0) && trace >= R(1, 1) && trace >= R(2, 2)) {
    const double s = 2.0 * std::sqrt(1.0 + trace);
    q << 0.25 * s, (R(2, 1) - R(1, 2)) / s, (R(0, 2) - R(2, 0)) / s, (R(1, 0) - R(0, 1)) / s;
  } else if (R(0, 0) >= R(1, 1) && R(0, 0) >= R(2, 2)) {
    const double s = 2.0 * std::sqrt(1.0 + R(0, 0) - R(1, 1) - R(2, 2));
    q << (R(2, 1) - R(1, 2)) / s, 0.25 * s, (R(0, 1) + R(1, 0)) / s, (R(0, 2) + R(2, 0)) / s;
  } else if (R(1, 1) >= R(2, 2)) {
    const double s = 2.0 * std::sqrt(1.0 + R(1, 1) - R(0, 0) - R(2, 2));
    q << (R(0, 2) - R(2, 0)) / s, (R(0, 1) + R(1, 0)) / s, 0.25 * s, (R(1, 2) + R(2, 1)) / s;
  } else {
    const double s = 2.0 * std::sqrt(1.0 + R(2, 2) - R(0, 0) - R(1, 1));
    q << (R(1, 0) - R(0, 1)) / s, (R(0, 2) + R(2, 0)) / s, (R(1, 2) + R(2, 1)) / s, 0.25 * s;
  }
  q.normalize();
  if (q[0] < 0.0) q = -q;
  return q;
}

Mat3 axis_angle_to_matrix(const Vec3& rotvec) {
  const double theta2 = rotvec.squaredNorm();
  double a, b;  // sin(theta)/theta, (1 - cos(theta))/theta^2
  if (theta2 < kSmallAngle * kSmallAngle) {
    a = 1.0 - theta2 / 6.0 + theta2 * theta2 / 120.0;
    b = 0.5 - theta2 / 24.0 + theta2 * theta2 / 720.0;
  } else {
    const double theta = std::sqrt(theta2);
    a = std::sin(theta) / theta;
    b = (1.0 - std::cos(theta)) / theta2;
  }
  const Mat3 K = skew(rotvec);
  return Mat3::Identity() + a * K + b * K * K;
}

Vec3 matrix_to_axis_angle(const Mat3& R) {
  const Vec3 v = vee_antisymmetric(R);  // 2 sin(theta) axis
  const double s = 0.5 * v.norm();
  const double c = std::clamp(0.5 * (R.trace() - 1.0), -1.0, 1.0);
  const double theta = std::atan2(s, c);
  if (theta < kSmallAngle) {
    return (0.5 + theta * theta / 12.0) * v;  // theta / (2 sin theta), to O(theta^4)
  }
  if (c > -0.99) {
    return (theta / (2.0 * s)) * v;
  }
  // Near pi the antisymmetric part vanishes: recover the axis from the symmetric part (1 - c) n n^T.
  const Mat3 B = 0.5 * (R + R.transpose()) - c * Mat3::Identity();
  Index k;
  B.diagonal().maxCoeff(&k);
  Vec3 axis = B.col(k).normalized();
  if (axis.dot(v) < 0.0) axis = -axis;
  return theta * axis;
}

Vec4 quat_slerp(const Vec4& q0_wxyz, const Vec4& q1_wxyz, double t) {
  const Vec4 q0 = q0_wxyz.normalized();
  Vec4 q1 = q1_wxyz.normalized();
  double dot = q0.dot(q1);
  if (dot < 0.0) {
    q1 = -q1;
    dot = -dot;
  }
  Vec4 q;
  if (dot > 1.0 - 1e-12) {
    q = ((1.0 - t) * q0 + t * q1).normalized();
  } else {
    const double omega = std::acos(std::min(dot, 1.0));
    const double sin_omega = std::sin(omega);
    q = (std::sin((1.0 - t) * omega) / sin_omega) * q0 + (std::sin(t * omega) / sin_omega) * q1;
    q.normalize();
  }
  if (q[0] < 0.0) q = -q;
  return q;
}

double geodesic_angle(const Mat3& R0, const Mat3& R1) {
  const Mat3 A = R0.transpose() * R1;
  const double s = 0.5 * vee_antisymmetric(A).norm();
  const double c = 0.5 * (A.trace() - 1.0);
  return std::atan2(s, c);
}

Mat3 so3_right_jacobian(const Vec3& rotvec) {
  const double theta2 = rotvec.squaredNorm();
  double b, c;  // (1 - cos)/theta^2, (theta - sin)/theta^3
  if (theta2 < kSmallAngle * kSmallAngle) {
    b = 0.5 - theta2 / 24.0;
    c = 1.0 / 6.0 - theta2 / 120.0;
  } else {
    const double theta = std::sqrt(theta2);
    b = (1.0 - std::cos(theta)) / theta2;
    c = (theta - std::sin(theta)) / (theta2 * theta);
  }
  const Mat3 K = skew(rotvec);
  return Mat3::Identity() - b * K + c * K * K;
}

Mat3 so3_right_jacobian_inverse(const Vec3& rotvec) {
  const double theta2 = rotvec.squaredNorm();
  double e;  // 1/theta^2 - (1 + cos)/(2 theta sin)
  if (theta2 < kSmallAngle * kSmallAngle) {
    e = 1.0 / 12.0 + theta2 / 720.0;
  } else {
    const double theta = std::sqrt(theta2);
    e = 1.0 / theta2 - (1.0 + std::cos(theta)) / (2.0 * theta * std::sin(theta));
  }
  const Mat3 K = skew(rotvec);
  return Mat3::Identity() + 0.5 * K + e * K * K;
}

// ---- batched ----------------------------------------------------------------------------------------------

void rot6d_to_matrix(const double* rot6d, double* R, Index n) {
  for (Index i = 0; i < n; ++i) {
    const double* r = rot6d + 6 * i;
    store_mat(rot6d_to_matrix(Vec3(r[0], r[1], r[2]), Vec3(r[3], r[4], r[5])), R + 9 * i);
  }
}

void matrix_to_rot6d(const double* R, double* rot6d, Index n) {
  for (Index i = 0; i < n; ++i) {
    const double* m = R + 9 * i;  // row-major: m[3 * row + col]
    double* r = rot6d + 6 * i;
    r[0] = m[0]; r[1] = m[3]; r[2] = m[6];
    r[3] = m[1]; r[4] = m[4]; r[5] = m[7];
  }
}

void quat_to_matrix(const double* q_wxyz, double* R, Index n) {
  for (Index i = 0; i < n; ++i) store_mat(quat_to_matrix(Eigen::Map<const Vec4>(q_wxyz + 4 * i)), R + 9 * i);
}

void matrix_to_quat(const double* R, double* q_wxyz, Index n) {
  for (Index i = 0; i < n; ++i) Eigen::Map<Vec4>(q_wxyz + 4 * i) = matrix_to_quat(load_mat(R + 9 * i));
}

void axis_angle_to_matrix(const double* rotvec, double* R, Index n) {
  for (Index i = 0; i < n; ++i) store_mat(axis_angle_to_matrix(Eigen::Map<const Vec3>(rotvec + 3 * i)), R + 9 * i);
}

void matrix_to_axis_angle(const double* R, double* rotvec, Index n) {
  for (Index i = 0; i < n; ++i) Eigen::Map<Vec3>(rotvec + 3 * i) = matrix_to_axis_angle(load_mat(R + 9 * i));
}

void quat_slerp(const double* q0_wxyz, const double* q1_wxyz, const double* t, double* q_wxyz, Index n) {
  for (Index i = 0; i < n; ++i) {
    Eigen::Map<Vec4>(q_wxyz + 4 * i) =
        quat_slerp(Eigen::Map<const Vec4>(q0_wxyz + 4 * i), Eigen::Map<const Vec4>(q1_wxyz + 4 * i), t[i]);
  }
}

void geodesic_angle(const double* R0, const double* R1, double* angle, Index n) {
  for (Index i = 0; i < n; ++i) angle[i] = geodesic_angle(load_mat(R0 + 9 * i), load_mat(R1 + 9 * i));
}

}  // namespace dsr
