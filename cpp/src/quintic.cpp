#include "dsr/quintic.hpp"

#include <cmath>
#include <sstream>
#include <stdexcept>

#include "dsr/rotation.hpp"

namespace dsr {
namespace {

/// The blend b(s) = 6 s^3 - 8 s^4 + 3 s^5 and its first two derivatives with respect to s.
struct Blend {
  double b, db, ddb;
  explicit Blend(double s)
      : b(s * s * s * (6.0 + s * (-8.0 + 3.0 * s))),
        db(s * s * (18.0 + s * (-32.0 + 15.0 * s))),
        ddb(s * (36.0 + s * (-96.0 + 60.0 * s))) {}
};

/// Sample time fraction s_k = k / S; exactly 1 at k = S so that the last sample is the target.
inline double sample_fraction(Index k, Index substeps) {
  return static_cast<double>(k) / static_cast<double>(substeps);
}

}  // namespace

void QuinticTiming::validate() const {
  if (!(duration > 0.0 && std::isfinite(duration))) {
    std::ostringstream s;
    s << "duration = " << duration << ": must be finite and > 0";
    throw std::invalid_argument(s.str());
  }
  if (substeps < 1) {
    throw std::invalid_argument("substeps = " + std::to_string(substeps) + ": must be >= 1");
  }
}

void quintic_positions(const double* p0, const double* v0, const double* p1, Index n, Index dim,
                       const QuinticTiming& timing, double* pos, double* vel, double* acc, double* v1) {
  const double T = timing.duration;
  const Index S = timing.substeps;
  for (Index i = 0; i < n; ++i) {
    const double* a = p0 + dim * i;
    const double* v = v0 + dim * i;
    const double* c = p1 + dim * i;
    for (Index d = 0; d < dim; ++d) v1[dim * i + d] = (c[d] - a[d]) / T;
    for (Index k = 1; k <= S; ++k) {
      const double s = sample_fraction(k, S);
      const Blend w(s);
      const Index row = (S * i + (k - 1)) * dim;
      for (Index d = 0; d < dim; ++d) {
        const double e = c[d] - a[d];
        pos[row + d] = a[d] + e * w.b + v[d] * T * (s - w.b);
        vel[row + d] = (e / T) * w.db + v[d] * (1.0 - w.db);
        if (acc) acc[row + d] = (e / T - v[d]) * w.ddb / T;
      }
    }
  }
}

void quintic_rotations(const double* q0_wxyz, const double* w0, const double* q1_wxyz, Index n,
                       const QuinticTiming& timing, double* quat_wxyz, double* ang_vel, double* w1) {
  const double T = timing.duration;
  const Index S = timing.substeps;
  for (Index i = 0; i < n; ++i) {
    const Mat3 R0 = quat_to_matrix(Eigen::Map<const Vec4>(q0_wxyz + 4 * i));
    const Mat3 R1 = quat_to_matrix(Eigen::Map<const Vec4>(q1_wxyz + 4 * i));
    const Vec3 phi_end = matrix_to_axis_angle(R0.transpose() * R1);
    const Vec3 omega0(w0[3 * i], w0[3 * i + 1], w0[3 * i + 2]);
    Eigen::Map<Vec3>(w1 + 3 * i) = phi_end / T;
    for (Index k = 1; k <= S; ++k) {
      const double s = sample_fraction(k, S);
      const Blend w(s);
      const Vec3 phi = phi_end * w.b + omega0 * (T * (s - w.b));
      const Vec3 phi_dot = (phi_end / T) * w.db + omega0 * (1.0 - w.db);
      const Index row = S * i + (k - 1);
      Eigen::Map<Vec4>(quat_wxyz + 4 * row) = matrix_to_quat(R0 * axis_angle_to_matrix(phi));
      Eigen::Map<Vec3>(ang_vel + 3 * row) = so3_right_jacobian(phi) * phi_dot;
    }
  }
}

}  // namespace dsr
