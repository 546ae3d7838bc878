/// @file safety_filter.hpp
/// @brief The deployment safety layer's 1 kHz jerk-limited tracking filter over B robots x n joints.
///
/// Every joint command leaves the runtime through this filter (docs/deploy.md). Each tick it picks one jerk j
/// per joint and integrates a' = a + j dt, v' = v + a' dt, q' = q + v' dt, so that the emitted stream q_k has
/// finite differences v_k = (q_k - q_{k-1}) / dt, a_k = (v_k - v_{k-1}) / dt, j_k = (a_k - a_{k-1}) / dt inside
/// the (soft) limits |j| <= J, |a| <= A, |v| <= V and q_min <= q <= q_max, for ANY input: NaN, Inf, jumps,
/// alternating extremes. The jerk is chosen by
///   1. a tracking cascade (position error -> velocity -> acceleration) with the input's finite differences as
///      feed-forward: in sync with a feasible input, the filter reproduces it exactly;
///   2. the jerk box [max(-J, (-A - a)/dt), min(J, (A - a)/dt)] (|j| <= J, |a'| <= A);
///   3. velocity braking: v' + a'^2 / 2J + a' dt <= V for a' > 0 and the mirror bound (closed-form jerk interval;
///      where it misses the box, the box's braking extreme);
///   4. position braking: q' + D_stop(v', a') + 2 |v'| dt + 2 |a'| dt^2 <= q_max (and the mirror for q_min), D_stop
///      the time-optimal stop displacement; where the chosen jerk fails, bisection toward the box's braking jerk.
/// The arithmetic is, operation by operation, that of the NumPy reference python/dsr/reference/safety_filter.py
/// (so the two agree to the last bit on the same machine); the Python SafetyLayer (python/dsr/deploy/safety.py)
/// turns the per-tick hit counts returned here into its counters and log records.
///
/// Units: positions [rad], velocities [rad/s], accelerations [rad/s^2], jerks [rad/s^3], dt [s]. Arrays are
/// row-major float64: (B, n) per robot and joint, (n,) per joint.
#pragma once

#include <cstdint>

#include "dsr/types.hpp"

namespace dsr {

/// The tracking cascade producing the desired jerk (tracking quality only, not part of the guarantee).
struct SafetyFilterGains {
  double kq = 20.0;                 ///< [1/s] position error -> velocity correction (capped by the sqrt law)
  double kv = 100.0;                ///< [1/s] velocity error -> acceleration
  double sqrt_acc_fraction = 0.5;   ///< deceleration the sqrt law assumes, as a fraction of a_max
  double stop_kv = 50.0;            ///< [1/s] the smooth stop: velocity -> 0
  double stop_fraction = 0.5;       ///< the smooth stop's acceleration and jerk, as a fraction of the limits
  int bisection_steps = 6;          ///< position-braking bisection steps
};

/// Per-tick events, in the order the SafetyLayer logs them. Row events count robots, joint events count
/// (robot, joint) pairs; the bitmask returned by safety_filter_step has bit k set when event k occurred.
enum SafetyEvent : int {
  kNonfiniteCommand = 0,     ///< row: the command had a NaN/Inf (held and stopped)
  kStopTicks = 1,            ///< row: smooth stop requested (or forced by a non-finite command)
  kPositionTargetClipped = 2,
  kAccelerationLimited = 3,
  kJerkLimited = 4,
  kVelocityBraking = 5,
  kPositionBraking = 6,
  kBrakingConflict = 7,
  kLimitViolation = 8,       ///< a hard limit exceeded by an emitted command (never, by construction)
  kNumSafetyEvents = 9
};
constexpr int kNumRowEvents = 2;    ///< kNonfiniteCommand, kStopTicks
constexpr int kNumJointEvents = 7;  ///< kPositionTargetClipped .. kLimitViolation

/// The const model: soft limits (enforced), hard limits (checked on every emitted command), gains, dt.
class SafetyFilterModel {
 public:
  /// All limit arrays are (n,). Soft: q_min < q_max, v_max, a_max, j_max > 0; hard: q_min, q_max, v_max, a_max
  /// (finite). dt > 0 [s]. Throws std::invalid_argument (naming the argument) otherwise.
  SafetyFilterModel(Index num_joints, const double* q_min, const double* q_max, const double* v_max,
                    const double* a_max, const double* j_max, const double* hard_q_min, const double* hard_q_max,
                    const double* hard_v_max, const double* hard_a_max, const SafetyFilterGains& gains, double dt);

  Index num_joints() const { return n_; }
  double dt() const { return dt_; }
  const SafetyFilterGains& gains() const { return gains_; }

  Eigen::ArrayXd q_min, q_max, v_max, a_max, j_max;  ///< soft limits (n,)
  Eigen::ArrayXd hard_q_min, hard_q_max, hard_v_max, hard_a_max;  ///< hard limits (n,)

 private:
  Index n_;
  SafetyFilterGains gains_;
  double dt_;
};

/// The preallocated per-robot filter state and the per-tick event counts (no allocation after construction).
struct SafetyFilterState {
  /// State for `batch` robots of the model's joint count, at rest at the soft limits' midpoint until reset().
  SafetyFilterState(const SafetyFilterModel& model, Index batch);

  /// At rest at q0 (B, n) [rad] (finite; the caller checks the hard limits); each row's position limits become
  /// the soft ones widened to include q0 (so the state starts inside its invariant set).
  void reset(const SafetyFilterModel& model, const double* q0);

  Index batch, num_joints;
  // (B, n) row-major: the emitted command and its finite differences; the previous (clipped) target and its
  // clipped finite differences; the row's position limits (soft, widened by reset).
  Eigen::ArrayXd q, v, a, qd_prev, vr_prev, ar_prev, q_min, q_max;
  Eigen::ArrayXd target;  ///< (B, n) scratch: this tick's sanitized target
  /// Last tick's counts: row_hits (kNumRowEvents,) robots; joint_hits (kNumJointEvents, n) robots per joint.
  std::int64_t row_hits[kNumRowEvents];
  Eigen::Array<std::int64_t, Eigen::Dynamic, 1> joint_hits;
};

/// One control tick for all B robots.
///
/// @param q_cmd (B, n) commanded positions [rad], NaN/Inf allowed (that robot holds its last target and stops
///        smoothly); nullptr: hold the last target.
/// @param stop (B,) nonzero: smooth stop of that robot (watchdog, rejected policy output); nullptr: none.
/// @param q_out (B, n) the safe command [rad] (also in state.q); may be nullptr.
/// @return the bitmask of this tick's SafetyEvent; the counts are in state.row_hits / state.joint_hits.
unsigned safety_filter_step(const SafetyFilterModel& model, SafetyFilterState& state, const double* q_cmd,
                            const std::uint8_t* stop, double* q_out);

/// Displacement of the time-optimal stop of upward motion (the largest q reached, >= 0) from velocity v and
/// acceleration a, under jerk limit J and acceleration limit A (jerk -J down to a_m >= -A, hold, +J up to rest).
double stop_displacement(double v, double a, double J, double A);

}  // namespace dsr
