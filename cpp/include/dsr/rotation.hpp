/// @file rotation.hpp
/// @brief Rotation representations: 6D, quaternion (wxyz), axis-angle (exp/log), slerp, geodesic angle.
///
/// Conventions:
/// - The 6D representation is the first two columns of the rotation matrix (Zhou et al. 2019), stored
///   column after column: [R00, R10, R20, R01, R11, R21]. Decoding uses Gram-Schmidt.
/// - Quaternions are [w, x, y, z] (MuJoCo's order). Outputs have w >= 0.
/// - Axis-angle is the rotation vector theta * axis, with theta in [0, pi].
/// - Matrices are row-major (3, 3).
///
/// Each function has a single-item form on Eigen types and a batched form over N contiguous rows.
#pragma once

#include "dsr/types.hpp"

namespace dsr {

// ---- single item -------------------------------------------------------------------------------------------

/// Gram-Schmidt decoding of the 6D representation (columns a1, a2) into a rotation matrix.
/// The columns need not be orthonormal; they must be linearly independent.
Mat3 rot6d_to_matrix(const Vec3& a1, const Vec3& a2);

/// Rotation matrix from a unit quaternion [w, x, y, z] (normalized first).
Mat3 quat_to_matrix(const Vec4& q_wxyz);

/// Unit quaternion [w, x, y, z] with w >= 0 from a rotation matrix (Shepperd's method).
Vec4 matrix_to_quat(const Mat3& R);

/// Exponential map so(3) -> SO(3) (Rodrigues), accurate near zero angle.
Mat3 axis_angle_to_matrix(const Vec3& rotvec);

/// Logarithm SO(3) -> so(3), accurate near 0 and near pi.
Vec3 matrix_to_axis_angle(const Mat3& R);

/// Spherical linear interpolation along the shortest arc, t in [0, 1] (t outside extrapolates).
Vec4 quat_slerp(const Vec4& q0_wxyz, const Vec4& q1_wxyz, double t);

/// Geodesic angle between two rotations, in [0, pi].
double geodesic_angle(const Mat3& R0, const Mat3& R1);

/// Right Jacobian of SO(3) at rotvec: d/dt exp(phi(t)) = exp(phi) [J_r(phi) phi']^.
Mat3 so3_right_jacobian(const Vec3& rotvec);

/// Inverse of so3_right_jacobian.
Mat3 so3_right_jacobian_inverse(const Vec3& rotvec);

// ---- batched (N rows, row-major, contiguous) ---------------------------------------------------------------

/// rot6d (N, 6) -> R (N, 3, 3).
void rot6d_to_matrix(const double* rot6d, double* R, Index n);
/// R (N, 3, 3) -> rot6d (N, 6).
void matrix_to_rot6d(const double* R, double* rot6d, Index n);
/// q (N, 4) wxyz -> R (N, 3, 3).
void quat_to_matrix(const double* q_wxyz, double* R, Index n);
/// R (N, 3, 3) -> q (N, 4) wxyz, w >= 0.
void matrix_to_quat(const double* R, double* q_wxyz, Index n);
/// rotvec (N, 3) -> R (N, 3, 3).
void axis_angle_to_matrix(const double* rotvec, double* R, Index n);
/// R (N, 3, 3) -> rotvec (N, 3).
void matrix_to_axis_angle(const double* R, double* rotvec, Index n);
/// q0, q1 (N, 4), t (N) -> q (N, 4).
void quat_slerp(const double* q0_wxyz, const double* q1_wxyz, const double* t, double* q_wxyz, Index n);
/// R0, R1 (N, 3, 3) -> angle (N).
void geodesic_angle(const double* R0, const double* R1, double* angle, Index n);

}  // namespace dsr
