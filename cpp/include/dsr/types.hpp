/// @file types.hpp
/// @brief Common types of the batched kernels.
///
/// Every batched kernel takes (N, ...) float64 arrays stored row-major and contiguous, passed as raw pointers
/// with the batch size N, and writes into caller-allocated outputs. Kernels allocate nothing per call.
#pragma once

#include <Eigen/Core>
#include <Eigen/Geometry>

namespace dsr {

using Index = Eigen::Index;
using Vec3 = Eigen::Vector3d;
using Vec4 = Eigen::Vector4d;
using Vec6 = Eigen::Matrix<double, 6, 1>;
using Mat3 = Eigen::Matrix3d;
using Quat = Eigen::Quaterniond;
/// A row-major 3x3 matrix, the memory layout of one (3, 3) row of a batched NumPy array.
using Mat3R = Eigen::Matrix<double, 3, 3, Eigen::RowMajor>;

/// A rigid transform (rotation, translation). T_a_to_b maps points of frame a into frame b: p_b = R p_a + t.
struct Pose {
  Mat3 R = Mat3::Identity();
  Vec3 t = Vec3::Zero();

  Pose() = default;
  Pose(const Mat3& rotation, const Vec3& translation) : R(rotation), t(translation) {}

  /// Composition (this * other): applies other first.
  Pose operator*(const Pose& other) const { return Pose(R * other.R, R * other.t + t); }
  Vec3 operator*(const Vec3& p) const { return R * p + t; }
  Pose inverse() const { return Pose(R.transpose(), -(R.transpose() * t)); }
};

}  // namespace dsr
