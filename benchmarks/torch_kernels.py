"""Torch kernels (dsr.torch_kernels) against the C++ kernels (dsr.kernels), both on the CPU in float64, in the
same run: time per call at N = 1024 (default), their ratio (torch / C++), and the largest absolute difference of
the outputs (the parity figure).

    python benchmarks/torch_kernels.py [--n 1024] [--min-time 0.3] [--threads 1] [--only arm_ik hand_ik]

The C++ kernels are single-threaded; torch runs with ``--threads`` intra-op threads (default 1, the fair
comparison). The torch kernels exist to keep the step on a GPU; on a CPU they are expected to be slower, and
this script says by how much. Shared, noisy machines: read the ratios, not the absolute times.
"""
from __future__ import annotations

import argparse
import os
import time
from typing import Callable

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402
import torch  # noqa: E402

from dsr import kernels  # noqa: E402
from dsr import torch_kernels as tk  # noqa: E402
from dsr.reference.hand import HandReference  # noqa: E402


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


def _flat(x) -> list[np.ndarray]:
    if isinstance(x, torch.Tensor):
        return [x.detach().cpu().numpy().astype(np.float64)]
    if isinstance(x, np.ndarray):
        return [x.astype(np.float64)]
    if hasattr(x, "__dataclass_fields__"):
        x = [getattr(x, f) for f in x.__dataclass_fields__]
    return [a for item in x for a in _flat(item)]


def max_abs_diff(a, b) -> float:
    return max(float(np.max(np.abs(x - y), initial=0.0)) for x, y in zip(_flat(a), _flat(b)))


def cases(n: int, rng: np.random.Generator) -> dict[str, tuple[Callable, Callable]]:
    """name -> (C++ call, torch call), each returning its outputs; both see the same inputs."""
    t = torch.as_tensor
    R = kernels.quat_to_matrix(rng.normal(size=(n, 4)))
    R1 = kernels.quat_to_matrix(rng.normal(size=(n, 4)))
    q0, q1, rv, x6 = rng.normal(size=(n, 4)), rng.normal(size=(n, 4)), rng.normal(size=(n, 3)), rng.normal(size=(n, 6))
    s = rng.uniform(size=n)
    out = {
        "quat_to_matrix": (lambda: kernels.quat_to_matrix(q0), lambda: tk.quat_to_matrix(t(q0))),
        "matrix_to_quat": (lambda: kernels.matrix_to_quat(R), lambda: tk.matrix_to_quat(t(R))),
        "axis_angle_to_matrix": (lambda: kernels.axis_angle_to_matrix(rv), lambda: tk.axis_angle_to_matrix(t(rv))),
        "matrix_to_axis_angle": (lambda: kernels.matrix_to_axis_angle(R), lambda: tk.matrix_to_axis_angle(t(R))),
        "rot6d_to_matrix": (lambda: kernels.rot6d_to_matrix(x6), lambda: tk.rot6d_to_matrix(t(x6))),
        "quat_slerp": (lambda: kernels.quat_slerp(q0, q1, s), lambda: tk.quat_slerp(t(q0), t(q1), t(s))),
        "geodesic_angle": (lambda: kernels.geodesic_angle(R, R1), lambda: tk.geodesic_angle(t(R), t(R1))),
    }

    # Residual: one step from the same (nonzero) state; the state is restored before every call.
    params = kernels.ResidualParams()
    u = rng.normal(size=(n, 18)) * 2.0
    u[rng.uniform(size=u.shape) < 0.01] = np.nan
    f0, d0 = rng.normal(size=(n, 18)) * 0.5, rng.uniform(-0.03, 0.03, size=(n, 18))
    cpp_res, tor_res = kernels.ResidualIntegrator(n, params), tk.TorchResidualIntegrator(n, params)

    def residual_cpp():
        cpp_res.u_filtered[...], cpp_res.delta[...] = f0, d0
        return cpp_res.step(u)

    def residual_torch():
        tor_res.u_filtered.copy_(t(f0))
        tor_res.delta.copy_(t(d0))
        return tor_res.step(t(u))

    out["residual_step"] = (residual_cpp, residual_torch)
    pos, quat, tips12 = rng.normal(size=(n, 3)), rng.normal(size=(n, 4)), rng.normal(size=(n, 12)) * 0.1
    out["residual_apply"] = (lambda: cpp_res.apply(pos, quat, tips12, d0),
                             lambda: tor_res.apply(t(pos), t(quat), t(tips12), t(d0)))

    # Quintic: one interpolator step (15 position coordinates, the wrist rotation, 6 substeps) from a fixed state.
    p_start, v_start, w_start = rng.normal(size=(n, 15)), rng.normal(size=(n, 15)), rng.normal(size=(n, 3))
    p_target = p_start + 0.05 * rng.normal(size=(n, 15))
    cpp_q, tor_q = kernels.QuinticInterpolator(n), tk.TorchQuinticInterpolator(n)

    def quintic_cpp():
        cpp_q.positions[...], cpp_q.quat_wxyz[...] = p_start, q0 / np.linalg.norm(q0, axis=1, keepdims=True)
        cpp_q.v0[...], cpp_q.w0[...] = v_start, w_start
        return cpp_q.step(p_target, q1)

    def quintic_torch():
        tor_q.positions.copy_(t(p_start))
        tor_q.quat_wxyz.copy_(t(q0 / np.linalg.norm(q0, axis=1, keepdims=True)))
        tor_q.v0.copy_(t(v_start))
        tor_q.w0.copy_(t(w_start))
        s_ = tor_q.step(t(p_target), t(q1))
        return tuple(s_.positions) + tuple(s_.rotations)

    out["quintic_step"] = (quintic_cpp, quintic_torch)

    # Arm: the wrist frame of the shipped description; IK on reachable targets from perturbed warm starts.
    arm = kernels.ArmKinematics.wrist()
    tarm = tk.TorchArmKinematics.from_kinematics(arm)
    q_arm = rng.uniform(arm.q_min, arm.q_max, size=(n, 7))
    p_t, q_t = arm.fk(q_arm)
    q_init = np.clip(q_arm + rng.uniform(-0.3, 0.3, size=(n, 7)), arm.q_min, arm.q_max)
    out["arm_fk"] = (lambda: arm.fk(q_arm), lambda: tarm.fk(t(q_arm)))
    out["arm_jacobian"] = (lambda: arm.jacobian(q_arm), lambda: tarm.jacobian(t(q_arm)))
    out["arm_ik"] = (lambda: arm.ik(p_t, q_t, q_init), lambda: tarm.ik(t(p_t), t(q_t), t(q_init)))
    out["arm_ik_no_early_exit"] = (lambda: arm.ik(p_t, q_t, q_init),
                                   lambda: tarm.ik(t(p_t), t(q_t), t(q_init), early_exit=False))

    # Hand: FK of uniform joints, IK of reachable-ish targets.
    hand, thand = kernels.HandKinematics.from_description(), tk.TorchHandKinematics()
    q_hand = rng.uniform(hand.q_min, hand.q_max, size=(n, 16))
    tips = hand.fk(HandReference().sample_rule_joints(rng, n)) + rng.normal(scale=0.005, size=(n, 4, 3))
    out["hand_fk"] = (lambda: hand.fk(q_hand), lambda: thand.fk(t(q_hand)))
    out["hand_ik"] = (lambda: hand.ik(tips), lambda: thand.ik(t(tips)))

    # Reward, with a latch that starts half set.
    obj, wrist = rng.normal(size=(n, 3)), rng.normal(size=(n, 3))
    tips_now = rng.normal(size=(n, 4, 3))
    rw = dict(object_pos=obj, object_quat_wxyz=q0, ref_object_pos=obj + 0.02 * rng.normal(size=(n, 3)),
              ref_object_quat_wxyz=q0 + 0.1 * rng.normal(size=(n, 4)), fingertip_pos=tips_now,
              ref_fingertip_pos=tips_now + 0.01 * rng.normal(size=(n, 4, 3)), wrist_pos=wrist, wrist_quat_wxyz=q1,
              ref_wrist_pos=wrist + 0.01 * rng.normal(size=(n, 3)), ref_wrist_quat_wxyz=q1 + 0.1 * rng.normal(size=(n, 4)),
              palm_pos=obj + 0.1 * rng.normal(size=(n, 3)), object_center=obj, object_radius=np.full(n, 0.05),
              contact=(rng.uniform(size=(n, 11)) < 0.3) * 1.0, hand_contact_forces=rng.normal(size=(n, 10, 3)),
              arm_contact_forces=rng.normal(size=(n, 8, 3)), joint_vel=rng.normal(size=(n, 23)))
    rw_t = {k: t(v) for k, v in rw.items()}
    latch0 = (rng.uniform(size=n) < 0.5).astype(np.uint8)
    cpp_rw, tor_rw = kernels.TeacherReward(), tk.TorchTeacherReward()
    out["teacher_reward"] = (lambda: cpp_rw.compute(**rw, latch=latch0.copy())[:2],
                             lambda: tor_rw.compute(**rw_t, latch=t(latch0.astype(bool)))[:2])
    return out


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=1024, help="batch size N (environments)")
    ap.add_argument("--min-time", type=float, default=0.3, help="seconds of timing per implementation and kernel")
    ap.add_argument("--threads", type=int, default=1, help="torch intra-op threads")
    ap.add_argument("--only", nargs="*", help="kernel names to run")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)
    rng = np.random.default_rng(args.seed)
    print(f"N = {args.n}, float64, CPU, torch {torch.__version__} with {torch.get_num_threads()} thread(s); "
          f"C++ kernels single-threaded")
    print(f"{'kernel':<24}{'C++ us':>12}{'torch us':>12}{'torch/C++':>11}{'max |diff|':>13}")
    for name, (cpp, tor) in cases(args.n, rng).items():
        if args.only and name not in args.only:
            continue
        diff = max_abs_diff(cpp(), tor())
        t_cpp, t_tor = timeit(cpp, args.min_time), timeit(tor, args.min_time)
        print(f"{name:<24}{1e6 * t_cpp:>12.1f}{1e6 * t_tor:>12.1f}{t_tor / t_cpp:>11.2f}{diff:>13.2e}")


if __name__ == "__main__":
    main()
