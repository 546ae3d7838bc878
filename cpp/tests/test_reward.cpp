#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <random>
#include <stdexcept>
#include <vector>

#include "dsr/reward.hpp"
#include "dsr/rotation.hpp"

namespace dsr {
namespace {

// Owns the arrays of a batch of n environments, initialized to perfect tracking with the palm on the object.
struct Buffers {
  Index n, kh, ka, nj;
  std::vector<double> object_pos, object_quat, ref_object_pos, ref_object_quat, tips, ref_tips, wrist_pos,
      wrist_quat, ref_wrist_pos, ref_wrist_quat, palm, center, radius, contact, hand_forces, arm_forces, qdot;
  std::vector<std::uint8_t> latch;
  std::vector<double> total, terms;

  Buffers(Index n_, Index kh_, Index ka_, Index nj_)
      : n(n_), kh(kh_), ka(ka_), nj(nj_), object_pos(3 * n), object_quat(4 * n), ref_object_pos(3 * n),
        ref_object_quat(4 * n), tips(12 * n), ref_tips(12 * n), wrist_pos(3 * n), wrist_quat(4 * n),
        ref_wrist_pos(3 * n), ref_wrist_quat(4 * n), palm(3 * n), center(3 * n), radius(n, 0.05), contact(11 * n),
        hand_forces(3 * kh * n), arm_forces(3 * ka * n), qdot(nj * n), latch(n, 0), total(n), terms(6 * n) {
    for (Index i = 0; i < n; ++i) {
      for (auto* q : {&object_quat, &ref_object_quat, &wrist_quat, &ref_wrist_quat}) (*q)[4 * i] = 1.0;
    }
  }

  RewardBatch batch() const {
    RewardBatch b;
    b.n = n;
    b.hand_force_count = kh;
    b.arm_force_count = ka;
    b.joint_count = nj;
    b.object_pos = object_pos.data();
    b.object_quat_wxyz = object_quat.data();
    b.ref_object_pos = ref_object_pos.data();
    b.ref_object_quat_wxyz = ref_object_quat.data();
    b.fingertip_pos = tips.data();
    b.ref_fingertip_pos = ref_tips.data();
    b.wrist_pos = wrist_pos.data();
    b.wrist_quat_wxyz = wrist_quat.data();
    b.ref_wrist_pos = ref_wrist_pos.data();
    b.ref_wrist_quat_wxyz = ref_wrist_quat.data();
    b.palm_pos = palm.data();
    b.object_center = center.data();
    b.object_radius = radius.data();
    b.contact = contact.data();
    b.hand_contact_forces = kh ? hand_forces.data() : nullptr;
    b.arm_contact_forces = ka ? arm_forces.data() : nullptr;
    b.joint_vel = nj ? qdot.data() : nullptr;
    return b;
  }

  void run(const RewardParams& p = RewardParams()) { teacher_reward(p, batch(), latch.data(), total.data(), terms.data()); }
  double term(Index i, Index k) const { return terms[6 * i + k]; }
};

Vec4 quat_about_axis(const Vec3& axis, double angle) {
  const Vec3 u = axis.normalized();
  return Vec4(std::cos(angle / 2), std::sin(angle / 2) * u.x(), std::sin(angle / 2) * u.y(), std::sin(angle / 2) * u.z());
}

void set_quat(std::vector<double>& q, Index i, const Vec4& v) {
  for (int k = 0; k < 4; ++k) q[4 * i + k] = v[k];
}

TEST(Reward, PerfectTrackingGivesMaximalTrackingTerms) {
  Buffers b(3, 2, 5, 23);
  b.run();
  for (Index i = 0; i < b.n; ++i) {
    EXPECT_EQ(b.latch[i], 1);
    EXPECT_DOUBLE_EQ(b.term(i, kRewardObject), 2.0);
    EXPECT_DOUBLE_EQ(b.term(i, kRewardHand), 1.0);
    EXPECT_DOUBLE_EQ(b.term(i, kRewardWrist), 2.0);
    EXPECT_DOUBLE_EQ(b.term(i, kRewardContact), 0.0);
    EXPECT_DOUBLE_EQ(b.term(i, kRewardCollision), 0.0);
    EXPECT_DOUBLE_EQ(b.term(i, kRewardRegularization), 0.0);
  }
}

TEST(Reward, QuaternionSignAndScaleDoNotMatter) {
  Buffers b(1, 0, 0, 0);
  const Vec4 q = quat_about_axis(Vec3(1, 2, 3), 0.7);
  set_quat(b.wrist_quat, 0, q);
  set_quat(b.ref_wrist_quat, 0, -3.0 * q);
  set_quat(b.object_quat, 0, 0.5 * q);
  set_quat(b.ref_object_quat, 0, -q);
  b.run();
  EXPECT_NEAR(b.term(0, kRewardWrist), 2.0, 1e-12);
  EXPECT_NEAR(b.term(0, kRewardObject), 2.0, 1e-12);
}

TEST(Reward, ExponentialTermsMatchTheirDistances) {
  std::mt19937 rng(7);
  std::normal_distribution<double> g;
  const RewardParams p;
  for (int trial = 0; trial < 50; ++trial) {
    Buffers b(1, 0, 0, 0);
    // Fingertips: per-tip offsets of known lengths; r_hand uses their mean.
    double mean_tip = 0.0;
    for (int k = 0; k < 4; ++k) {
      const Vec3 offset = 0.05 * Vec3(g(rng), g(rng), g(rng));
      for (int c = 0; c < 3; ++c) b.tips[3 * k + c] = b.ref_tips[3 * k + c] + offset[c];
      mean_tip += offset.norm() / 4.0;
    }
    // Wrist and object: a translation of known length and a rotation of known angle about a random axis.
    const Vec3 wrist_offset = 0.1 * Vec3(g(rng), g(rng), g(rng));
    const double wrist_angle = std::fmod(std::abs(g(rng)), M_PI);
    const Vec4 q_ref = quat_about_axis(Vec3(g(rng), g(rng), g(rng)), std::abs(g(rng)));
    const Mat3 R_ref = quat_to_matrix(q_ref);
    const Mat3 R = R_ref * quat_to_matrix(quat_about_axis(Vec3(g(rng), g(rng), g(rng)), wrist_angle));
    set_quat(b.ref_wrist_quat, 0, q_ref);
    set_quat(b.wrist_quat, 0, matrix_to_quat(R));
    for (int c = 0; c < 3; ++c) b.wrist_pos[c] = b.ref_wrist_pos[c] + wrist_offset[c];
    const Vec3 obj_offset = 0.02 * Vec3(g(rng), g(rng), g(rng));
    const double obj_angle = std::fmod(std::abs(3.0 * g(rng)), M_PI);
    set_quat(b.object_quat, 0, quat_about_axis(Vec3(g(rng), g(rng), g(rng)), obj_angle));
    for (int c = 0; c < 3; ++c) b.object_pos[c] = obj_offset[c];
    b.run(p);
    EXPECT_NEAR(b.term(0, kRewardHand), std::exp(-p.a_p_hand * mean_tip), 1e-12);
    EXPECT_NEAR(b.term(0, kRewardWrist),
                std::exp(-p.a_p_wrist * wrist_offset.norm()) + std::exp(-p.a_r_wrist * wrist_angle), 1e-9);
    EXPECT_NEAR(b.term(0, kRewardObject),
                std::exp(-p.a_p_obj * obj_offset.norm()) + std::exp(-p.a_r_obj * obj_angle), 1e-9);
  }
}

TEST(Reward, ObjectTermLatchesOnPalmProximity) {
  Buffers b(1, 0, 0, 0);
  const RewardParams p;
  b.radius[0] = 0.08;
  const double threshold = b.radius[0] + p.delta;
  b.palm[0] = threshold + 1e-9;  // just outside: inactive
  b.run(p);
  EXPECT_EQ(b.latch[0], 0);
  EXPECT_EQ(b.term(0, kRewardObject), 0.0);
  b.palm[0] = threshold - 1e-9;  // first time inside: active at this very step
  b.run(p);
  EXPECT_EQ(b.latch[0], 1);
  EXPECT_DOUBLE_EQ(b.term(0, kRewardObject), 2.0);
  b.palm[0] = 10.0;  // far away again: stays active
  b.run(p);
  EXPECT_EQ(b.latch[0], 1);
  EXPECT_DOUBLE_EQ(b.term(0, kRewardObject), 2.0);
  b.latch[0] = 0;  // caller resets at episode start
  b.run(p);
  EXPECT_EQ(b.latch[0], 0);
  EXPECT_EQ(b.term(0, kRewardObject), 0.0);
}

TEST(Reward, ContactCollisionAndRegularization) {
  Buffers b(2, 2, 1, 3);
  const double readings[11] = {0.0, 1.0, 0.5, 0.51, 1.0, 0.0, 0.2, 1.0, 0.9, 0.0, 0.49};
  for (int k = 0; k < 11; ++k) b.contact[11 + k] = readings[k];  // row 1: five entries above 0.5
  const double hand_forces[6] = {3, 4, 0, 0, 0, -2};          // norms 5 and 2
  const double arm_forces[3] = {1, 2, 2};                    // norm 3
  const double qdot[3] = {2, -3, 6};                          // norm 7
  for (int k = 0; k < 6; ++k) b.hand_forces[6 + k] = hand_forces[k];
  for (int k = 0; k < 3; ++k) b.arm_forces[3 + k] = arm_forces[k];
  for (int k = 0; k < 3; ++k) b.qdot[3 + k] = qdot[k];
  RewardParams p;
  b.run(p);
  EXPECT_EQ(b.term(1, kRewardContact), 5.0);
  EXPECT_DOUBLE_EQ(b.term(1, kRewardCollision), -10.0);
  EXPECT_DOUBLE_EQ(b.term(1, kRewardRegularization), -p.a_v * 7.0);
  // Row 0 is untouched by row 1's data.
  EXPECT_EQ(b.term(0, kRewardContact), 0.0);
  EXPECT_EQ(b.term(0, kRewardCollision), 0.0);
  EXPECT_EQ(b.term(0, kRewardRegularization), 0.0);
}

TEST(Reward, TotalIsTheWeightedSumOfTheTerms) {
  std::mt19937 rng(11);
  std::uniform_real_distribution<double> u(-0.2, 0.2);
  Buffers b(64, 3, 4, 23);
  for (auto* v : {&b.object_pos, &b.ref_object_pos, &b.tips, &b.ref_tips, &b.wrist_pos, &b.ref_wrist_pos, &b.palm,
                  &b.center, &b.hand_forces, &b.arm_forces, &b.qdot, &b.object_quat, &b.wrist_quat}) {
    for (double& x : *v) x = u(rng);
  }
  for (double& x : b.contact) x = u(rng) > 0.0 ? 1.0 : 0.0;
  RewardParams p;
  p.w_obj = 3.0;
  p.w_hand = 0.0;
  p.w_penalty = 2.5;
  b.run(p);
  for (Index i = 0; i < b.n; ++i) {
    const double want = p.w_obj * b.term(i, 0) + p.w_hand * b.term(i, 1) + p.w_wrist * b.term(i, 2) +
                        p.w_contact * b.term(i, 3) + p.w_penalty * (b.term(i, 4) + b.term(i, 5));
    EXPECT_NEAR(b.total[i], want, 1e-12);
    EXPECT_LE(b.term(i, kRewardCollision), 0.0);
    EXPECT_LE(b.term(i, kRewardRegularization), 0.0);
  }
}

TEST(Reward, RowsAreIndependentOfTheBatch) {
  std::mt19937 rng(5);
  std::uniform_real_distribution<double> u(-0.3, 0.3);
  Buffers all(8, 2, 0, 5);
  for (auto* v : {&all.object_pos, &all.tips, &all.wrist_pos, &all.palm, &all.hand_forces, &all.qdot,
                  &all.wrist_quat}) {
    for (double& x : *v) x = u(rng);
  }
  all.run();
  for (Index i = 0; i < all.n; ++i) {
    Buffers one(1, 2, 0, 5);
    auto copy_row = [i](const std::vector<double>& from, std::vector<double>& to) {
      const size_t w = to.size();
      for (size_t k = 0; k < w; ++k) to[k] = from[i * w + k];
    };
    copy_row(all.object_pos, one.object_pos);
    copy_row(all.tips, one.tips);
    copy_row(all.wrist_pos, one.wrist_pos);
    copy_row(all.palm, one.palm);
    copy_row(all.hand_forces, one.hand_forces);
    copy_row(all.qdot, one.qdot);
    copy_row(all.wrist_quat, one.wrist_quat);
    one.run();
    EXPECT_EQ(one.total[0], all.total[i]);
    EXPECT_EQ(one.latch[0], all.latch[i]);
  }
}

TEST(Reward, ParamsRejectNegativeOrNonFinite) {
  EXPECT_NO_THROW(RewardParams().validate());
  RewardParams p;
  p.a_v = -0.1;
  try {
    p.validate();
    FAIL() << "expected std::invalid_argument";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("a_v"), std::string::npos);
  }
  RewardParams q;
  q.delta = std::numeric_limits<double>::quiet_NaN();
  EXPECT_THROW(q.validate(), std::invalid_argument);
  Buffers b(1, 0, 0, 0);
  EXPECT_THROW(b.run(q), std::invalid_argument);
}

}  // namespace
}  // namespace dsr
