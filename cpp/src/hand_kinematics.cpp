// Hand kinematics kernels: see dsr/hand_kinematics.hpp and docs/hand_ik.md for the redundancy rule.
#include "dsr/hand_kinematics.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <stdexcept>
#include <string>

#include "dsr/rotation.hpp"

namespace dsr {

namespace {

constexpr double kPi = 3.14159265358979323846;
constexpr double kStructureTolerance = 1e-12;
const char* const kFingerNames[HandModel::kNumFingers] = {"thumb", "index", "middle", "ring"};

Vec3 to_vec(const std::array<double, 3>& a) { return Vec3(a[0], a[1], a[2]); }

/// atan(r) for r in [0, 1]: the Cephes rational approximation (relative error ~1e-16), with the reduction
/// atan(r) = pi/4 + atan((r - 1) / (r + 1)) above 0.66.
double atan_unit(double r) {
  constexpr double P0 = -8.750608600031904122785E-1, P1 = -1.615753718733365076637E1,
                   P2 = -7.500855792314704667340E1, P3 = -1.228866684490136173410E2,
                   P4 = -6.485021904942025371773E1;
  constexpr double Q0 = 2.485846490142306297962E1, Q1 = 1.650270098316988542046E2, Q2 = 4.328810604912902668951E2,
                   Q3 = 4.853903996359136964868E2, Q4 = 1.945506571482613964425E2;
  constexpr double kMoreBits = 6.123233995736765886130E-17;  // pi/4 - double(pi/4)
  double base = 0.0, x = r, extra = 0.0;
  if (r > 0.66) {
    base = 0.25 * kPi;
    x = (r - 1.0) / (r + 1.0);
    extra = 0.5 * kMoreBits;
  }
  const double z = x * x;
  const double p = (((P0 * z + P1) * z + P2) * z + P3) * z + P4;
  const double q = ((((z + Q0) * z + Q1) * z + Q2) * z + Q3) * z + Q4;
  return base + (x + x * z * p / q + extra);
}

/// atan2(y, x) to within 2 ulp of std::atan2, same signed-zero quadrants: glibc's atan2 (~55 ns) was most
/// of the IK's time (2-3 calls per finger). Zeros, infinities and NaN go to std::atan2.
double fast_atan2(double y, double x) {
  const double ax = std::abs(x), ay = std::abs(y);
  const double hi = std::max(ax, ay), lo = std::min(ax, ay);
  if (!(hi > 0.0 && hi < std::numeric_limits<double>::infinity())) return std::atan2(y, x);
  double t = atan_unit(lo / hi);
  if (ay > ax) t = 0.5 * kPi - t;
  if (std::signbit(x)) t = kPi - t;
  return std::copysign(t, y);
}

/// Angle wrapped into [-pi, pi]: the value std::remainder(a, 2 pi) gives (ties at +-pi kept), by subtraction,
/// which is exact here and much cheaper for the few-turn arguments of the IK.
double wrap_angle(double a) {
  constexpr double kTwoPi = 2.0 * kPi;
  if (!(std::abs(a) <= 8.0 * kPi)) return std::remainder(a, kTwoPi);  // far turns and NaN
  while (a > kPi) a -= kTwoPi;
  while (a < -kPi) a += kTwoPi;
  return a;
}

/// The representative of angle a (mod 2 pi) nearest to the middle of [lo, hi].
double wrap_to_range(double a, double lo, double hi) {
  const double mid = 0.5 * (lo + hi);
  return mid + wrap_angle(a - mid);
}

double distance_to_range(double a, double lo, double hi) { return a < lo ? lo - a : (a > hi ? a - hi : 0.0); }

/// A joint angle with its cos and sin, which the IK gets algebraically (from the atan2 arguments, or from the
/// limit it was clamped to), so that the reach-error FK needs no trigonometric call.
struct Angle {
  double q, c, s;
};

/// atan2(y, x) with cos and sin as x / r, y / r (direct trig only where r vanishes, under- or overflows).
Angle angle_of(double y, double x) {
  const double q = fast_atan2(y, x);
  const double r = std::sqrt(x * x + y * y);
  if (r > 0.0 && r < std::numeric_limits<double>::infinity()) return {q, x / r, y / r};
  return {q, std::cos(q), std::sin(q)};
}

/// Clamps a.q into [lo, hi]; a clamped angle takes the limit's precomputed cos/sin.
template <class CS>
Angle clamp_angle(const Angle& a, double lo, double hi, const CS& cs_lo, const CS& cs_hi) {
  if (a.q < lo) return {lo, cs_lo.c, cs_lo.s};
  if (a.q > hi) return {hi, cs_hi.c, cs_hi.s};
  return a;
}

/// Bearing of a direction about an axis is defined up to pi when the chain may reach behind the axis: of the
/// two candidates a and a + pi, the one nearer [lo, hi] (a on ties), clamped into it.
template <class CS>
Angle pick_bearing(const Angle& a, double lo, double hi, const CS& cs_lo, const CS& cs_hi) {
  const double a0 = wrap_to_range(a.q, lo, hi);
  const double a1 = wrap_to_range(a.q + kPi, lo, hi);
  const Angle chosen = distance_to_range(a1, lo, hi) < distance_to_range(a0, lo, hi) ? Angle{a1, -a.c, -a.s}
                                                                                      : Angle{a0, a.c, a.s};
  return clamp_angle(chosen, lo, hi, cs_lo, cs_hi);
}

/// Below this, u = 1 - cos q is rounding noise of a straight chain (q = 0): the fold of the FK map, where
/// sqrt would amplify 1e-16 into a joint error of 1e-8. (The tip error that this, or any radial q near the
/// fold, causes once the previous joint is clamped is removed by the angular recovery below.)
constexpr double kStraightChainU = 1e-14;

/// Near the fold (u = 1 - cos q below this, q < 1.4e-3 rad) the radial equation determines q only to
/// ~1e-16 / q: harmless while the previous joint absorbs it (the tip error is second order), first order once
/// that joint is clamped. There q is also solved from the angular equation, which is well conditioned there.
constexpr double kFoldU = 1e-6;

/// The flexion q in [lo, hi] with sin q = s (|q| < pi/2: only used near the fold), cos q = sqrt(1 - s^2).
template <class CS>
Angle angle_from_sin(double s, double lo, double hi, const CS& cs_lo, const CS& cs_hi) {
  const double s_unit = std::min(std::max(s, -1.0), 1.0);
  const Angle a{std::asin(s_unit), std::sqrt(1.0 - s_unit * s_unit), s_unit};
  return clamp_angle(a, lo, hi, cs_lo, cs_hi);
}

/// Squared distance between (x, z) and the chain end (w_x, w_z) turned by the angle (c, s) about y.
double squared_miss(double x, double z, double c, double s, double w_x, double w_z) {
  const double dz = c * w_z - s * w_x - z, dx = s * w_z + c * w_x - x;
  return dx * dx + dz * dz;
}

/// Angle q in [0, pi] from u = 1 - cos q; the half-angle form keeps q accurate near 0, where acos is not.
/// With h = sin(q / 2), g = cos(q / 2): q = 2 atan2(h, g), cos q = 1 - 2 h^2, sin q = 2 h g.
Angle angle_from_one_minus_cos(double u) {
  if (u < kStraightChainU) return {0.0, 1.0, 0.0};
  const double h = std::sqrt(std::min(0.5 * u, 1.0));
  const double g = std::sqrt(1.0 - h * h);
  return {2.0 * fast_atan2(h, g), 1.0 - 2.0 * h * h, 2.0 * h * g};
}

bool is_along(const Vec3& v, const Vec3& expected) { return (v - expected).cwiseAbs().maxCoeff() <= kStructureTolerance; }
bool on_z_axis(const Vec3& v) { return std::abs(v.x()) <= kStructureTolerance && std::abs(v.y()) <= kStructureTolerance; }

[[noreturn]] void structure_error(int finger, const std::string& what) {
  throw std::invalid_argument(std::string("HandModel: ") + kFingerNames[finger] + " (finger " +
                              std::to_string(finger) + "): " + what);
}

}  // namespace

HandModel::HandModel(const HandDescription& description) : description_(description) {
  for (int f = 0; f < kNumFingers; ++f) {
    const FingerDescription& fd = description.fingers[f];
    Chain& chain = chains_[f];
    const Pose T_base(quat_to_matrix(Vec4(fd.T_base_to_root.quat_wxyz[0], fd.T_base_to_root.quat_wxyz[1],
                                          fd.T_base_to_root.quat_wxyz[2], fd.T_base_to_root.quat_wxyz[3])),
                      to_vec(fd.T_base_to_root.pos));
    chain.T_base_to_root = T_base * Pose(Mat3::Identity(), to_vec(fd.joints[0].pos));
    chain.T_root_to_base = chain.T_base_to_root.inverse();
    for (int j = 0; j < kJointsPerFinger; ++j) {
      const HandJointDescription& jd = fd.joints[j];
      const Vec3 axis = to_vec(jd.axis);
      if (!(axis.norm() > 0.0)) structure_error(f, "joints[" + std::to_string(j) + "].axis is zero");
      if (!(jd.q_min < jd.q_max)) structure_error(f, "joints[" + std::to_string(j) + "]: q_min must be < q_max");
      chain.axis[j] = axis.normalized();
      chain.pos[j] = j == 0 ? Vec3::Zero() : to_vec(jd.pos);
      q_min_[kJointsPerFinger * f + j] = jd.q_min;
      q_max_[kJointsPerFinger * f + j] = jd.q_max;
      cs_min_[kJointsPerFinger * f + j] = {std::cos(jd.q_min), std::sin(jd.q_min)};
      cs_max_[kJointsPerFinger * f + j] = {std::cos(jd.q_max), std::sin(jd.q_max)};
    }
    chain.tip = to_vec(fd.tip);

    const Vec3 ex = Vec3::UnitX(), ey = Vec3::UnitY(), ez = Vec3::UnitZ();
    if (f == 0) {
      if (!is_along(chain.axis[0], -ex) || !is_along(chain.axis[1], ez) || !is_along(chain.axis[2], ey) ||
          !is_along(chain.axis[3], ey)) {
        structure_error(f, "the analytic IK needs joint axes -x, z, y, y");
      }
      if (!on_z_axis(chain.pos[2]) || !on_z_axis(chain.pos[3]) || !on_z_axis(chain.tip)) {
        structure_error(f, "the analytic IK needs joints[2].pos, joints[3].pos and tip along z");
      }
      thumb_o1_ = chain.pos[1];
      thumb_a_ = chain.pos[2].z();
      thumb_b_ = chain.pos[3].z();
      thumb_c_ = chain.tip.z();
      if (!(thumb_b_ > 0.0 && thumb_c_ > 0.0)) structure_error(f, "joints[3].pos.z and tip.z must be > 0");
      thumb_q3_lo_ = std::max(0.0, fd.joints[3].q_min);
      if (!(thumb_q3_lo_ <= fd.joints[3].q_max)) structure_error(f, "joints[3] admits no flexion q3 >= 0");
      const double q_mid[kJointsPerFinger] = {0.0, 0.5 * (fd.joints[1].q_min + fd.joints[1].q_max),
                                              0.5 * (fd.joints[2].q_min + fd.joints[2].q_max),
                                              0.5 * (fd.joints[3].q_min + fd.joints[3].q_max)};
      const Vec3 tip_link0 = tip_in_base(chain, q_mid);  // thj0 = 0: the base frame is the thj0 link frame
      thumb_psi0_ = std::atan2(tip_link0.z(), tip_link0.y());
      thumb_psi0_cs_ = {std::cos(thumb_psi0_), std::sin(thumb_psi0_)};
      cs_thumb_q3_lo_ = {std::cos(thumb_q3_lo_), std::sin(thumb_q3_lo_)};
    } else {
      if (!is_along(chain.axis[0], ez) || !is_along(chain.axis[1], ey) || !is_along(chain.axis[2], ey) ||
          !is_along(chain.axis[3], ey)) {
        structure_error(f, "the analytic IK needs joint axes z, y, y, y");
      }
      if (!on_z_axis(chain.pos[1]) || !on_z_axis(chain.pos[2]) || !on_z_axis(chain.pos[3]) || !on_z_axis(chain.tip)) {
        structure_error(f, "the analytic IK needs joints[1..3].pos and tip along z");
      }
      d1_[f] = chain.pos[1].z();
      L1_[f] = chain.pos[2].z();
      L2_[f] = chain.pos[3].z();
      L3_[f] = chain.tip.z();
      if (!(L1_[f] > 0.0 && L2_[f] > 0.0 && L3_[f] > 0.0)) {
        structure_error(f, "joints[2].pos.z, joints[3].pos.z and tip.z must be > 0");
      }
      coupled_lo_[f] = std::max({0.0, fd.joints[2].q_min, fd.joints[3].q_min});
      coupled_hi_[f] = std::min(fd.joints[2].q_max, fd.joints[3].q_max);
      if (!(coupled_lo_[f] <= coupled_hi_[f])) structure_error(f, "joints[2] and [3] share no range q2 = q3 >= 0");
      cs_coupled_lo_[f] = {std::cos(coupled_lo_[f]), std::sin(coupled_lo_[f])};
      cs_coupled_hi_[f] = {std::cos(coupled_hi_[f]), std::sin(coupled_hi_[f])};
    }
  }
}

Vec3 HandModel::tip_in_base(const Chain& chain, const CosSin* cs) {
  // Each joint turns the rest of the chain about its fixed unit axis a:
  // R v = c v + s (a x v) + (1 - c) (a . v) a, applied from the tip inwards (no rotation matrices).
  double vx = chain.tip.x(), vy = chain.tip.y(), vz = chain.tip.z();
  for (int j = kJointsPerFinger - 1; j >= 0; --j) {
    const double ax = chain.axis[j].x(), ay = chain.axis[j].y(), az = chain.axis[j].z();
    const double c = cs[j].c, s = cs[j].s;
    const double k = (1.0 - c) * (ax * vx + ay * vy + az * vz);
    const double rx = c * vx + s * (ay * vz - az * vy) + k * ax;
    const double ry = c * vy + s * (az * vx - ax * vz) + k * ay;
    const double rz = c * vz + s * (ax * vy - ay * vx) + k * az;
    vx = rx + chain.pos[j].x();
    vy = ry + chain.pos[j].y();
    vz = rz + chain.pos[j].z();
  }
  return Vec3(vx, vy, vz);
}

Vec3 HandModel::tip_in_base(const Chain& chain, const double* q4) const {
  CosSin cs[kJointsPerFinger];
  for (int j = 0; j < kJointsPerFinger; ++j) cs[j] = {std::cos(q4[j]), std::sin(q4[j])};
  return tip_in_base(chain, cs);
}

Vec3 HandModel::finger_tip(int finger, const double* q4) const {
  const Chain& chain = chains_[finger];
  return chain.T_base_to_root * tip_in_base(chain, q4);
}

void HandModel::finger_inverse_planar(int f, const Vec3& t, double* q, CosSin* cs) const {
  const int k = kJointsPerFinger * f;
  // The flexion plane contains the joint-0 axis (z): its bearing is the target's.
  const Angle a0 = pick_bearing(angle_of(t.y(), t.x()), q_min_[k], q_max_[k], cs_min_[k], cs_max_[k]);
  const double x_plane = t.x() * a0.c + t.y() * a0.s;
  const double z_plane = t.z() - d1_[f];
  // With q3 = q2 = q: |joint1 -> tip|^2 = A c^2 + B c + C0 (c = cos q). Solved for u = 1 - c, whose small root
  // (the monotone branch, c near 1) avoids cancellation: A u^2 - (2A + B) u + D = 0, D = Lsum^2 - r^2.
  const double L1 = L1_[f], L2 = L2_[f], L3 = L3_[f];
  const double r = std::sqrt(x_plane * x_plane + z_plane * z_plane);
  const double L_sum = L1 + L2 + L3;
  const double A = 4.0 * L1 * L3;
  const double E = 2.0 * A + 2.0 * L2 * (L1 + L3);
  const double D = (L_sum - r) * (L_sum + r);
  const double u = 2.0 * D / (E + std::sqrt(std::max(E * E - 4.0 * A * D, 0.0)));
  Angle a2 = clamp_angle(angle_from_one_minus_cos(u), coupled_lo_[f], coupled_hi_[f], cs_coupled_lo_[f],
                         cs_coupled_hi_[f]);
  const double c2x = a2.c * a2.c - a2.s * a2.s, s2x = 2.0 * a2.s * a2.c;  // cos, sin of 2 q
  const double w_z = L1 + L2 * a2.c + L3 * c2x;
  const double w_x = L2 * a2.s + L3 * s2x;
  // q1 = atan2(x_plane, z_plane) - atan2(w_x, w_z), as one atan2 (equal mod 2 pi; the wrap picks the turn).
  Angle a1 = angle_of(x_plane * w_z - z_plane * w_x, z_plane * w_z + x_plane * w_x);
  a1.q = wrap_to_range(a1.q, q_min_[k + 1], q_max_[k + 1]);
  const bool q1_clamped = a1.q < q_min_[k + 1] || a1.q > q_max_[k + 1];
  a1 = clamp_angle(a1, q_min_[k + 1], q_max_[k + 1], cs_min_[k + 1], cs_max_[k + 1]);
  if (q1_clamped && u < kFoldU) {
    // Angular equation in the link-1 frame: the target's x there is w_x(q) = sin q (L2 + 2 L3 cos q), exact for
    // any q; cos q from the radial solution is accurate to rounding near the fold. Kept where it misses less.
    const double x_link = a1.c * x_plane - a1.s * z_plane;
    const Angle b2 = angle_from_sin(x_link / (L2 + 2.0 * L3 * a2.c), coupled_lo_[f], coupled_hi_[f],
                                    cs_coupled_lo_[f], cs_coupled_hi_[f]);
    const double b2x_c = b2.c * b2.c - b2.s * b2.s, b2x_s = 2.0 * b2.s * b2.c;
    const double v_z = L1 + L2 * b2.c + L3 * b2x_c, v_x = L2 * b2.s + L3 * b2x_s;
    if (squared_miss(x_plane, z_plane, a1.c, a1.s, v_x, v_z) <
        squared_miss(x_plane, z_plane, a1.c, a1.s, w_x, w_z)) {
      a2 = b2;
    }
  }
  q[0] = a0.q;
  q[1] = a1.q;
  q[2] = q[3] = a2.q;
  cs[0] = {a0.c, a0.s};
  cs[1] = {a1.c, a1.s};
  cs[2] = cs[3] = {a2.c, a2.s};
}

void HandModel::thumb_inverse(const Vec3& t, double* q, CosSin* cs) const {
  // thj0 turns the link frame about -x: psi(target) = psi(tip in link frame) - q0, and the rule fixes the latter.
  const Angle psi = angle_of(t.z(), t.y());
  const CosSin& p0 = thumb_psi0_cs_;
  const Angle a0 = clamp_angle(Angle{wrap_to_range(thumb_psi0_ - psi.q, q_min_[0], q_max_[0]),
                                     p0.c * psi.c + p0.s * psi.s, p0.s * psi.c - p0.c * psi.s},
                               q_min_[0], q_max_[0], cs_min_[0], cs_max_[0]);
  const double c0 = a0.c, s0 = a0.s;
  const Vec3 p_link0(t.x(), c0 * t.y() - s0 * t.z(), s0 * t.y() + c0 * t.z());  // RotX(q0) t
  const Vec3 p = p_link0 - thumb_o1_;
  const Angle a1 = pick_bearing(angle_of(p.y(), p.x()), q_min_[1], q_max_[1], cs_min_[1], cs_max_[1]);
  const double x_plane = p.x() * a1.c + p.y() * a1.s;
  const double z_plane = p.z() - thumb_a_;
  const double b = thumb_b_, c = thumb_c_;
  const double r = std::sqrt(x_plane * x_plane + z_plane * z_plane);
  const double u = (b + c - r) * (b + c + r) / (2.0 * b * c);  // 1 - cos q3 (law of cosines)
  Angle a3 = clamp_angle(angle_from_one_minus_cos(u), thumb_q3_lo_, q_max_[3], cs_thumb_q3_lo_, cs_max_[3]);
  // q2 = atan2(x_plane, z_plane) - atan2(w_x, w_z), as one atan2 (equal mod 2 pi; the wrap picks the turn).
  const double w_x = c * a3.s, w_z = b + c * a3.c;
  Angle a2 = angle_of(x_plane * w_z - z_plane * w_x, z_plane * w_z + x_plane * w_x);
  a2.q = wrap_to_range(a2.q, q_min_[2], q_max_[2]);
  const bool q2_clamped = a2.q < q_min_[2] || a2.q > q_max_[2];
  a2 = clamp_angle(a2, q_min_[2], q_max_[2], cs_min_[2], cs_max_[2]);
  if (q2_clamped && u < kFoldU) {
    // As for the fingers: the target's x in the thj2 frame is c sin q3; kept where it misses less.
    const double x_link = a2.c * x_plane - a2.s * z_plane;
    const Angle b3 = angle_from_sin(x_link / c, thumb_q3_lo_, q_max_[3], cs_thumb_q3_lo_, cs_max_[3]);
    if (squared_miss(x_plane, z_plane, a2.c, a2.s, c * b3.s, b + c * b3.c) <
        squared_miss(x_plane, z_plane, a2.c, a2.s, w_x, w_z)) {
      a3 = b3;
    }
  }
  q[0] = a0.q;
  q[1] = a1.q;
  q[2] = a2.q;
  q[3] = a3.q;
  cs[0] = {a0.c, a0.s};
  cs[1] = {a1.c, a1.s};
  cs[2] = {a2.c, a2.s};
  cs[3] = {a3.c, a3.s};
}

void HandModel::finger_inverse_base(int finger, const Vec3& target_base, double* q4, CosSin* cs4) const {
  if (finger == 0) {
    thumb_inverse(target_base, q4, cs4);
  } else {
    finger_inverse_planar(finger, target_base, q4, cs4);
  }
}

void HandModel::finger_inverse(int finger, const Vec3& target_wrist, double* q4) const {
  CosSin cs4[kJointsPerFinger];
  finger_inverse_base(finger, chains_[finger].T_root_to_base * target_wrist, q4, cs4);
}

void HandModel::forward(const double* q, double* tips, Index n) const {
  for (Index i = 0; i < n; ++i) {
    for (int f = 0; f < kNumFingers; ++f) {
      Eigen::Map<Vec3>(tips + 12 * i + 3 * f) = finger_tip(f, q + kNumJoints * i + kJointsPerFinger * f);
    }
  }
}

void HandModel::inverse(const double* tips_target, double* q, double* reach_error, Index n) const {
  for (Index i = 0; i < n; ++i) {
    for (int f = 0; f < kNumFingers; ++f) {
      const Chain& chain = chains_[f];
      const Vec3 target_base = chain.T_root_to_base * Eigen::Map<const Vec3>(tips_target + 12 * i + 3 * f);
      double* q4 = q + kNumJoints * i + kJointsPerFinger * f;
      CosSin cs4[kJointsPerFinger];
      finger_inverse_base(f, target_base, q4, cs4);
      // The base frame is the wrist frame moved rigidly: the error's norm is the same in both.
      reach_error[kNumFingers * i + f] = (tip_in_base(chain, cs4) - target_base).norm();
    }
  }
}

}  // namespace dsr
