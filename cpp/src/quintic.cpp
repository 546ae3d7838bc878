#include "dsr/quintic.hpp"

#include <algorithm>
#include <cmath>
#include <sstream>
#include <stdexcept>

namespace dsr {
namespace {

/// Blend coefficients of up to kBlendChunk consecutive samples, computed once per call because they depend
/// only on the sample index (stack storage: no heap allocation, any number of substeps is processed in chunks).
constexpr Index kBlendChunk = 32;

struct BlendTable {
  Index count = 0;
  double s[kBlendChunk];             // s_k = k / S
  double b[kBlendChunk];             // b(s_k) = 6 s^3 - 8 s^4 + 3 s^5
  double s_minus_b[kBlendChunk];     // s_k - b(s_k)
  double T_s_minus_b[kBlendChunk];   // T (s_k - b(s_k))
  double db[kBlendChunk];            // b'(s_k)
  double one_minus_db[kBlendChunk];  // 1 - b'(s_k)
  double ddb[kBlendChunk];           // b''(s_k)

  /// Samples k = first..first + count - 1 (1-based k, s_k exactly 1 at k = S so the last sample is the target).
  void fill(Index first, Index substeps, double T) {
    count = std::min(kBlendChunk, substeps - first + 1);
    for (Index j = 0; j < count; ++j) {
      const double sj = static_cast<double>(first + j) / static_cast<double>(substeps);
      s[j] = sj;
      b[j] = sj * sj * sj * (6.0 + sj * (-8.0 + 3.0 * sj));
      db[j] = sj * sj * (18.0 + sj * (-32.0 + 15.0 * sj));
      ddb[j] = sj * (36.0 + sj * (-96.0 + 60.0 * sj));
      s_minus_b[j] = sj - b[j];
      T_s_minus_b[j] = T * (sj - b[j]);
      one_minus_db[j] = 1.0 - db[j];
    }
  }
};

// Below this angle the closed forms lose precision and the Taylor series are exact to double precision
// (the same threshold as rotation.cpp).
constexpr double kSmallAngle = 1e-4;

/// Hamilton product a (x) b of quaternions [w, x, y, z].
inline void quat_multiply(const double* a, const double* b, double* out) {
  out[0] = a[0] * b[0] - a[1] * b[1] - a[2] * b[2] - a[3] * b[3];
  out[1] = a[0] * b[1] + a[1] * b[0] + a[2] * b[3] - a[3] * b[2];
  out[2] = a[0] * b[2] - a[1] * b[3] + a[2] * b[0] + a[3] * b[1];
  out[3] = a[0] * b[3] + a[1] * b[2] - a[2] * b[1] + a[3] * b[0];
}

inline void load_unit_quat(const double* q, double* out) {
  const double norm = std::sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]);
  for (int j = 0; j < 4; ++j) out[j] = q[j] / norm;
}

/// log of the unit quaternion q (rotation vector in [0, pi] times the axis), along the shortest arc: the sign
/// of q is chosen with w >= 0 so that the angle 2 atan2(|v|, w) is at most pi. Well conditioned near 0 and
/// near pi alike (unlike the log of a matrix, no branch is needed near pi).
inline void quat_log(double w, double x, double y, double z, double* rotvec) {
  if (w < 0.0) {
    w = -w; x = -x; y = -y; z = -z;
  }
  const double vnorm2 = x * x + y * y + z * z;
  double scale;  // theta / |v|
  if (vnorm2 < 0.25 * kSmallAngle * kSmallAngle) {
    // 2 atan(r) / (r w) with r = |v| / w, to O(r^6).
    const double r2 = vnorm2 / (w * w);
    scale = (2.0 / w) * (1.0 - r2 / 3.0 + r2 * r2 / 5.0);
  } else {
    const double vnorm = std::sqrt(vnorm2);
    scale = 2.0 * std::atan2(vnorm, w) / vnorm;
  }
  rotvec[0] = scale * x;
  rotvec[1] = scale * y;
  rotvec[2] = scale * z;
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
  BlendTable blend;
  // Per-row terms shared by all samples, for up to kDimChunk coordinates at a time (stack storage).
  constexpr Index kDimChunk = 64;
  double e[kDimChunk], v_T[kDimChunk];
  // The expressions below are evaluated in the same order as the NumPy reference, so that precomputing the
  // blend, e = p1 - p0, v0 T and e / T (stored as v1) changes no rounding.
  for (Index first = 1; first <= S; first += kBlendChunk) {
    blend.fill(first, S, T);
    for (Index i = 0; i < n; ++i) {
      for (Index d0 = 0; d0 < dim; d0 += kDimChunk) {
        const Index m = std::min(kDimChunk, dim - d0);
        const double* a = p0 + dim * i + d0;
        const double* v = v0 + dim * i + d0;
        const double* c = p1 + dim * i + d0;
        double* e_over_T = v1 + dim * i + d0;
        for (Index d = 0; d < m; ++d) {
          e[d] = c[d] - a[d];
          v_T[d] = v[d] * T;
          e_over_T[d] = e[d] / T;
        }
        for (Index j = 0; j < blend.count; ++j) {
          const Index row = (S * i + (first - 1 + j)) * dim + d0;
          const double b = blend.b[j], s_minus_b = blend.s_minus_b[j], db = blend.db[j],
                       one_minus_db = blend.one_minus_db[j];
          double* out_pos = pos + row;
          double* out_vel = vel + row;
          for (Index d = 0; d < m; ++d) {
            out_pos[d] = a[d] + e[d] * b + v_T[d] * s_minus_b;
            out_vel[d] = e_over_T[d] * db + v[d] * one_minus_db;
          }
          if (acc) {
            const double ddb = blend.ddb[j];
            double* out_acc = acc + row;
            for (Index d = 0; d < m; ++d) out_acc[d] = (e_over_T[d] - v[d]) * ddb / T;
          }
        }
      }
    }
  }
}

void quintic_rotations(const double* q0_wxyz, const double* w0, const double* q1_wxyz, Index n,
                       const QuinticTiming& timing, double* quat_wxyz, double* ang_vel, double* w1) {
  const double T = timing.duration;
  const Index S = timing.substeps;
  BlendTable blend;
  for (Index first = 1; first <= S; first += kBlendChunk) {
    blend.fill(first, S, T);
    for (Index i = 0; i < n; ++i) {
      double q0[4], q1[4], rel[4], phi_end[3];
      load_unit_quat(q0_wxyz + 4 * i, q0);
      load_unit_quat(q1_wxyz + 4 * i, q1);
      // log(R0^T R1) from the relative quaternion q0^* (x) q1.
      const double q0_conj[4] = {q0[0], -q0[1], -q0[2], -q0[3]};
      quat_multiply(q0_conj, q1, rel);
      quat_log(rel[0], rel[1], rel[2], rel[3], phi_end);
      const double* omega0 = w0 + 3 * i;
      double* phi_end_over_T = w1 + 3 * i;
      for (int d = 0; d < 3; ++d) phi_end_over_T[d] = phi_end[d] / T;

      for (Index j = 0; j < blend.count; ++j) {
        const double b = blend.b[j], T_s_minus_b = blend.T_s_minus_b[j], db = blend.db[j],
                     one_minus_db = blend.one_minus_db[j];
        double phi[3], phi_dot[3];
        for (int d = 0; d < 3; ++d) {
          phi[d] = phi_end[d] * b + omega0[d] * T_s_minus_b;
          phi_dot[d] = phi_end_over_T[d] * db + omega0[d] * one_minus_db;
        }
        const double theta2 = phi[0] * phi[0] + phi[1] * phi[1] + phi[2] * phi[2];
        // One sincos of theta / 2 serves exp and J_r: sin(theta) = 2 sh ch, 1 - cos(theta) = 2 sh^2.
        double cos_half, sin_half_over_theta, jb, jc;  // jb = (1 - cos)/theta^2, jc = (theta - sin)/theta^3
        if (theta2 < kSmallAngle * kSmallAngle) {
          cos_half = 1.0 - theta2 / 8.0 + theta2 * theta2 / 384.0;
          sin_half_over_theta = 0.5 - theta2 / 48.0 + theta2 * theta2 / 3840.0;
          jb = 0.5 - theta2 / 24.0;
          jc = 1.0 / 6.0 - theta2 / 120.0;
        } else {
          const double theta = std::sqrt(theta2);
          const double sin_half = std::sin(0.5 * theta);
          cos_half = std::cos(0.5 * theta);
          sin_half_over_theta = sin_half / theta;
          jb = 2.0 * sin_half_over_theta * sin_half_over_theta;
          jc = (theta - 2.0 * sin_half * cos_half) / (theta2 * theta);
        }
        const Index row = S * i + (first - 1 + j);

        // R(t) = R0 exp(phi): q0 (x) [cos(theta/2), sin(theta/2) phi / theta].
        const double q_exp[4] = {cos_half, sin_half_over_theta * phi[0], sin_half_over_theta * phi[1],
                                 sin_half_over_theta * phi[2]};
        double* q = quat_wxyz + 4 * row;
        quat_multiply(q0, q_exp, q);
        if (q[0] < 0.0) {
          for (int d = 0; d < 4; ++d) q[d] = -q[d];
        }

        // J_r(phi) phi' = phi' - jb phi x phi' + jc phi x (phi x phi').
        const double c1[3] = {phi[1] * phi_dot[2] - phi[2] * phi_dot[1], phi[2] * phi_dot[0] - phi[0] * phi_dot[2],
                              phi[0] * phi_dot[1] - phi[1] * phi_dot[0]};
        const double c2[3] = {phi[1] * c1[2] - phi[2] * c1[1], phi[2] * c1[0] - phi[0] * c1[2],
                              phi[0] * c1[1] - phi[1] * c1[0]};
        double* w = ang_vel + 3 * row;
        for (int d = 0; d < 3; ++d) w[d] = phi_dot[d] - jb * c1[d] + jc * c2[d];
      }
    }
  }
}

}  // namespace dsr
