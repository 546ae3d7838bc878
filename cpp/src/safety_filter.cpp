// The safety layer's jerk-limited tracking filter (dsr/safety_filter.hpp). Every expression keeps the operation
// order of the NumPy reference (python/dsr/reference/safety_filter.py): the bisection and the braking checks
// branch on comparisons, so a reordered sum could flip a branch and break the bit-for-bit parity.
#include "dsr/safety_filter.hpp"

#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <string>

namespace dsr {

namespace {

inline double clip(double x, double lo, double hi) { return std::min(std::max(x, lo), hi); }
inline double sign(double x) { return static_cast<double>((x > 0.0) - (x < 0.0)); }

/// Whether the next state (q1, v1, a1) can still stop before qlim moving up; the mirror (q -> -q) for the lower
/// limit is the caller's. The exact stop displacement only where the cheap bound V_peak T_stop fails.
inline bool position_ok_up(double q1, double v1, double a1, double qlim, double J, double A, double dt) {
  const double ap = std::max(a1, 0.0);
  const double v_peak = std::max(v1, 0.0) + ap * ap / (2 * J);
  const double room = qlim - q1 - (2 * std::abs(v1) * dt + 2 * std::abs(a1) * dt * dt);
  if (v_peak * ((ap + A) / J + v_peak / A + A / J) <= room) return true;
  return stop_displacement(v1, a1, J, A) <= room;
}

inline bool position_ok(double q1, double v1, double a1, double qlim, double J, double A, double dt, bool upward) {
  return upward ? position_ok_up(q1, v1, a1, qlim, J, A, dt) : position_ok_up(-q1, -v1, -a1, -qlim, J, A, dt);
}

void check_limits(Index n, const double* lo, const double* hi, const char* lo_name, const char* hi_name) {
  for (Index i = 0; i < n; ++i) {
    if (!std::isfinite(lo[i])) throw std::invalid_argument(std::string(lo_name) + ": non-finite entry");
    if (!std::isfinite(hi[i])) throw std::invalid_argument(std::string(hi_name) + ": non-finite entry");
    if (!(lo[i] < hi[i])) throw std::invalid_argument(std::string(lo_name) + ": must be < " + hi_name);
  }
}

void check_positive(Index n, const double* x, const char* name) {
  for (Index i = 0; i < n; ++i) {
    if (!(std::isfinite(x[i]) && x[i] > 0)) throw std::invalid_argument(std::string(name) + ": must be finite and > 0");
  }
}

}  // namespace

double stop_displacement(double v, double a, double J, double A) {
  // case (i): decelerating with little velocity left: ramp a up right away, v reaches 0 at t*
  if (a <= 0 && v <= a * a / (2 * J)) {
    const double disc = std::max(a * a - 2 * J * v, 0.0);
    const double t_star = std::max((-a - std::sqrt(disc)) / J, 0.0);
    return v > 0 ? t_star * (v + t_star * (a / 2 + t_star * J / 6)) : 0.0;
  }
  // case (ii): jerk -J down to a_m, hold, +J up to rest
  const double s2 = J * v + a * a / 2;
  if (!(s2 > 0)) return 0.0;
  const double s = std::sqrt(std::max(s2, 0.0));
  const double a_m = -std::min(A, s);
  const double T[3] = {std::max((a - a_m) / J, 0.0), s > A ? (s2 - A * A) / (J * A) : 0.0, -a_m / J};
  const double jerk[3] = {-J, 0.0, J};
  double q = 0.0, vv = v, aa = a;
  for (int k = 0; k < 3; ++k) {
    q = q + T[k] * (vv + T[k] * (aa / 2 + T[k] * jerk[k] / 6));
    vv = vv + aa * T[k] + jerk[k] * T[k] * T[k] / 2;
    aa = aa + jerk[k] * T[k];
  }
  return std::max(q, 0.0);
}

SafetyFilterModel::SafetyFilterModel(Index num_joints, const double* q_min_, const double* q_max_,
                                     const double* v_max_, const double* a_max_, const double* j_max_,
                                     const double* hard_q_min_, const double* hard_q_max_, const double* hard_v_max_,
                                     const double* hard_a_max_, const SafetyFilterGains& gains, double dt)
    : n_(num_joints), gains_(gains), dt_(dt) {
  if (num_joints < 1) throw std::invalid_argument("num_joints: expected >= 1");
  if (!(std::isfinite(dt) && dt > 0)) throw std::invalid_argument("dt: expected a finite value > 0");
  if (gains.bisection_steps < 0) throw std::invalid_argument("gains.bisection_steps: expected >= 0");
  check_limits(n_, q_min_, q_max_, "q_min", "q_max");
  check_positive(n_, v_max_, "v_max");
  check_positive(n_, a_max_, "a_max");
  check_positive(n_, j_max_, "j_max");
  check_limits(n_, hard_q_min_, hard_q_max_, "hard_q_min", "hard_q_max");
  check_positive(n_, hard_v_max_, "hard_v_max");
  check_positive(n_, hard_a_max_, "hard_a_max");
  auto copy = [this](const double* p) { return Eigen::ArrayXd(Eigen::Map<const Eigen::ArrayXd>(p, n_)); };
  q_min = copy(q_min_);
  q_max = copy(q_max_);
  v_max = copy(v_max_);
  a_max = copy(a_max_);
  j_max = copy(j_max_);
  hard_q_min = copy(hard_q_min_);
  hard_q_max = copy(hard_q_max_);
  hard_v_max = copy(hard_v_max_);
  hard_a_max = copy(hard_a_max_);
}

SafetyFilterState::SafetyFilterState(const SafetyFilterModel& model, Index batch_)
    : batch(batch_), num_joints(model.num_joints()) {
  if (batch < 1) throw std::invalid_argument("batch: expected >= 1");
  const Index size = batch * num_joints;
  for (Eigen::ArrayXd* x : {&q, &v, &a, &qd_prev, &vr_prev, &ar_prev, &q_min, &q_max, &target}) x->setZero(size);
  for (Index b = 0; b < batch; ++b) {
    q.segment(b * num_joints, num_joints) = 0.5 * (model.q_min + model.q_max);
    q_min.segment(b * num_joints, num_joints) = model.q_min;
    q_max.segment(b * num_joints, num_joints) = model.q_max;
  }
  qd_prev = q;
  std::fill(row_hits, row_hits + kNumRowEvents, 0);
  joint_hits.setZero(kNumJointEvents * num_joints);
}

void SafetyFilterState::reset(const SafetyFilterModel& model, const double* q0) {
  const Index n = num_joints;
  for (Index b = 0; b < batch; ++b) {
    for (Index i = 0; i < n; ++i) {
      const Index k = b * n + i;
      q[k] = q0[k];
      qd_prev[k] = q0[k];
      q_min[k] = std::min(model.q_min[i], q0[k]);
      q_max[k] = std::max(model.q_max[i], q0[k]);
    }
  }
  v.setZero();
  a.setZero();
  vr_prev.setZero();
  ar_prev.setZero();
  std::fill(row_hits, row_hits + kNumRowEvents, 0);
  joint_hits.setZero();
}

unsigned safety_filter_step(const SafetyFilterModel& model, SafetyFilterState& st, const double* q_cmd,
                            const std::uint8_t* stop, double* q_out) {
  const Index n = st.num_joints;
  const double dt = model.dt();
  const SafetyFilterGains& g = model.gains();
  std::fill(st.row_hits, st.row_hits + kNumRowEvents, 0);
  st.joint_hits.setZero();
  std::int64_t* hits = st.joint_hits.data();
  auto hit = [hits, n](int event, Index joint) { ++hits[(event - kNumRowEvents) * n + joint]; };

  for (Index b = 0; b < st.batch; ++b) {
    const Index row = b * n;
    double* qd = st.target.data() + row;
    bool row_stop = stop != nullptr && stop[b] != 0;
    bool row_nonfinite = false;
    for (Index i = 0; i < n; ++i) {
      const double c = q_cmd == nullptr ? st.q[row + i] : q_cmd[row + i];
      const bool finite = std::isfinite(c);
      row_nonfinite |= !finite;
      qd[i] = finite ? c : st.qd_prev[row + i];
    }
    if (row_nonfinite) {
      ++st.row_hits[kNonfiniteCommand];
      row_stop = true;
    }
    if (row_stop) {
      ++st.row_hits[kStopTicks];
      for (Index i = 0; i < n; ++i) qd[i] = st.qd_prev[row + i];  // a stop holds the last target
    }

    for (Index i = 0; i < n; ++i) {
      const Index k = row + i;
      const double J = model.j_max[i], A = model.a_max[i], V = model.v_max[i];
      const double q0 = st.q[k], v0 = st.v[k], a0 = st.a[k];
      const double lim_lo = st.q_min[k], lim_hi = st.q_max[k];
      if (qd[i] < lim_lo || qd[i] > lim_hi) hit(kPositionTargetClipped, i);
      const double target = clip(qd[i], lim_lo, lim_hi);
      qd[i] = target;

      // 1. desired jerk: the cascade with the target's finite differences as feed-forward
      const double vr = clip((target - st.qd_prev[k]) / dt, -V, V);
      const double ar = clip((vr - st.vr_prev[k]) / dt, -A, A);
      const double e_q = st.qd_prev[k] - q0;
      const double a_c = g.sqrt_acc_fraction * A;
      const double f = sign(e_q) * std::min(g.kq * std::abs(e_q), std::sqrt(2 * a_c * std::abs(e_q)));
      const double e_v = (st.vr_prev[k] - v0) + f;
      double a_cmd = ar + g.kv * e_v;
      if (std::abs(a_cmd) > A) hit(kAccelerationLimited, i);
      a_cmd = clip(a_cmd, -A, A);
      double j_des = (a_cmd - a0) / dt;
      if (row_stop) {
        const double s = g.stop_fraction;
        const double a_stop = clip(-g.stop_kv * v0, -s * A, s * A);
        j_des = clip((a_stop - a0) / dt, -s * J, s * J);
      }
      st.vr_prev[k] = vr;
      st.ar_prev[k] = ar;
      if (std::abs(j_des) > J) hit(kJerkLimited, i);

      // 2.-3. the jerk box and the velocity-braking interval (its extreme where they miss each other)
      const double j_lo = std::max(-J, (-A - a0) / dt);
      const double j_hi = std::min(J, (A - a0) / dt);
      const double c = 2 * J * dt;
      const double a_up = -c + std::sqrt(c * c + 2 * J * std::max(V - v0, 0.0));
      const double a_dn = -c + std::sqrt(c * c + 2 * J * std::max(V + v0, 0.0));
      const double v_lo = (-a_dn - a0) / dt, v_hi = (a_up - a0) / dt;
      const double hi = std::max(std::min(j_hi, v_hi), j_lo);
      const double lo = std::min(std::max(j_lo, v_lo), hi);
      if ((j_des > hi && hi < j_hi) || (j_des < lo && lo > j_lo)) hit(kVelocityBraking, i);
      double j = clip(j_des, lo, hi);

      // 4. position braking: bisection toward the box's braking jerk where the chosen one cannot stop in time
      auto passes = [&](double jj, double qlim, bool upward) {
        const double a1 = a0 + jj * dt;
        const double v1 = v0 + a1 * dt;
        return position_ok(q0 + v1 * dt, v1, a1, qlim, J, A, dt, upward);
      };
      const bool up_bad = !passes(j, lim_hi, true);
      const bool dn_bad = !passes(j, lim_lo, false);
      if (up_bad || dn_bad) hit(kPositionBraking, i);
      if (up_bad && dn_bad) {
        hit(kBrakingConflict, i);
        j = v0 > 0 ? lo : hi;  // cannot happen inside the invariant set: brake along the motion
      } else if (up_bad || dn_bad) {
        double good = up_bad ? lo : hi, fail = j;
        for (int s = 0; s < g.bisection_steps; ++s) {
          const double mid = 0.5 * (good + fail);
          if (passes(mid, up_bad ? lim_hi : lim_lo, up_bad)) good = mid; else fail = mid;
        }
        j = good;
      }

      // the state is the finite differences of the emitted numbers (what a differentiator of the stream sees)
      const double a1 = a0 + j * dt;
      const double v1 = v0 + a1 * dt;
      const double q1 = q0 + v1 * dt;
      const double v_fd = (q1 - q0) / dt;
      const double a_fd = (v_fd - v0) / dt;
      st.q[k] = q1;
      st.v[k] = v_fd;
      st.a[k] = a_fd;
      st.qd_prev[k] = target;
      if (q1 < model.hard_q_min[i] || q1 > model.hard_q_max[i] || std::abs(v_fd) > model.hard_v_max[i] ||
          std::abs(a_fd) > model.hard_a_max[i]) {
        hit(kLimitViolation, i);
      }
      if (q_out != nullptr) q_out[k] = q1;
    }
  }

  unsigned events = 0;
  for (int e = 0; e < kNumRowEvents; ++e) {
    if (st.row_hits[e]) events |= 1u << e;
  }
  for (int e = 0; e < kNumJointEvents; ++e) {
    for (Index i = 0; i < n; ++i) {
      if (hits[e * n + i]) {
        events |= 1u << (e + kNumRowEvents);
        break;
      }
    }
  }
  return events;
}

}  // namespace dsr
