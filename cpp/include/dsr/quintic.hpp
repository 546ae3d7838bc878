/// @file quintic.hpp
/// @brief Quintic task-space interpolation over one policy step (20 Hz policy -> 120 Hz physics: 6 substeps).
///
/// Boundary rule of one segment of duration T, for a position p in R^D:
///   p(0) = p0, p'(0) = v0 (the end velocity of the previous segment), p''(0) = 0,
///   p(T) = p1, p'(T) = v1 = (p1 - p0) / T (secant rule),            p''(T) = 0.
/// Feeding v1 back as the next segment's v0 makes position, velocity and acceleration continuous across
/// consecutive policy steps, while each segment only needs the new target (no look-ahead). With s = t / T,
/// e = p1 - p0 and b(s) = 6 s^3 - 8 s^4 + 3 s^5 (b(0) = 0, b(1) = 1, b'(0) = b''(0) = b''(1) = 0, b'(1) = 1):
///   p(t) = p0 + e b(s) + v0 T (s - b(s)).
///
/// Rotations use the same quintic in the tangent space at the segment start: R(t) = R0 exp(phi(t)) with
/// phi(0) = 0, phi'(0) = w0, phi(T) = log(R0^T R1), phi'(T) = phi(T) / T, phi''(0) = phi''(T) = 0. The body
/// angular velocity is w(t) = J_r(phi(t)) phi'(t) (R' = R [w]^). Because J_r(phi) phi = phi, the body angular
/// velocity at t = T is exactly phi(T) / T, expressed in the frame R1, which is the next segment's R0: feeding
/// it back as the next w0 gives C1 continuity on SO(3).
///
/// Samples are at t_k = k T / S, k = 1..S, so the last sample is the target itself.
#pragma once

#include "dsr/types.hpp"

namespace dsr {

/// Timing of one interpolated policy step.
struct QuinticTiming {
  /// Segment duration T, s (one policy step at 20 Hz).
  double duration = 0.05;
  /// Number of samples S per segment (120 Hz physics / 20 Hz policy).
  Index substeps = 6;

  /// Throws std::invalid_argument unless duration is finite and > 0 and substeps >= 1.
  void validate() const;
};

/// Quintic interpolation of n rows of D-dimensional positions over one segment.
/// @param p0   (n, D) segment start position.
/// @param v0   (n, D) start velocity (the previous segment's v1), units of p per second.
/// @param p1   (n, D) segment end position (the new target).
/// @param pos  (n, S, D) output: p(t_k), k = 1..S.
/// @param vel  (n, S, D) output: p'(t_k).
/// @param acc  (n, S, D) output: p''(t_k); may be null.
/// @param v1   (n, D) output: end velocity (p1 - p0) / T, to feed back as the next v0.
void quintic_positions(const double* p0, const double* v0, const double* p1, Index n, Index dim,
                       const QuinticTiming& timing, double* pos, double* vel, double* acc, double* v1);

/// Quintic interpolation on SO(3) of n rows over one segment.
/// @param q0_wxyz   (n, 4) start orientation (body to world), normalized here.
/// @param w0        (n, 3) start body angular velocity (frame R0; the previous segment's w1), rad/s.
/// @param q1_wxyz   (n, 4) end orientation, normalized here.
/// @param quat_wxyz (n, S, 4) output: R(t_k), w >= 0.
/// @param ang_vel   (n, S, 3) output: body angular velocity at t_k, frame R(t_k), rad/s.
/// @param w1        (n, 3) output: log(R0^T R1) / T, the body angular velocity at t = T, frame R1.
void quintic_rotations(const double* q0_wxyz, const double* w0, const double* q1_wxyz, Index n,
                       const QuinticTiming& timing, double* quat_wxyz, double* ang_vel, double* w1);

}  // namespace dsr
