#include "dsr/arm_kinematics.hpp"

#include <algorithm>
#include <cmath>
#include <cstdint>

#include "dsr/rotation.hpp"

namespace dsr {
namespace {

/// sin and cos of x by fdlibm's kernels after a Cody-Waite reduction by pi/2: within ~1 ulp of libm for
/// |x| <= 1e5 (joint angles), branch-free so the seven joints vectorize; libm beyond that (and for NaN).
inline void fast_sincos(double x, double& s, double& c) {
  if (!(std::abs(x) <= 1e5)) { s = std::sin(x); c = std::cos(x); return; }
  constexpr double two_over_pi = 6.36619772367581382433e-01;
  constexpr double pio2_hi = 1.57079632673412561417e+00;
  constexpr double pio2_lo = 6.07710050650619224932e-11;
  constexpr double pio2_lo2 = 2.02226624879595063154e-21;
  // Round to nearest by the 1.5 * 2^52 shift: std::nearbyint is a libm call without SSE4.1.
  constexpr double round_shift = 6755399441055744.0;
  const double k = (x * two_over_pi + round_shift) - round_shift;
  const double r = ((x - k * pio2_hi) - k * pio2_lo) - k * pio2_lo2;
  const double z = r * r;
  const double sr = r + r * z * (-1.66666666666666324348e-01 + z * (8.33333333332248946124e-03 +
                    z * (-1.98412698298579493134e-04 + z * (2.75573137070700676789e-06 +
                    z * (-2.50507602534068634195e-08 + z * 1.58969099521155010221e-10)))));
  const double cr = 1.0 - 0.5 * z + z * z * (4.16666666666666019037e-02 + z * (-1.38888888888741095749e-03 +
                    z * (2.48015872894767294178e-05 + z * (-2.75573143513906633035e-07 +
                    z * (2.08757232129817482790e-09 + z * -1.13596475577881948265e-11)))));
  const long quadrant = static_cast<long>(k) & 3;
  switch (quadrant) {
    case 0: s = sr; c = cr; break;
    case 1: s = cr; c = -sr; break;
    case 2: s = -sr; c = -cr; break;
    default: s = -cr; c = sr; break;
  }
}

/// Right-multiplies (R, p) by RotX(alpha) TransX(a) RotZ(q) TransZ(d). Working on columns costs a few dozen
/// flops instead of a 3x3 product; the operation order is the one the NumPy reference uses.
inline void dh_step(Mat3& R, Vec3& p, double a, double d, double cos_alpha, double sin_alpha, double cos_q,
                    double sin_q) {
  const Vec3 c0 = R.col(0);
  p += a * c0;
  const Vec3 y = cos_alpha * R.col(1) + sin_alpha * R.col(2);
  const Vec3 z = cos_alpha * R.col(2) - sin_alpha * R.col(1);
  R.col(0) = cos_q * c0 + sin_q * y;
  R.col(1) = cos_q * y - sin_q * c0;
  R.col(2) = z;
  p += d * z;
}

/// dq = J^T (J J^T + lambda2 I)^{-1} e. Only the lower triangle of the symmetric 6x6 system is formed, and it is
/// factored by an unrolled Cholesky: Eigen's LLT runs its generic loop with dynamic-size blocks even on fixed
/// 6x6 matrices, which costs more than the arithmetic here.
inline void damped_step(const ArmJacobian& J, const Vec6& e, double lambda2, ArmVector& dq) {
  constexpr int n = 6;
  double L[n][n];
  for (int r = 0; r < n; ++r) {
    for (int c = 0; c <= r; ++c) {
      double sum = 0.0;
      for (int k = 0; k < kArmJoints; ++k) sum += J(r, k) * J(c, k);
      L[r][c] = sum;
    }
    L[r][r] += lambda2;
  }
  double inv_diag[n];
  for (int c = 0; c < n; ++c) {
    double diag = L[c][c];
    for (int k = 0; k < c; ++k) diag -= L[c][k] * L[c][k];
    const double l = std::sqrt(diag);
    L[c][c] = l;
    inv_diag[c] = 1.0 / l;
    for (int r = c + 1; r < n; ++r) {
      double v = L[r][c];
      for (int k = 0; k < c; ++k) v -= L[r][k] * L[c][k];
      L[r][c] = v * inv_diag[c];
    }
  }
  double y[n];
  for (int r = 0; r < n; ++r) {
    double v = e[r];
    for (int k = 0; k < r; ++k) v -= L[r][k] * y[k];
    y[r] = v * inv_diag[r];
  }
  for (int r = n - 1; r >= 0; --r) {
    double v = y[r];
    for (int k = r + 1; k < n; ++k) v -= L[k][r] * y[k];
    y[r] = v * inv_diag[r];
  }
  dq = J.transpose() * Eigen::Map<const Vec6>(y);
}

}  // namespace

ArmModel::ArmModel(const ArmDescription& description, const Pose& T_base_to_world, const Pose& T_tool_to_flange)
    : T_base_to_world_(T_base_to_world), T_tool_to_flange_(T_tool_to_flange) {
  for (int i = 0; i < kArmJoints; ++i) {
    const DHParameters& dh = description.joints[i];
    a_[i] = dh.a;
    d_[i] = dh.d;
    cos_alpha_[i] = std::cos(dh.alpha);
    sin_alpha_[i] = std::sin(dh.alpha);
    q_min_[i] = description.limits[i].q_min;
    q_max_[i] = description.limits[i].q_max;
  }
  flange_a_ = description.flange.a;
  flange_d_ = description.flange.d;
  flange_cos_alpha_ = std::cos(description.flange.alpha);
  flange_sin_alpha_ = std::sin(description.flange.alpha);
}

void ArmModel::forward_kinematics(const ArmVector& q, ArmData& data) const {
  Mat3 R = T_base_to_world_.R;
  Vec3 p = T_base_to_world_.t;
  double cos_q[kArmJoints], sin_q[kArmJoints];
  for (int i = 0; i < kArmJoints; ++i) fast_sincos(q[i], sin_q[i], cos_q[i]);
  for (int i = 0; i < kArmJoints; ++i) {
    dh_step(R, p, a_[i], d_[i], cos_alpha_[i], sin_alpha_[i], cos_q[i], sin_q[i]);
    data.joint_axes.col(i) = R.col(2);
    data.joint_origins.col(i) = p;
  }
  dh_step(R, p, flange_a_, flange_d_, flange_cos_alpha_, flange_sin_alpha_, 1.0, 0.0);
  data.T_flange_to_world.R = R;
  data.T_flange_to_world.t = p;
  data.T_tool_to_world.R = R * T_tool_to_flange_.R;
  data.T_tool_to_world.t = p + R * T_tool_to_flange_.t;
}

void ArmModel::jacobian(const ArmData& data, ArmJacobian& J) const {
  const Vec3& p_tool = data.T_tool_to_world.t;
  for (int i = 0; i < kArmJoints; ++i) {
    const Vec3 axis = data.joint_axes.col(i);
    J.block<3, 1>(0, i) = axis.cross(p_tool - data.joint_origins.col(i));
    J.block<3, 1>(3, i) = axis;
  }
}

ArmIkResult ArmModel::solve_ik(const Mat3& R_target_to_world, const Vec3& p_target_in_world, ArmVector& q,
                               ArmData& data, const ArmIkSettings& settings, bool data_holds_q) const {
  ArmIkResult result;
  q = q.cwiseMax(q_min_).cwiseMin(q_max_);
  ArmJacobian J;
  const double damping2 = settings.damping * settings.damping;
  for (int it = 0;; ++it) {
    // Every exit below leaves data = FK(q), which is what lets a chained solve skip its first evaluation.
    if (it > 0 || !data_holds_q) forward_kinematics(q, data);
    const Vec3 e_pos = p_target_in_world - data.T_tool_to_world.t;
    const Vec3 e_rot = matrix_to_axis_angle(R_target_to_world * data.T_tool_to_world.R.transpose());
    const double pos_err2 = e_pos.squaredNorm();
    const double rot_err2 = e_rot.squaredNorm();
    result.position_error = std::sqrt(pos_err2);
    result.rotation_error = std::sqrt(rot_err2);
    if (result.position_error < settings.tol_position && result.rotation_error < settings.tol_rotation) {
      result.converged = true;
      break;
    }
    if (it == settings.max_iterations) break;

    jacobian(data, J);
    Vec6 e;
    e << e_pos, e_rot;
    const double lambda2 = damping2 + settings.error_damping * 0.5 * (pos_err2 + rot_err2);
    // Joints on a limit are the only candidates for locking; most iterations have none, and then one solve is
    // the whole step.
    std::uint32_t at_limit = 0;
    for (int j = 0; j < kArmJoints; ++j) {
      if (q[j] <= q_min_[j] || q[j] >= q_max_[j]) at_limit |= 1u << j;
    }
    ArmVector dq;
    damped_step(J, e, lambda2, dq);
    if (at_limit != 0) {
      // Lock the joints that sit on a limit and that the step would push further out, then re-solve without them.
      ArmJacobian J_free = J;
      std::uint32_t locked = 0;
      for (int pass = 0; pass < kArmJoints; ++pass) {
        bool any_new = false;
        for (int j = 0; j < kArmJoints; ++j) {
          const std::uint32_t bit = 1u << j;
          if ((at_limit & bit) && !(locked & bit) &&
              ((q[j] <= q_min_[j] && dq[j] < 0.0) || (q[j] >= q_max_[j] && dq[j] > 0.0))) {
            locked |= bit;
            J_free.col(j).setZero();
            any_new = true;
          }
        }
        // The reference solves at most kArmJoints times per step; keep its last dq when the cap is reached.
        if (!any_new || pass == kArmJoints - 1) break;
        damped_step(J_free, e, lambda2, dq);
      }
    }
    const double largest = dq.cwiseAbs().maxCoeff();
    if (largest > settings.max_step) dq *= settings.max_step / largest;
    q = (q + dq).cwiseMax(q_min_).cwiseMin(q_max_);
    ++result.iterations;
  }
  return result;
}

void ArmModel::fk(const double* q, double* tool_pos, double* tool_quat, double* flange_pos, double* flange_quat,
                  Index n) const {
  ArmData data;
  for (Index i = 0; i < n; ++i) {
    forward_kinematics(Eigen::Map<const ArmVector>(q + kArmJoints * i), data);
    Eigen::Map<Vec3>(tool_pos + 3 * i) = data.T_tool_to_world.t;
    Eigen::Map<Vec4>(tool_quat + 4 * i) = matrix_to_quat(data.T_tool_to_world.R);
    if (flange_pos) Eigen::Map<Vec3>(flange_pos + 3 * i) = data.T_flange_to_world.t;
    if (flange_quat) Eigen::Map<Vec4>(flange_quat + 4 * i) = matrix_to_quat(data.T_flange_to_world.R);
  }
}

void ArmModel::jacobian(const double* q, double* J, Index n) const {
  ArmData data;
  ArmJacobian Ji;
  for (Index i = 0; i < n; ++i) {
    forward_kinematics(Eigen::Map<const ArmVector>(q + kArmJoints * i), data);
    jacobian(data, Ji);
    Eigen::Map<Eigen::Matrix<double, 6, kArmJoints, Eigen::RowMajor>>(J + 6 * kArmJoints * i) = Ji;
  }
}

void ArmModel::ik(const double* target_pos, const double* target_quat, const double* q_init,
                  const ArmIkSettings& settings, double* q, double* pos_err, double* rot_err,
                  std::int32_t* iterations, std::uint8_t* converged, Index n) const {
  ArmData data;
  for (Index i = 0; i < n; ++i) {
    ArmVector qi = Eigen::Map<const ArmVector>(q_init + kArmJoints * i);
    const ArmIkResult r = solve_ik(quat_to_matrix(Vec4(Eigen::Map<const Vec4>(target_quat + 4 * i))),
                                   Eigen::Map<const Vec3>(target_pos + 3 * i), qi, data, settings);
    Eigen::Map<ArmVector>(q + kArmJoints * i) = qi;
    pos_err[i] = r.position_error;
    rot_err[i] = r.rotation_error;
    iterations[i] = r.iterations;
    converged[i] = r.converged ? 1 : 0;
  }
}

}  // namespace dsr
