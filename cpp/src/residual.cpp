#include "dsr/residual.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <sstream>
#include <stdexcept>
#include <string>

#include "dsr/rotation.hpp"

namespace dsr {
namespace {

constexpr double kDegree = M_PI / 180.0;

ResidualParams::Row fill_blocks(double wrist_position, double wrist_rotation, double fingertip_position) {
  ResidualParams::Row row{};
  for (Index j = 0; j < 3; ++j) row[j] = wrist_position;
  for (Index j = 3; j < 6; ++j) row[j] = wrist_rotation;
  for (Index j = 6; j < kResidualDim; ++j) row[j] = fingertip_position;
  return row;
}

[[noreturn]] void invalid(const std::string& field, Index j, double value, const char* rule) {
  std::ostringstream s;
  s << "ResidualParams." << field;
  if (j >= 0) s << "[" << j << "]";
  s << " = " << value << ": " << rule;
  throw std::invalid_argument(s.str());
}

}  // namespace

ResidualParams::Row ResidualParams::default_scale() { return fill_blocks(0.02, 5.0 * kDegree, 0.03); }
ResidualParams::Row ResidualParams::default_lower() { return fill_blocks(-0.10, -40.0 * kDegree, -0.05); }
ResidualParams::Row ResidualParams::default_upper() { return fill_blocks(0.10, 40.0 * kDegree, 0.05); }

void ResidualParams::validate() const {
  // Written as negated comparisons so that NaN fails every rule.
  if (!(alpha > 0.0 && alpha <= 1.0)) invalid("alpha", -1, alpha, "must satisfy 0 < alpha <= 1");
  if (!(dt > 0.0 && std::isfinite(dt))) invalid("dt", -1, dt, "must be finite and > 0");
  if (!std::isfinite(action_clip)) invalid("action_clip", -1, action_clip, "must be finite (<= 0 disables it)");
  for (Index j = 0; j < kResidualDim; ++j) {
    if (!(scale[j] > 0.0 && std::isfinite(scale[j]))) invalid("scale", j, scale[j], "must be finite and > 0");
    if (!(lower[j] <= 0.0 && std::isfinite(lower[j]))) invalid("lower", j, lower[j], "must be finite and <= 0");
    if (!(upper[j] >= 0.0 && std::isfinite(upper[j]))) invalid("upper", j, upper[j], "must be finite and >= 0");
  }
}

ResidualIntegrator::ResidualIntegrator(const ResidualParams& params) : params_(params) { params_.validate(); }

void ResidualIntegrator::step(const double* u, double* u_filtered, double* delta, std::uint8_t* nonfinite,
                              Index n) const {
  const ResidualParams& p = params_;
  const bool clip_action = p.action_clip > 0.0;
  // With the action clamp disabled, an EMA of two values near DBL_MAX can round to infinity; capping the
  // filtered value keeps the state finite without affecting any realistic input.
  constexpr double kMax = std::numeric_limits<double>::max();
  for (Index i = 0; i < n; ++i) {
    const double* ui = u + kResidualDim * i;
    double* fi = u_filtered + kResidualDim * i;
    double* di = delta + kResidualDim * i;
    bool row_nonfinite = false;
    for (Index j = 0; j < kResidualDim; ++j) {
      double a = ui[j];
      if (!std::isfinite(a)) {
        row_nonfinite = true;
        a = 0.0;
      }
      if (clip_action) a = std::clamp(a, -p.action_clip, p.action_clip);
      const double f = std::clamp(p.alpha * a + (1.0 - p.alpha) * fi[j], -kMax, kMax);
      fi[j] = f;
      // The increment may overflow to +-inf for huge scales; delta itself is finite, so the sum is +-inf and
      // the clamp brings it back to a bound, never NaN.
      di[j] = std::clamp(di[j] + p.scale[j] * f * p.dt, p.lower[j], p.upper[j]);
    }
    if (nonfinite) nonfinite[i] = row_nonfinite ? 1 : 0;
  }
}

void ResidualIntegrator::apply(const double* wrist_pos_ref, const double* wrist_quat_ref,
                               const double* fingertips_ref, const double* delta, double* wrist_pos,
                               double* wrist_quat, double* fingertips, Index n) const {
  const bool world = params_.rotation_composition == RotationComposition::kWorld;
  for (Index i = 0; i < n; ++i) {
    const double* di = delta + kResidualDim * i;
    for (Index j = 0; j < 3; ++j) wrist_pos[3 * i + j] = wrist_pos_ref[3 * i + j] + di[j];
    const Mat3 R_ref = quat_to_matrix(Eigen::Map<const Vec4>(wrist_quat_ref + 4 * i));
    const Mat3 dR = axis_angle_to_matrix(Vec3(di[3], di[4], di[5]));
    Eigen::Map<Vec4>(wrist_quat + 4 * i) = matrix_to_quat(world ? Mat3(dR * R_ref) : Mat3(R_ref * dR));
    for (Index j = 0; j < 3 * kResidualFingertips; ++j) {
      fingertips[3 * kResidualFingertips * i + j] = fingertips_ref[3 * kResidualFingertips * i + j] + di[6 + j];
    }
  }
}

void reset_residual_state(const std::int64_t* env_ids, Index count, double* u_filtered, double* delta) {
  for (Index k = 0; k < count; ++k) {
    const Index i = static_cast<Index>(env_ids[k]);
    std::fill(u_filtered + kResidualDim * i, u_filtered + kResidualDim * (i + 1), 0.0);
    std::fill(delta + kResidualDim * i, delta + kResidualDim * (i + 1), 0.0);
  }
}

}  // namespace dsr
