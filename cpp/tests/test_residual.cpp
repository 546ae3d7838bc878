#include <gtest/gtest.h>

#include <cmath>
#include <cstdint>
#include <limits>
#include <random>
#include <stdexcept>
#include <vector>

#include "dsr/residual.hpp"
#include "dsr/rotation.hpp"

namespace dsr {
namespace {

constexpr double kInf = std::numeric_limits<double>::infinity();
constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

TEST(Residual, DefaultsAreThePapersAndValid) {
  const ResidualParams p;
  EXPECT_NO_THROW(p.validate());
  EXPECT_DOUBLE_EQ(p.scale[0], 0.02);
  EXPECT_DOUBLE_EQ(p.scale[3], 5.0 * M_PI / 180.0);
  EXPECT_DOUBLE_EQ(p.scale[17], 0.03);
  EXPECT_DOUBLE_EQ(p.upper[2], 0.10);
  EXPECT_DOUBLE_EQ(p.lower[5], -40.0 * M_PI / 180.0);
  EXPECT_DOUBLE_EQ(p.upper[6], 0.05);
}

TEST(Residual, InvalidParamsThrowNamingTheField) {
  auto expect_invalid = [](ResidualParams p, const char* field) {
    try {
      ResidualIntegrator integrator(p);
      FAIL() << "expected std::invalid_argument for " << field;
    } catch (const std::invalid_argument& e) {
      EXPECT_NE(std::string(e.what()).find(field), std::string::npos) << e.what();
    }
  };
  ResidualParams p;
  p.alpha = 0.0;
  expect_invalid(p, "alpha");
  p = ResidualParams();
  p.alpha = 1.5;
  expect_invalid(p, "alpha");
  p = ResidualParams();
  p.alpha = kNaN;
  expect_invalid(p, "alpha");
  p = ResidualParams();
  p.scale[7] = 0.0;
  expect_invalid(p, "scale[7]");
  p = ResidualParams();
  p.lower[2] = 0.01;
  expect_invalid(p, "lower[2]");
  p = ResidualParams();
  p.upper[4] = -0.01;
  expect_invalid(p, "upper[4]");
  p = ResidualParams();
  p.dt = -1.0;
  expect_invalid(p, "dt");
}

TEST(Residual, StepMatchesTheRecurrenceOverManySteps) {
  ResidualParams p;
  p.action_clip = 0.0;  // compare the bare recurrence
  const ResidualIntegrator integrator(p);
  std::mt19937 rng(0);
  std::normal_distribution<double> g;
  const Index n = 7;
  std::vector<double> u(n * kResidualDim), f(n * kResidualDim, 0.0), d(n * kResidualDim, 0.0);
  std::vector<double> f_expected = f, d_expected = d;
  std::vector<std::uint8_t> flags(n, 9);
  for (int t = 0; t < 50; ++t) {
    for (double& x : u) x = 2.0 * g(rng);
    integrator.step(u.data(), f.data(), d.data(), flags.data(), n);
    for (Index k = 0; k < n * kResidualDim; ++k) {
      const Index j = k % kResidualDim;
      f_expected[k] = p.alpha * u[k] + (1.0 - p.alpha) * f_expected[k];
      d_expected[k] = std::min(std::max(d_expected[k] + p.scale[j] * f_expected[k] * p.dt, p.lower[j]), p.upper[j]);
      EXPECT_NEAR(f[k], f_expected[k], 1e-14);
      EXPECT_NEAR(d[k], d_expected[k], 1e-14);
    }
    for (Index i = 0; i < n; ++i) EXPECT_EQ(flags[i], 0);
  }
}

TEST(Residual, ActionClipBoundsTheIncrement) {
  const ResidualParams p;  // action_clip = 1
  const ResidualIntegrator integrator(p);
  std::vector<double> u(kResidualDim, 1e6), f(kResidualDim, 0.0), d(kResidualDim, 0.0);
  integrator.step(u.data(), f.data(), d.data(), nullptr, 1);
  for (Index j = 0; j < kResidualDim; ++j) {
    EXPECT_DOUBLE_EQ(f[j], p.alpha * 1.0);
    EXPECT_DOUBLE_EQ(d[j], p.scale[j] * p.alpha * p.dt);
  }
}

TEST(Residual, NonFiniteInputIsZeroFlaggedAndBounded) {
  for (double clip : {1.0, 0.0}) {
    ResidualParams p;
    p.action_clip = clip;
    p.scale.fill(1e300);  // the increment overflows to +-inf; the residual must still land on a bound
    const ResidualIntegrator integrator(p);
    const Index n = 4;
    std::vector<double> u(n * kResidualDim, 0.5), f(n * kResidualDim, 0.0), d(n * kResidualDim, 0.0);
    u[0 * kResidualDim + 3] = kNaN;
    u[1 * kResidualDim + 0] = kInf;
    u[2 * kResidualDim + 17] = -kInf;
    u[3 * kResidualDim + 5] = std::numeric_limits<double>::max();
    std::vector<std::uint8_t> flags(n, 7);
    for (int t = 0; t < 3; ++t) {
      integrator.step(u.data(), f.data(), d.data(), flags.data(), n);
      EXPECT_EQ(flags[0], 1);
      EXPECT_EQ(flags[1], 1);
      EXPECT_EQ(flags[2], 1);
      EXPECT_EQ(flags[3], 0);
      for (Index k = 0; k < n * kResidualDim; ++k) {
        const Index j = k % kResidualDim;
        EXPECT_TRUE(std::isfinite(f[k]));
        EXPECT_GE(d[k], p.lower[j]);
        EXPECT_LE(d[k], p.upper[j]);
      }
      EXPECT_EQ(f[0 * kResidualDim + 3], 0.0);  // NaN counts as 0, from a zero state
      EXPECT_EQ(f[1 * kResidualDim + 0], 0.0);
    }
  }
}

TEST(Residual, ResetZeroesOnlyTheSelectedEnvs) {
  const Index n = 5;
  std::vector<double> f(n * kResidualDim, 1.0), d(n * kResidualDim, 2.0);
  const std::int64_t ids[] = {1, 3};
  reset_residual_state(ids, 2, f.data(), d.data());
  for (Index i = 0; i < n; ++i) {
    const bool selected = i == 1 || i == 3;
    for (Index j = 0; j < kResidualDim; ++j) {
      EXPECT_EQ(f[i * kResidualDim + j], selected ? 0.0 : 1.0);
      EXPECT_EQ(d[i * kResidualDim + j], selected ? 0.0 : 2.0);
    }
  }
}

TEST(Residual, ApplyCompositionIdentities) {
  std::mt19937 rng(3);
  std::normal_distribution<double> g;
  ResidualParams world_params, local_params;
  local_params.rotation_composition = RotationComposition::kLocal;
  const ResidualIntegrator world(world_params), local(local_params);
  for (int trial = 0; trial < 200; ++trial) {
    double pos_ref[3], quat_ref[4], tips_ref[12], delta[kResidualDim];
    for (double& x : pos_ref) x = g(rng);
    for (double& x : quat_ref) x = g(rng);
    for (double& x : tips_ref) x = 0.1 * g(rng);
    for (double& x : delta) x = 0.3 * g(rng);
    const Mat3 R_ref = quat_to_matrix(Eigen::Map<const Vec4>(quat_ref));
    const Vec3 dr(delta[3], delta[4], delta[5]);

    double pos_w[3], quat_w[4], tips_w[12], pos_l[3], quat_l[4], tips_l[12];
    world.apply(pos_ref, quat_ref, tips_ref, delta, pos_w, quat_w, tips_w, 1);
    local.apply(pos_ref, quat_ref, tips_ref, delta, pos_l, quat_l, tips_l, 1);
    for (int j = 0; j < 3; ++j) EXPECT_NEAR(pos_w[j], pos_ref[j] + delta[j], 1e-15);
    for (int j = 0; j < 12; ++j) EXPECT_NEAR(tips_l[j], tips_ref[j] + delta[6 + j], 1e-15);
    const Mat3 Rw = quat_to_matrix(Eigen::Map<const Vec4>(quat_w));
    const Mat3 Rl = quat_to_matrix(Eigen::Map<const Vec4>(quat_l));
    EXPECT_LT((Rw - axis_angle_to_matrix(dr) * R_ref).norm(), 1e-12);
    EXPECT_LT((Rl - R_ref * axis_angle_to_matrix(dr)).norm(), 1e-12);
    // exp(R dr) = R exp(dr) R^T: a local residual dr is the world residual R_ref dr.
    double conj[kResidualDim];
    std::copy(delta, delta + kResidualDim, conj);
    Eigen::Map<Vec3>(conj + 3) = R_ref * dr;
    double pos_c[3], quat_c[4], tips_c[12];
    world.apply(pos_ref, quat_ref, tips_ref, conj, pos_c, quat_c, tips_c, 1);
    EXPECT_LT((quat_to_matrix(Eigen::Map<const Vec4>(quat_c)) - Rl).norm(), 1e-12);
    // A zero rotation residual returns the reference rotation under both rules.
    std::fill(delta + 3, delta + 6, 0.0);
    world.apply(pos_ref, quat_ref, tips_ref, delta, pos_w, quat_w, tips_w, 1);
    local.apply(pos_ref, quat_ref, tips_ref, delta, pos_l, quat_l, tips_l, 1);
    EXPECT_LT((quat_to_matrix(Eigen::Map<const Vec4>(quat_w)) - R_ref).norm(), 1e-12);
    EXPECT_LT((quat_to_matrix(Eigen::Map<const Vec4>(quat_l)) - R_ref).norm(), 1e-12);
    EXPECT_GE(quat_w[0], 0.0);
  }
}

}  // namespace
}  // namespace dsr
