"""Kernel benchmarks: C++ (dsr._core through dsr.kernels, preallocated outputs) against the batched NumPy
reference (dsr.reference), measured in the same run, for N = 1, 64 and 4096.

    python benchmarks/kernels.py [--sizes 1 64 4096] [--min-time 0.2] [--only arm_ik]

Prints, for each kernel and N, the time per row of each implementation and their ratio (NumPy / C++). The
machines are shared and noisy: read the ratios, not the absolute times. Single-threaded (the kernels are).
"""
from __future__ import annotations

import argparse
import os
import sys
import time
from dataclasses import dataclass
from typing import Callable

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from dsr import kernels  # noqa: E402
from dsr.reference import rotation as ref_rotation  # noqa: E402


@dataclass
class Case:
    name: str
    setup: Callable[[int, np.random.Generator], tuple[Callable[[], object], Callable[[], object]]]


def timeit(fn: Callable[[], object], min_time: float) -> float:
    """Best-of-5 mean seconds per call, each round running for about min_time / 5."""
    fn()
    t0 = time.perf_counter()
    fn()
    once = max(time.perf_counter() - t0, 1e-7)
    reps = max(1, int(min_time / 5 / once))
    best = float("inf")
    for _ in range(5):
        t0 = time.perf_counter()
        for _ in range(reps):
            fn()
        best = min(best, (time.perf_counter() - t0) / reps)
    return best


def rotations(n, rng):
    return ref_rotation.quat_to_matrix(rng.normal(size=(n, 4)))


def case_rot6d(n, rng):
    x = rng.normal(size=(n, 6))
    out = np.empty((n, 3, 3))
    return (lambda: kernels.rot6d_to_matrix(x, out=out)), (lambda: ref_rotation.rot6d_to_matrix(x))


def case_quat_to_matrix(n, rng):
    q = rng.normal(size=(n, 4))
    out = np.empty((n, 3, 3))
    return (lambda: kernels.quat_to_matrix(q, out=out)), (lambda: ref_rotation.quat_to_matrix(q))


def case_matrix_to_quat(n, rng):
    R = rotations(n, rng)
    out = np.empty((n, 4))
    return (lambda: kernels.matrix_to_quat(R, out=out)), (lambda: ref_rotation.matrix_to_quat(R))


def case_exp(n, rng):
    v = rng.normal(size=(n, 3))
    out = np.empty((n, 3, 3))
    return (lambda: kernels.axis_angle_to_matrix(v, out=out)), (lambda: ref_rotation.axis_angle_to_matrix(v))


def case_log(n, rng):
    R = rotations(n, rng)
    out = np.empty((n, 3))
    return (lambda: kernels.matrix_to_axis_angle(R, out=out)), (lambda: ref_rotation.matrix_to_axis_angle(R))


def case_slerp(n, rng):
    q0, q1, t = rng.normal(size=(n, 4)), rng.normal(size=(n, 4)), rng.uniform(size=n)
    out = np.empty((n, 4))
    return (lambda: kernels.quat_slerp(q0, q1, t, out=out)), (lambda: ref_rotation.quat_slerp(q0, q1, t))


def case_geodesic(n, rng):
    R0, R1 = rotations(n, rng), rotations(n, rng)
    out = np.empty(n)
    return (lambda: kernels.geodesic_angle(R0, R1, out=out)), (lambda: ref_rotation.geodesic_angle(R0, R1))


def reward_inputs(n, rng):
    q = lambda: rng.normal(size=(n, 4))  # noqa: E731
    return dict(
        object_pos=rng.normal(size=(n, 3)), object_quat_wxyz=q(), ref_object_pos=rng.normal(size=(n, 3)),
        ref_object_quat_wxyz=q(), fingertip_pos=rng.normal(size=(n, 4, 3)), ref_fingertip_pos=rng.normal(size=(n, 4, 3)),
        wrist_pos=rng.normal(size=(n, 3)), wrist_quat_wxyz=q(), ref_wrist_pos=rng.normal(size=(n, 3)),
        ref_wrist_quat_wxyz=q(), palm_pos=rng.normal(size=(n, 3)) * 0.2, object_center=rng.normal(size=(n, 3)) * 0.2,
        object_radius=rng.uniform(0.03, 0.1, size=n), contact=(rng.uniform(size=(n, 11)) > 0.5).astype(float),
        hand_contact_forces=rng.normal(size=(n, 3, 3)), arm_contact_forces=rng.normal(size=(n, 8, 3)),
        joint_vel=rng.normal(size=(n, 23)),
    )


def case_reward(n, rng):
    from dsr.reference import reward as ref_reward

    inputs = reward_inputs(n, rng)
    reward = kernels.TeacherReward()
    latch = np.zeros(n, np.uint8)
    total, terms = np.empty(n), np.empty((n, 6))
    params = kernels.RewardParams()
    return (
        (lambda: reward.compute(**inputs, latch=latch, out_total=total, out_terms=terms)),
        (lambda: ref_reward.teacher_reward(params, **inputs, latch=latch)),
    )


def arm_problem(n, rng):
    """Reachable IK problems: targets from FK of random joints, warm starts within 0.3 rad (as the IK test)."""
    from dsr.reference import arm as ref_arm

    arm = kernels.ArmKinematics.from_description()
    q_true = rng.uniform(arm.q_min + 0.05, arm.q_max - 0.05, size=(n, 7))
    pos, quat = arm.fk(q_true)
    q_init = np.clip(q_true + rng.uniform(-0.3, 0.3, size=(n, 7)), arm.q_min, arm.q_max)
    geom = ref_arm.ArmGeometry.from_description()
    return arm, geom, q_true, pos, quat, q_init


def case_arm_fk(n, rng):
    from dsr.reference import arm as ref_arm

    arm, geom, q, *_ = arm_problem(n, rng)
    out = (np.empty((n, 3)), np.empty((n, 4)))
    return (lambda: arm.fk(q, out=out)), (lambda: ref_arm.fk(geom, q))


def case_arm_jacobian(n, rng):
    from dsr.reference import arm as ref_arm

    arm, geom, q, *_ = arm_problem(n, rng)
    out = np.empty((n, 6, 7))
    return (lambda: arm.jacobian(q, out=out)), (lambda: ref_arm.jacobian(geom, q))


def case_arm_ik(n, rng):
    """A full solve (all iterations to convergence) per row."""
    from dsr import _core
    from dsr.reference import arm as ref_arm

    arm, geom, _, pos, quat, q_init = arm_problem(n, rng)
    settings = _core.ArmIkSettings()
    q, pe, re = np.empty((n, 7)), np.empty(n), np.empty(n)
    it, conv = np.empty(n, np.int32), np.empty(n, np.uint8)
    core_model = arm._model if hasattr(arm, "_model") else arm.model
    return (
        (lambda: core_model.ik(pos, quat, q_init, settings, q, pe, re, it, conv)),
        (lambda: ref_arm.ik(geom, pos, quat, q_init)),
    )


def case_residual_step(n, rng):
    from dsr.reference import residual as ref_residual

    integ = kernels.ResidualIntegrator(n)
    u = rng.normal(size=(n, 18))
    uf, delta = np.zeros((n, 18)), np.zeros((n, 18))
    return (lambda: integ.step(u)), (lambda: ref_residual.step(u, uf, delta, integ.params))


def case_residual_apply(n, rng):
    from dsr.reference import residual as ref_residual

    integ = kernels.ResidualIntegrator(n)
    integ.step(rng.normal(size=(n, 18)) * 10)
    pos, quat, tips = rng.normal(size=(n, 3)), rng.normal(size=(n, 4)), rng.normal(size=(n, 12))
    out = kernels.RefinedTarget(np.empty((n, 3)), np.empty((n, 4)), np.empty((n, 12)))
    delta = integ.delta.copy()
    return (
        (lambda: integ.apply(pos, quat, tips, out=out)),
        (lambda: ref_residual.apply(pos, quat, tips, delta, integ.params)),
    )


def case_quintic_positions(n, rng):
    """15 task-space coordinates (wrist 3 + fingertips 12), 6 substeps."""
    from dsr import _core
    from dsr.reference import quintic as ref_quintic

    p0, v0, p1 = (rng.normal(size=(n, 15)) for _ in range(3))
    pos, vel, v1 = np.empty((n, 6, 15)), np.empty((n, 6, 15)), np.empty((n, 15))
    return (
        (lambda: _core.quintic_positions(p0, v0, p1, 0.05, 6, pos, vel, v1)),
        (lambda: ref_quintic.positions(p0, v0, p1, 0.05, 6)),
    )


def case_quintic_rotations(n, rng):
    from dsr import _core
    from dsr.reference import quintic as ref_quintic

    q0, q1, w0 = rng.normal(size=(n, 4)), rng.normal(size=(n, 4)), rng.normal(size=(n, 3))
    quat, w, w1 = np.empty((n, 6, 4)), np.empty((n, 6, 3)), np.empty((n, 3))
    return (
        (lambda: _core.quintic_rotations(q0, w0, q1, 0.05, 6, quat, w, w1)),
        (lambda: ref_quintic.rotations(q0, w0, q1, 0.05, 6)),
    )


def hand_problem(n, rng):
    from dsr.reference.hand import HandReference

    hand, ref = kernels.HandKinematics.from_description(), HandReference()
    q = ref.sample_rule_joints(rng, n)
    return hand, ref, q


def case_hand_fk(n, rng):
    hand, ref, q = hand_problem(n, rng)
    out = np.empty((n, 4, 3))
    return (lambda: hand.fk(q, out=out)), (lambda: ref.fk(q))


def case_hand_ik(n, rng):
    hand, ref, q = hand_problem(n, rng)
    tips = ref.fk(q)
    out = (np.empty((n, 16)), np.empty((n, 4)))
    return (lambda: hand.ik(tips, out=out)), (lambda: ref.ik(tips))


CASES = [
    Case("rot6d_to_matrix", case_rot6d),
    Case("quat_to_matrix", case_quat_to_matrix),
    Case("matrix_to_quat", case_matrix_to_quat),
    Case("axis_angle_to_matrix", case_exp),
    Case("matrix_to_axis_angle", case_log),
    Case("quat_slerp", case_slerp),
    Case("geodesic_angle", case_geodesic),
    Case("teacher_reward", case_reward),
    Case("arm_fk", case_arm_fk),
    Case("arm_jacobian", case_arm_jacobian),
    Case("arm_ik", case_arm_ik),
    Case("residual_step", case_residual_step),
    Case("residual_apply", case_residual_apply),
    Case("quintic_positions", case_quintic_positions),
    Case("quintic_rotations", case_quintic_rotations),
    Case("hand_fk", case_hand_fk),
    Case("hand_ik", case_hand_ik),
]


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[1, 64, 4096])
    parser.add_argument("--min-time", type=float, default=0.2, help="seconds spent per measurement (default 0.2)")
    parser.add_argument("--only", nargs="*", default=None, help="run only these kernels")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    if any(n < 1 for n in args.sizes):
        parser.error("--sizes must be >= 1")
    cases = [c for c in CASES if not args.only or c.name in args.only]
    if not cases:
        parser.error(f"--only matched no kernel; known: {', '.join(c.name for c in CASES)}")
    print(f"{'kernel':<24}{'N':>6}{'C++ us/row':>14}{'NumPy us/row':>15}{'NumPy/C++':>11}")
    for case in cases:
        for n in args.sizes:
            rng = np.random.default_rng(args.seed)
            cpp, ref = case.setup(n, rng)
            t_cpp, t_ref = timeit(cpp, args.min_time), timeit(ref, args.min_time)
            print(f"{case.name:<24}{n:>6}{t_cpp / n * 1e6:>14.4f}{t_ref / n * 1e6:>15.4f}{t_ref / t_cpp:>10.1f}x")
        sys.stdout.flush()
    return 0


if __name__ == "__main__":
    sys.exit(main())
