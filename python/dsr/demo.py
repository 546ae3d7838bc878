"""The main job's current form: one control step of the grounding pipeline, batched over N environments, on
random references (the data, prior and policy stages replace the random parts in later issues).

reference wrist pose + fingertips -> residual integration (policy action) -> quintic interpolation to 6
substeps -> arm DLS IK and analytic hand IK per substep -> teacher reward. It prints what each kernel produced
and how long it took.
"""
from __future__ import annotations

import time

import numpy as np

from dsr import kernels
from dsr.reference.hand import HandReference

__all__ = ["run_kernel_demo"]


def _timed(label: str, fn):
    t0 = time.perf_counter()
    out = fn()
    return out, (label, time.perf_counter() - t0)


def run_kernel_demo(seed: int = 0, num_envs: int = 1024) -> int:
    rng = np.random.default_rng(seed)
    n = num_envs
    arm = kernels.ArmKinematics.wrist()
    hand = kernels.HandKinematics.from_description()
    timings = []

    # A reachable reference: wrist poses from random arm joints, fingertips from random hand joints.
    q_ref = rng.uniform(arm.q_min + 0.1, arm.q_max - 0.1, size=(n, 7))
    wrist_pos, wrist_quat = arm.fk(q_ref)
    tips_ref = HandReference().fk(HandReference().sample_rule_joints(rng, n)).reshape(n, 12)

    residual = kernels.ResidualIntegrator(n)
    u = rng.normal(size=(n, 18))
    u[0, 0] = np.nan  # a bad policy output: zeroed and flagged, never passed on
    (delta, nonfinite), t = _timed("residual step", lambda: residual.step(u))
    timings.append(t)
    refined, t = _timed("residual apply", lambda: residual.apply(wrist_pos, wrist_quat, tips_ref))
    timings.append(t)

    interp = kernels.QuinticInterpolator(n, position_dim=15)
    interp.reset(None, np.concatenate([wrist_pos, tips_ref], axis=1), wrist_quat)
    samples, t = _timed("quintic 20->120 Hz", lambda: interp.step(np.concatenate([refined.wrist_pos, refined.fingertips], axis=1), refined.wrist_quat))
    timings.append(t)

    q_init = np.clip(q_ref + rng.uniform(-0.05, 0.05, size=(n, 7)), arm.q_min, arm.q_max)
    pos_last = np.ascontiguousarray(samples.positions.pos[:, -1, :3])
    quat_last = np.ascontiguousarray(samples.rotations.quat_wxyz[:, -1])
    ik, t = _timed("arm DLS IK", lambda: arm.ik(pos_last, quat_last, q_init))
    timings.append(t)
    tips_last = np.ascontiguousarray(samples.positions.pos[:, -1, 3:]).reshape(n, 4, 3)
    (q_hand, reach_err), t = _timed("hand analytic IK", lambda: hand.ik(tips_last))
    timings.append(t)

    print(f"dsr demo: one grounding control step for N={n} environments (seed {seed}); random references")
    print(f"  residual: |delta| max {np.abs(delta).max():.4f}, non-finite actions flagged in {int(nonfinite.sum())} env(s)")
    print(f"  arm IK:   {ik.converged.mean() * 100:.2f}% converged, mean {ik.iterations.mean():.2f} iterations, "
          f"max position error {ik.pos_err.max():.2e} m")
    print(f"  hand IK:  fingertip reach error median {np.median(reach_err) * 1e3:.3f} mm, max {reach_err.max() * 1e3:.3f} mm "
          f"(targets moved by the residual may leave the reachable set)")
    for label, dt in timings:
        print(f"  {label:<20} {dt * 1e3:8.3f} ms  ({dt / n * 1e6:.3f} us/env, first call)")
    return 0
