#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <random>
#include <stdexcept>
#include <vector>

#include "dsr/safety_filter.hpp"

namespace dsr {
namespace {

constexpr double kDt = 0.001;

/// Random per-joint limits of a Franka-like scale (each seed a different robot); hard = soft widened.
struct Limits {
  std::vector<double> q_min, q_max, v, a, j, hq_min, hq_max, hv, ha;
};

Limits random_limits(Index n, std::mt19937& rng) {
  std::uniform_real_distribution<double> center(-1.0, 1.0), half(0.3, 3.0), vel(1.0, 6.0), acc(5.0, 200.0),
      jerk(2000.0, 20000.0);
  Limits L;
  for (Index i = 0; i < n; ++i) {
    const double c = center(rng), h = half(rng);
    L.q_min.push_back(c - h);
    L.q_max.push_back(c + h);
    L.v.push_back(vel(rng));
    L.a.push_back(acc(rng));
    L.j.push_back(jerk(rng));
    L.hq_min.push_back(L.q_min.back() - 0.02);
    L.hq_max.push_back(L.q_max.back() + 0.02);
    L.hv.push_back(L.v.back() / 0.95);
    L.ha.push_back(L.a.back() / 0.95);
  }
  return L;
}

SafetyFilterModel make_model(const Limits& L, SafetyFilterGains gains = {}) {
  return SafetyFilterModel(static_cast<Index>(L.q_min.size()), L.q_min.data(), L.q_max.data(), L.v.data(),
                           L.a.data(), L.j.data(), L.hq_min.data(), L.hq_max.data(), L.hv.data(), L.ha.data(), gains,
                           kDt);
}

/// Differentiates the emitted stream numerically and keeps the worst ratio to each soft limit.
struct StreamChecker {
  std::vector<double> q, v, a;
  double v_ratio = 0, a_ratio = 0, j_ratio = 0, position_excess = -1e300;
  long nonfinite = 0;

  explicit StreamChecker(const Eigen::ArrayXd& q0)
      : q(q0.data(), q0.data() + q0.size()), v(q0.size(), 0.0), a(q0.size(), 0.0) {}

  void push(const std::vector<double>& out, const Limits& L, const SafetyFilterState& st) {
    const Index n = static_cast<Index>(L.q_min.size());
    for (size_t k = 0; k < out.size(); ++k) {
      const Index i = static_cast<Index>(k) % n;
      if (!std::isfinite(out[k])) ++nonfinite;
      const double vk = (out[k] - q[k]) / kDt, ak = (vk - v[k]) / kDt, jk = (ak - a[k]) / kDt;
      v_ratio = std::max(v_ratio, std::abs(vk) / L.v[i]);
      a_ratio = std::max(a_ratio, std::abs(ak) / L.a[i]);
      j_ratio = std::max(j_ratio, std::abs(jk) / L.j[i]);
      position_excess = std::max({position_excess, st.q_min[k] - out[k], out[k] - st.q_max[k]});
      q[k] = out[k];
      v[k] = vk;
      a[k] = ak;
    }
  }

  void expect_safe() const {
    EXPECT_EQ(nonfinite, 0);
    EXPECT_LE(position_excess, 1e-12);
    // the soft limits hold up to the rounding of the differences (~1e-12 relative)
    EXPECT_LE(v_ratio, 1.0 + 1e-9);
    EXPECT_LE(a_ratio, 1.0 + 1e-9);
    EXPECT_LE(j_ratio, 1.0 + 1e-9);
  }
};

enum class Pattern { kUniformBeyond, kSaturated, kAlternating, kNonfinite, kMixed };

double command(Pattern p, const Limits& L, Index i, long tick, int hold, std::mt19937& rng) {
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  const double c = 0.5 * (L.hq_min[i] + L.hq_max[i]), h = 0.5 * (L.hq_max[i] - L.hq_min[i]);
  switch (p) {
    case Pattern::kUniformBeyond: return c + 3.0 * h * u(rng);
    case Pattern::kSaturated: return c + 1.25 * h * (u(rng) < 0 ? -1.0 : 1.0);
    case Pattern::kAlternating: return c + 1.25 * h * (((tick / hold) % 2 == 0) ? 1.0 : -1.0);
    case Pattern::kNonfinite: {
      const double r = 0.5 * (u(rng) + 1.0);
      if (r < 0.1) return std::numeric_limits<double>::quiet_NaN();
      if (r < 0.15) return std::numeric_limits<double>::infinity();
      if (r < 0.2) return -std::numeric_limits<double>::infinity();
      return c + 1.25 * h * (u(rng) < 0 ? -1.0 : 1.0);
    }
    case Pattern::kMixed: {
      const int k = static_cast<int>(std::uniform_int_distribution<int>(0, 3)(rng));
      return command(static_cast<Pattern>(k), L, i, tick, hold, rng);
    }
  }
  return 0.0;
}

TEST(SafetyFilter, AdversarialStreamsNeverExceedTheLimits) {
  const Index n = 9, B = 16;
  for (unsigned seed = 0; seed < 10; ++seed) {
    std::mt19937 rng(seed);
    const Limits L = random_limits(n, rng);
    const SafetyFilterModel model = make_model(L);
    SafetyFilterState st(model, B);
    std::vector<double> q0(B * n), cmd(B * n), out(B * n);
    std::vector<std::uint8_t> stop(B, 0);
    std::uniform_real_distribution<double> u01(0.0, 1.0);
    for (Index b = 0; b < B; ++b) {
      for (Index i = 0; i < n; ++i) {
        // half the robots start exactly on a soft limit, the other half anywhere inside
        const double r = u01(rng);
        q0[b * n + i] = b % 2 ? (r < 0.5 ? L.q_min[i] : L.q_max[i]) : L.q_min[i] + r * (L.q_max[i] - L.q_min[i]);
      }
    }
    st.reset(model, q0.data());
    StreamChecker chk(st.q);
    const Pattern pattern = static_cast<Pattern>(seed % 5);
    const int hold = 1 + static_cast<int>(seed % 3);
    for (long tick = 0; tick < 3000; ++tick) {
      if (tick % hold == 0) {
        for (Index k = 0; k < B * n; ++k) cmd[k] = command(pattern, L, k % n, tick, hold, rng);
      }
      for (Index b = 0; b < B; ++b) stop[b] = u01(rng) < 0.02;  // occasional smooth-stop requests
      const unsigned events = safety_filter_step(model, st, cmd.data(), stop.data(), out.data());
      EXPECT_FALSE(events & (1u << kLimitViolation));
      for (Index k = 0; k < B * n; ++k) ASSERT_EQ(out[k], st.q[k]);
      chk.push(out, L, st);
    }
    chk.expect_safe();
  }
}

TEST(SafetyFilter, FeasibleInSyncInputIsReproducedExactly) {
  std::mt19937 rng(7);
  const Index n = 7;
  const Limits L = random_limits(n, rng);
  const SafetyFilterModel model = make_model(L);
  SafetyFilterState st(model, 1);
  std::vector<double> mid(n), cmd(n), out(n);
  for (Index i = 0; i < n; ++i) mid[i] = 0.5 * (L.q_min[i] + L.q_max[i]);
  st.reset(model, mid.data());
  // 0.1 (1 - cos(2 pi t / 2)): starts at rest; peak v ~0.31 rad/s, a ~1 rad/s^2, jerk ~3 rad/s^3: far inside
  for (int k = 1; k <= 2000; ++k) {
    const double amp = 0.1 * (1.0 - std::cos(2.0 * M_PI * k * kDt / 2.0));
    for (Index i = 0; i < n; ++i) cmd[i] = mid[i] + amp;
    const unsigned events = safety_filter_step(model, st, cmd.data(), nullptr, out.data());
    ASSERT_EQ(events, 0u) << "tick " << k;
    for (Index i = 0; i < n; ++i) ASSERT_NEAR(out[i], cmd[i], 1e-12) << "tick " << k;
  }
}

TEST(SafetyFilter, NonfiniteCommandHoldsAndComesToRest) {
  std::mt19937 rng(3);
  const Index n = 5;
  const Limits L = random_limits(n, rng);
  const SafetyFilterModel model = make_model(L);
  SafetyFilterState st(model, 1);
  std::vector<double> mid(n), cmd(n), out(n);
  for (Index i = 0; i < n; ++i) mid[i] = 0.5 * (L.q_min[i] + L.q_max[i]);
  st.reset(model, mid.data());
  for (int k = 0; k < 200; ++k) {
    for (Index i = 0; i < n; ++i) cmd[i] = mid[i] + 0.3 * std::min(k / 200.0, 1.0);
    safety_filter_step(model, st, cmd.data(), nullptr, out.data());
  }
  EXPECT_GT(st.v.abs().maxCoeff(), 0.1);
  StreamChecker chk(st.q);
  chk.v.assign(st.v.data(), st.v.data() + n);
  chk.a.assign(st.a.data(), st.a.data() + n);
  std::fill(cmd.begin(), cmd.end(), std::numeric_limits<double>::quiet_NaN());
  for (int k = 0; k < 1000; ++k) {
    const unsigned events = safety_filter_step(model, st, cmd.data(), nullptr, out.data());
    ASSERT_TRUE(events & (1u << kNonfiniteCommand));
    ASSERT_EQ(st.row_hits[kNonfiniteCommand], 1);
    ASSERT_EQ(st.row_hits[kStopTicks], 1);
    chk.push(out, L, st);
  }
  chk.expect_safe();
  EXPECT_LT(st.v.abs().maxCoeff(), 1e-3);
}

TEST(SafetyFilter, JumpBeyondTheLimitsIsCountedPerJoint) {
  std::mt19937 rng(5);
  const Index n = 6;
  const Limits L = random_limits(n, rng);
  const SafetyFilterModel model = make_model(L);
  SafetyFilterState st(model, 2);
  std::vector<double> q0(2 * n), cmd(2 * n), out(2 * n);
  for (Index k = 0; k < 2 * n; ++k) q0[k] = 0.5 * (L.q_min[k % n] + L.q_max[k % n]);
  st.reset(model, q0.data());
  for (Index k = 0; k < 2 * n; ++k) cmd[k] = k < n ? L.hq_max[k] + 1.0 : q0[k];  // row 0 jumps, row 1 holds
  const unsigned events = safety_filter_step(model, st, cmd.data(), nullptr, out.data());
  EXPECT_TRUE(events & (1u << kPositionTargetClipped));
  EXPECT_TRUE(events & (1u << kJerkLimited));
  EXPECT_FALSE(events & (1u << kNonfiniteCommand));
  const Index clipped = (kPositionTargetClipped - kNumRowEvents) * n;
  for (Index i = 0; i < n; ++i) EXPECT_EQ(st.joint_hits[clipped + i], 1);  // row 0 only
  for (Index i = 0; i < n; ++i) EXPECT_EQ(out[n + i], q0[n + i]);
}

TEST(SafetyFilter, StopDisplacementMatchesSimulatedBraking) {
  std::mt19937 rng(11);
  const double J = 3750.0, A = 7.5;
  std::uniform_real_distribution<double> uv(-2.2, 2.2), ua(-A, A);
  for (int trial = 0; trial < 30; ++trial) {
    const double v0 = uv(rng), a0 = ua(rng);
    const double d = stop_displacement(v0, a0, J, A);
    const double h = 2e-6;
    double q = 0, v = v0, a = a0, q_peak = 0;
    while (v > 0 || a > 0) {
      double j = a > -A ? -J : 0.0;
      if (a < 0 && v - a * a / (2 * J) <= 0) j = J;
      a = std::min(std::max(a + j * h, -A), A);
      v += a * h;
      q += v * h;
      q_peak = std::max(q_peak, q);
    }
    EXPECT_NEAR(d, q_peak, 1e-4 * std::max(1.0, d)) << v0 << " " << a0;
  }
}

TEST(SafetyFilter, ModelRejectsBadLimits) {
  std::mt19937 rng(1);
  Limits L = random_limits(3, rng);
  EXPECT_NO_THROW(make_model(L));
  Limits bad = L;
  bad.q_min[1] = bad.q_max[1];
  EXPECT_THROW(make_model(bad), std::invalid_argument);
  bad = L;
  bad.j[2] = 0.0;
  EXPECT_THROW(make_model(bad), std::invalid_argument);
  bad = L;
  bad.v[0] = std::numeric_limits<double>::quiet_NaN();
  EXPECT_THROW(make_model(bad), std::invalid_argument);
  EXPECT_THROW(SafetyFilterState(make_model(L), 0), std::invalid_argument);
}

}  // namespace
}  // namespace dsr
