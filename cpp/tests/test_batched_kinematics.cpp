#include <gtest/gtest.h>

#include <algorithm>
#include <atomic>
#include <mutex>
#include <thread>
#include <cstring>
#include <random>
#include <vector>

#include "dsr/batched_kinematics.hpp"
#include "dsr/default_description.hpp"
#include "dsr/rotation.hpp"

#if defined(__unix__)
#include <sys/wait.h>
#include <unistd.h>
#endif

namespace dsr {
namespace {

constexpr int kJ = HandModel::kNumJoints;

const ArmModel& arm_model() {
  static const ArmModel m(default_arm_description(), Pose(quat_to_matrix(Vec4(0.9, 0.1, -0.2, 0.35)),
                                                          Vec3(0.1, -0.2, 0.3)),
                          Pose(quat_to_matrix(Vec4(0.38, 0.0, 0.0, 0.92)), Vec3(0.0, 0.0, 0.1)));
  return m;
}

const HandModel& hand_model() {
  static const HandModel m(default_hand_description());
  return m;
}

std::vector<double> uniform_arm_q(std::mt19937& rng, Index n) {
  std::uniform_real_distribution<double> u(0.0, 1.0);
  std::vector<double> q(kArmJoints * n);
  for (Index i = 0; i < n; ++i) {
    for (int j = 0; j < kArmJoints; ++j) {
      q[kArmJoints * i + j] = arm_model().q_min()[j] + (arm_model().q_max()[j] - arm_model().q_min()[j]) * u(rng);
    }
  }
  return q;
}

std::vector<double> uniform_hand_q(std::mt19937& rng, Index n) {
  std::uniform_real_distribution<double> u(0.0, 1.0);
  std::vector<double> q(kJ * n);
  for (Index i = 0; i < n; ++i) {
    for (int j = 0; j < kJ; ++j) {
      q[kJ * i + j] = hand_model().q_min()[j] + (hand_model().q_max()[j] - hand_model().q_min()[j]) * u(rng);
    }
  }
  return q;
}

bool same_bits(const std::vector<double>& a, const std::vector<double>& b) {
  return a.size() == b.size() && std::memcmp(a.data(), b.data(), a.size() * sizeof(double)) == 0;
}

TEST(ThreadPool, CoversEveryRowExactlyOnce) {
  for (int threads : {1, 2, 3, 5}) {
    ThreadPool pool(threads);
    EXPECT_EQ(pool.num_threads(), threads);
    for (Index n : {0, 1, 7, 100, 1001}) {
      std::vector<std::atomic<int>> hits(static_cast<size_t>(n));
      for (int call = 0; call < 20; ++call) {
        pool.parallel_for(n, 3, [&](Index b, Index e) {
          EXPECT_LE(0, b);
          EXPECT_LT(b, e);
          EXPECT_LE(e, n);
          for (Index i = b; i < e; ++i) hits[static_cast<size_t>(i)].fetch_add(1);
        });
      }
      for (Index i = 0; i < n; ++i) EXPECT_EQ(hits[static_cast<size_t>(i)].load(), 20) << "row " << i;
    }
  }
}

TEST(ThreadPool, UsesWorkerThreadsOnLargeBatches) {
  // With 1 thread every range runs on the caller; with more, some ranges may run elsewhere. The thread ids seen
  // are at most num_threads.
  ThreadPool pool(3);
  std::mutex m;
  std::vector<std::thread::id> ids;
  pool.parallel_for(10000, 1, [&](Index, Index) {
    std::lock_guard<std::mutex> lock(m);
    if (std::find(ids.begin(), ids.end(), std::this_thread::get_id()) == ids.end()) {
      ids.push_back(std::this_thread::get_id());
    }
  });
  EXPECT_GE(ids.size(), 1u);
  EXPECT_LE(ids.size(), 3u);
}

#if defined(__unix__)
TEST(ThreadPool, WorksAndShutsDownInAForkedChild) {
  // The child has none of the parent's workers: a call must still cover every row (on the caller alone), and
  // destroying the pool must neither hang nor abort.
  auto* pool = new ThreadPool(3);
  pool->parallel_for(100, 1, [](Index, Index) {});
  const pid_t pid = fork();
  ASSERT_GE(pid, 0);
  if (pid == 0) {
    std::vector<int> hits(1000, 0);
    pool->parallel_for(1000, 1, [&](Index b, Index e) {
      for (Index i = b; i < e; ++i) ++hits[static_cast<size_t>(i)];
    });
    delete pool;
    _exit(std::all_of(hits.begin(), hits.end(), [](int h) { return h == 1; }) ? 0 : 1);
  }
  int status = 0;
  ASSERT_EQ(waitpid(pid, &status, 0), pid);
  EXPECT_TRUE(WIFEXITED(status) && WEXITSTATUS(status) == 0);
  delete pool;
}
#endif

TEST(BatchedKinematics, FkAndIkAreBitIdenticalToTheSingleThreadedModels) {
  std::mt19937 rng(0);
  const Index n = 333;
  const std::vector<double> q_true = uniform_arm_q(rng, n);
  std::vector<double> pos(3 * n), quat(4 * n);
  arm_model().fk(q_true.data(), pos.data(), quat.data(), nullptr, nullptr, n);
  std::vector<double> q_init = q_true;
  std::uniform_real_distribution<double> perturb(-0.3, 0.3);
  for (double& v : q_init) v += perturb(rng);
  ArmIkSettings settings;
  settings.max_iterations = 20;
  std::vector<double> q_ref(kArmJoints * n), e_ref(n), r_ref(n);
  std::vector<std::int32_t> it_ref(n);
  std::vector<std::uint8_t> c_ref(n);
  arm_model().ik(pos.data(), quat.data(), q_init.data(), settings, q_ref.data(), e_ref.data(), r_ref.data(),
                 it_ref.data(), c_ref.data(), n);
  const std::vector<double> hq = uniform_hand_q(rng, n);
  std::vector<double> tips_ref(12 * n), hq_ref(kJ * n), reach_ref(4 * n);
  hand_model().forward(hq.data(), tips_ref.data(), n);
  hand_model().inverse(tips_ref.data(), hq_ref.data(), reach_ref.data(), n);

  for (int threads : {1, 2, 4}) {
    BatchedKinematics batched(arm_model(), hand_model(), threads);
    std::vector<double> p2(3 * n), q2(4 * n);
    batched.arm_fk(q_true.data(), p2.data(), q2.data(), n);
    EXPECT_TRUE(same_bits(p2, pos) && same_bits(q2, quat)) << threads << " threads";
    std::vector<double> q(kArmJoints * n), e(n), r(n);
    std::vector<std::int32_t> it(n);
    std::vector<std::uint8_t> c(n);
    batched.arm_ik(pos.data(), quat.data(), q_init.data(), settings, q.data(), e.data(), r.data(), it.data(),
                   c.data(), n);
    EXPECT_TRUE(same_bits(q, q_ref) && same_bits(e, e_ref) && same_bits(r, r_ref)) << threads << " threads";
    EXPECT_EQ(it, it_ref);
    EXPECT_EQ(c, c_ref);
    std::vector<double> tips(12 * n), hq2(kJ * n), reach(4 * n);
    batched.hand_fk(hq.data(), tips.data(), n);
    batched.hand_ik(tips.data(), hq2.data(), reach.data(), n);
    EXPECT_TRUE(same_bits(tips, tips_ref) && same_bits(hq2, hq_ref) && same_bits(reach, reach_ref));
  }
}

/// Targets of S substeps along a reachable path: FK of joints moving from a random q a little per substep;
/// fingertips FK of random hand joints.
struct TaskTargets {
  Index n, S;
  std::vector<double> positions, quats, q_init;
};

TaskTargets make_targets(std::mt19937& rng, Index n, Index S) {
  TaskTargets t{n, S, std::vector<double>(n * S * kTaskPositionDim), std::vector<double>(n * S * 4), {}};
  std::vector<double> q0 = uniform_arm_q(rng, n);
  std::uniform_real_distribution<double> step(-0.05, 0.05);
  t.q_init = q0;
  for (Index k = 0; k < S; ++k) {
    for (Index i = 0; i < n; ++i) {
      for (int j = 0; j < kArmJoints; ++j) {
        double& v = q0[kArmJoints * i + j];
        v = std::clamp(v + step(rng), arm_model().q_min()[j], arm_model().q_max()[j]);
      }
    }
    std::vector<double> pos(3 * n), quat(4 * n), tips(12 * n);
    arm_model().fk(q0.data(), pos.data(), quat.data(), nullptr, nullptr, n);
    hand_model().forward(uniform_hand_q(rng, n).data(), tips.data(), n);
    for (Index i = 0; i < n; ++i) {
      double* p = &t.positions[kTaskPositionDim * (i * S + k)];
      for (int c = 0; c < 3; ++c) p[c] = pos[3 * i + c];
      for (int c = 0; c < 12; ++c) p[3 + c] = tips[12 * i + c];
      for (int c = 0; c < 4; ++c) t.quats[4 * (i * S + k) + c] = quat[4 * i + c];
    }
  }
  return t;
}

ControlLayout shuffled_layout(std::mt19937& rng, Index nu) {
  std::vector<std::int64_t> cols(static_cast<size_t>(nu));
  for (Index c = 0; c < nu; ++c) cols[static_cast<size_t>(c)] = c;
  std::shuffle(cols.begin(), cols.end(), rng);
  ControlLayout layout;
  layout.nu = nu;
  for (int j = 0; j < kArmJoints; ++j) layout.arm_cols[j] = cols[j];
  for (int j = 0; j < kJ; ++j) layout.hand_cols[j] = cols[kArmJoints + j];
  return layout;
}

TEST(BatchedKinematics, TaskSpaceControlsEqualTheSubstepLoopOfTheModels) {
  std::mt19937 rng(1);
  const Index n = 97, S = 6, nu = 26;  // nu > 23: columns the kernel must not touch
  const TaskTargets t = make_targets(rng, n, S);
  const ControlLayout layout = shuffled_layout(rng, nu);
  ArmIkSettings settings;
  settings.max_iterations = 20;

  // The loop the environment ran before: arm IK per substep warm-started from the previous, hand IK per row.
  std::vector<double> expected(n * S * nu, -7.0), q = t.q_init, worst_pos(n, 0.0), worst_rot(n, 0.0);
  for (Index k = 0; k < S; ++k) {
    std::vector<double> pos(3 * n), quat(4 * n), tips(12 * n), qk(kArmJoints * n), e(n), r(n), hq(kJ * n),
        reach(4 * n);
    std::vector<std::int32_t> it(n);
    std::vector<std::uint8_t> c(n);
    for (Index i = 0; i < n; ++i) {
      const double* p = &t.positions[kTaskPositionDim * (i * S + k)];
      std::copy(p, p + 3, &pos[3 * i]);
      std::copy(p + 3, p + 15, &tips[12 * i]);
      std::copy(&t.quats[4 * (i * S + k)], &t.quats[4 * (i * S + k)] + 4, &quat[4 * i]);
    }
    arm_model().ik(pos.data(), quat.data(), q.data(), settings, qk.data(), e.data(), r.data(), it.data(), c.data(),
                   n);
    hand_model().inverse(tips.data(), hq.data(), reach.data(), n);
    for (Index i = 0; i < n; ++i) {
      double* row = &expected[nu * (i * S + k)];
      for (int j = 0; j < kArmJoints; ++j) row[layout.arm_cols[j]] = qk[kArmJoints * i + j];
      for (int j = 0; j < kJ; ++j) row[layout.hand_cols[j]] = hq[kJ * i + j];
      worst_pos[i] = std::max(worst_pos[i], e[i]);
      worst_rot[i] = std::max(worst_rot[i], r[i]);
    }
    q = qk;
  }

  for (int threads : {1, 2, 3}) {
    BatchedKinematics batched(arm_model(), hand_model(), threads);
    std::vector<double> ctrl(n * S * nu, -7.0), q_last(kArmJoints * n), e(n), r(n);
    batched.task_space_controls(t.positions.data(), t.quats.data(), t.q_init.data(), settings, true, layout,
                                ctrl.data(), q_last.data(), e.data(), r.data(), n, static_cast<int>(S));
    EXPECT_TRUE(same_bits(ctrl, expected)) << threads << " threads";
    EXPECT_TRUE(same_bits(q_last, q));
    EXPECT_TRUE(same_bits(e, worst_pos) && same_bits(r, worst_rot));

    // Without the hand, its columns keep what was there.
    std::vector<double> arm_only(n * S * nu, -7.0);
    batched.task_space_controls(t.positions.data(), t.quats.data(), t.q_init.data(), settings, false, layout,
                                arm_only.data(), q_last.data(), nullptr, nullptr, n, static_cast<int>(S));
    for (Index row = 0; row < n * S; ++row) {
      for (int j = 0; j < kArmJoints; ++j) {
        EXPECT_EQ(arm_only[nu * row + layout.arm_cols[j]], expected[nu * row + layout.arm_cols[j]]);
      }
      for (int j = 0; j < kJ; ++j) EXPECT_EQ(arm_only[nu * row + layout.hand_cols[j]], -7.0);
    }
  }
}

TEST(BatchedKinematics, TaskSpaceControlsTrackReachableTargets) {
  // Targets along a path of small joint steps are reachable: each substep's arm joints put the wrist on its
  // target (FK round trip). (The hand columns are the hand IK's, compared bit for bit above.)
  std::mt19937 rng(2);
  const Index n = 40, S = 6;
  const TaskTargets t = make_targets(rng, n, S);
  ControlLayout layout;
  layout.nu = 23;
  for (int j = 0; j < kArmJoints; ++j) layout.arm_cols[j] = j;
  for (int j = 0; j < kJ; ++j) layout.hand_cols[j] = kArmJoints + j;
  ArmIkSettings settings;
  settings.max_iterations = 50;
  BatchedKinematics batched(arm_model(), hand_model(), 2);
  std::vector<double> ctrl(n * S * 23), q_last(kArmJoints * n);
  batched.task_space_controls(t.positions.data(), t.quats.data(), t.q_init.data(), settings, true, layout,
                              ctrl.data(), q_last.data(), nullptr, nullptr, n, static_cast<int>(S));
  for (Index row = 0; row < n * S; ++row) {
    double pos[3], quat[4];
    arm_model().fk(&ctrl[23 * row], pos, quat, nullptr, nullptr, 1);
    const double* target = &t.positions[kTaskPositionDim * row];
    EXPECT_LT((Eigen::Map<const Vec3>(pos) - Eigen::Map<const Vec3>(target)).norm(), 1e-4) << "row " << row;
    EXPECT_LT(geodesic_angle(quat_to_matrix(Vec4(Eigen::Map<const Vec4>(quat))),
                             quat_to_matrix(Vec4(Eigen::Map<const Vec4>(&t.quats[4 * row])))),
              1e-3);
  }
}


TEST(BatchedKinematics, SolveIkLeavesTheFkOfItsSolutionForAChainedSolve) {
  // The task-space kernel skips a chained solve's first FK (data_holds_q): valid only if every solve returns
  // with data = FK(q), whether it converged or stopped at the iteration cap.
  std::mt19937 rng(3);
  const std::vector<double> q_true = uniform_arm_q(rng, 50), q_start = uniform_arm_q(rng, 50);
  for (int cap : {0, 1, 3, 50}) {
    ArmIkSettings settings;
    settings.max_iterations = cap;
    for (Index i = 0; i < 50; ++i) {
      ArmData data, fresh, chained_data;
      ArmVector q = Eigen::Map<const ArmVector>(&q_start[kArmJoints * i]);
      arm_model().forward_kinematics(Eigen::Map<const ArmVector>(&q_true[kArmJoints * i]), fresh);
      const Pose target = fresh.T_tool_to_world;
      arm_model().solve_ik(target.R, target.t, q, data, settings);
      arm_model().forward_kinematics(q, fresh);
      EXPECT_TRUE(data.T_tool_to_world.t == fresh.T_tool_to_world.t && data.T_tool_to_world.R == fresh.T_tool_to_world.R &&
                  data.joint_axes == fresh.joint_axes && data.joint_origins == fresh.joint_origins)
          << "cap " << cap << " row " << i;
      // A second, chained solve toward a nearby target: skipping its first FK changes nothing.
      const Vec3 next_target = target.t + Vec3(0.01, -0.02, 0.015);
      ArmVector q_a = q, q_b = q;
      chained_data = data;
      const ArmIkResult a = arm_model().solve_ik(target.R, next_target, q_a, fresh, settings);
      const ArmIkResult b = arm_model().solve_ik(target.R, next_target, q_b, chained_data, settings, true);
      EXPECT_TRUE(q_a == q_b);
      EXPECT_EQ(a.iterations, b.iterations);
      EXPECT_EQ(a.position_error, b.position_error);
      EXPECT_EQ(a.rotation_error, b.rotation_error);
    }
  }
}

TEST(BatchedKinematics, ProprioceptionIsTheWristPoseAppliedToTheHandFk) {
  std::mt19937 rng(4);
  const Index n = 1500, nq = 40, stride = 47;  // strided rows: a column slice of a wider state array
  std::uniform_real_distribution<double> u(-2.0, 2.0);
  std::vector<double> state(stride * n);
  for (double& v : state) v = u(rng);
  ProprioceptionLayout layout;
  layout.nq = nq;
  std::vector<std::int64_t> adr(nq);
  for (Index c = 0; c < nq; ++c) adr[static_cast<size_t>(c)] = c;
  std::shuffle(adr.begin(), adr.end(), rng);
  for (int j = 0; j < kArmJoints; ++j) layout.arm_qpos[j] = adr[j];
  for (int j = 0; j < kJ; ++j) layout.hand_qpos[j] = adr[kArmJoints + j];
  layout.palm_in_wrist = Vec3(0.01, -0.02, 0.09);
  const double* qpos = state.data() + 3;
  std::vector<double> ref_quat(4 * n);
  std::normal_distribution<double> g;
  for (double& v : ref_quat) v = g(rng);

  std::vector<std::vector<double>> first;
  for (int threads : {1, 2, 3}) {
    BatchedKinematics batched(arm_model(), hand_model(), threads);
    std::vector<double> q_arm(7 * n), q_hand(16 * n), pos(3 * n), quat(4 * n), R(9 * n), r6(6 * n), tips(12 * n),
        palm(3 * n), angle(n);
    ProprioceptionOutputs out{q_arm.data(), q_hand.data(), pos.data(), quat.data(), R.data(), r6.data(),
                              tips.data(), palm.data(), angle.data()};
    batched.proprioception(qpos, stride, layout, ref_quat.data(), out, n);
    const std::vector<std::vector<double>> all{q_arm, q_hand, pos, quat, R, r6, tips, palm, angle};
    if (first.empty()) {
      first = all;
      for (Index i = 0; i < n; ++i) {
        for (int j = 0; j < kArmJoints; ++j) ASSERT_EQ(q_arm[7 * i + j], qpos[stride * i + layout.arm_qpos[j]]);
        for (int j = 0; j < kJ; ++j) ASSERT_EQ(q_hand[16 * i + j], qpos[stride * i + layout.hand_qpos[j]]);
        ArmData data;
        arm_model().forward_kinematics(Eigen::Map<const ArmVector>(&q_arm[7 * i]), data);
        const Pose& T = data.T_tool_to_world;
        EXPECT_LT((Eigen::Map<const Vec3>(&pos[3 * i]) - T.t).norm(), 1e-15);
        const Mat3 Ri = Eigen::Map<const Mat3R>(&R[9 * i]);
        EXPECT_LT((Ri - T.R).norm(), 1e-12);
        EXPECT_LT((Ri - quat_to_matrix(Vec4(Eigen::Map<const Vec4>(&quat[4 * i])))).norm(), 1e-15);
        EXPECT_EQ(r6[6 * i + 0], Ri(0, 0));
        EXPECT_EQ(r6[6 * i + 4], Ri(1, 1));
        EXPECT_EQ(r6[6 * i + 5], Ri(2, 1));
        double local[12];
        hand_model().forward(&q_hand[16 * i], local, 1);
        for (int k = 0; k < 4; ++k) {
          const Vec3 expected = T * Vec3(Eigen::Map<const Vec3>(local + 3 * k));
          EXPECT_LT((Eigen::Map<const Vec3>(&tips[12 * i + 3 * k]) - expected).norm(), 1e-12);
        }
        EXPECT_LT((Eigen::Map<const Vec3>(&palm[3 * i]) - T * layout.palm_in_wrist).norm(), 1e-12);
        const Mat3 R_ref = quat_to_matrix(Vec4(Eigen::Map<const Vec4>(&ref_quat[4 * i])));
        EXPECT_NEAR(angle[i], matrix_to_axis_angle(Ri.transpose() * R_ref).norm(), 1e-9);
      }
    } else {
      for (size_t a = 0; a < all.size(); ++a) EXPECT_TRUE(same_bits(all[a], first[a])) << threads << " threads, output " << a;
    }
  }
}

}  // namespace
}  // namespace dsr
