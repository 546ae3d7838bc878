/// @file residual.hpp
/// @brief Task-space residual action integration (paper Sec. 3.4, Table 6) and its application to a reference.
///
/// Residual layout (kResidualDim = 18 per environment), see docs/conventions.md:
///   [0:3]   wrist position residual, world frame, m
///   [3:6]   wrist rotation residual, a rotation vector, rad (frame given by RotationComposition)
///   [6:18]  fingertip position residuals, 4 x 3 (thumb, index, middle, ring), wrist frame, m
///
/// One policy step (20 Hz) of the integrator, per component j:
///   u_c   = clamp(u_j, -action_clip, action_clip)         (u_j non-finite -> 0; action_clip <= 0: no clamp)
///   u_f_j = alpha u_c + (1 - alpha) u_f_j                 (EMA, Eq. in Sec. 3.4)
///   d_j   = clamp(d_j + scale_j u_f_j dt, lower_j, upper_j)
/// The state (u_f, d) is owned by the caller: the kernel updates it in place, which lets the training loop keep
/// it in whatever buffer it likes and reset environments independently.
#pragma once

#include <array>
#include <cstdint>

#include "dsr/types.hpp"

namespace dsr {

/// Width of one residual row.
constexpr Index kResidualDim = 18;
/// Number of fingertips in the residual (thumb, index, middle, ring).
constexpr Index kResidualFingertips = 4;

/// How the wrist rotation residual dr composes with the reference wrist rotation R_ref (both map wrist to world).
enum class RotationComposition {
  kWorld,  ///< R = exp(dr) R_ref: dr is a rotation vector in the world frame (default).
  kLocal,  ///< R = R_ref exp(dr): dr is a rotation vector in the reference wrist frame.
};

/// Constant parameters of the residual integrator. Defaults are the paper's (Table 6).
struct ResidualParams {
  using Row = std::array<double, kResidualDim>;

  /// EMA coefficient alpha in (0, 1]; 1 disables smoothing.
  double alpha = 0.8;
  /// Policy time step, s (20 Hz).
  double dt = 0.05;
  /// Per-component scale s (units per second per unit action): 0.02 m, 5 deg (in rad), 0.03 m.
  Row scale = default_scale();
  /// Lower residual bounds (each <= 0): -0.10 m, -40 deg (in rad), -0.05 m.
  Row lower = default_lower();
  /// Upper residual bounds (each >= 0): +0.10 m, +40 deg (in rad), +0.05 m.
  Row upper = default_upper();
  /// The raw action is clamped to [-action_clip, action_clip] first (policy actions are normalized);
  /// action_clip <= 0 disables this clamp.
  double action_clip = 1.0;
  /// Composition rule of the wrist rotation residual.
  RotationComposition rotation_composition = RotationComposition::kWorld;

  static Row default_scale();
  static Row default_lower();
  static Row default_upper();

  /// Throws std::invalid_argument naming the offending field unless lower <= 0 <= upper, scale > 0 (all finite),
  /// 0 < alpha <= 1, dt > 0 and action_clip finite.
  void validate() const;
};

/// The batched residual integrator: const parameters, no per-call allocation, no hidden state.
class ResidualIntegrator {
 public:
  /// Validates params (std::invalid_argument on failure).
  explicit ResidualIntegrator(const ResidualParams& params);

  const ResidualParams& params() const { return params_; }

  /// One policy step for n environments.
  /// @param u           (n, 18) raw policy action; non-finite components are treated as 0.
  /// @param u_filtered  (n, 18) EMA state, updated in place; must be finite.
  /// @param delta       (n, 18) integrated, clipped residual, updated in place; must be finite.
  /// @param nonfinite   (n,) output: 1 where the row of u had a NaN or infinite component, else 0. May be null.
  /// After the call every delta component lies in [lower, upper] and u_filtered is finite.
  void step(const double* u, double* u_filtered, double* delta, std::uint8_t* nonfinite, Index n) const;

  /// Applies residuals to a reference target (n rows).
  /// @param wrist_pos_ref   (n, 3) reference wrist position, world frame, m.
  /// @param wrist_quat_ref  (n, 4) reference wrist orientation (wrist to world), wxyz; normalized here.
  /// @param fingertips_ref  (n, 12) reference fingertip positions, wrist frame, m.
  /// @param delta           (n, 18) residuals.
  /// @param wrist_pos       (n, 3) output: wrist_pos_ref + delta[0:3].
  /// @param wrist_quat      (n, 4) output, wxyz with w >= 0: exp(dr) R_ref (kWorld) or R_ref exp(dr) (kLocal).
  /// @param fingertips      (n, 12) output: fingertips_ref + delta[6:18], wrist frame.
  void apply(const double* wrist_pos_ref, const double* wrist_quat_ref, const double* fingertips_ref,
             const double* delta, double* wrist_pos, double* wrist_quat, double* fingertips, Index n) const;

 private:
  ResidualParams params_;
};

/// Zeroes the rows env_ids[0..count) of u_filtered and delta (both (n, 18)). Ids must lie in [0, n).
void reset_residual_state(const std::int64_t* env_ids, Index count, double* u_filtered, double* delta);

}  // namespace dsr
