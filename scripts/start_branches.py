"""How often a start IK solved from q_home leaves the branch of the start configuration (docs/sim_model.md,
"Start configuration"): for each bank, the share of references whose frame-0 solve from q_home ends more than
0.5 rad (any joint) from q_start, and the largest distance from q_start of the solve warm-started there.

    python scripts/start_branches.py --task bottle bank_bottle.npz --task book bank_book.npz ...

``--widest N``: the canonical start pose's IK solution, among N random restarts, with the widest margin to the
joint limits (a candidate for a task's ``arm_start_near``, configs/tasks/):

    python scripts/start_branches.py --widest 4000
"""
from __future__ import annotations

import argparse

import numpy as np


def main(argv=None) -> None:
    from dsr import kernels
    from dsr.kernels.arm import ArmKinematics
    from dsr.references.samplers import make_reference_sampler
    from dsr.rl.config import load_rl_config
    from dsr.rl.train import make_sim_config
    from dsr.robot.description import load_description
    from dsr.sim.start import start_configuration, start_ik

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--task", nargs=2, action="append", metavar=("TASK", "BANK"), default=[])
    ap.add_argument("--tolerance", type=float, default=0.5, help="rad from q_start counted as another branch")
    ap.add_argument("--widest", type=int, default=0, metavar="N",
                    help="print the start pose's solution of N random restarts farthest inside the joint limits")
    ap.add_argument("--seed", type=int, default=0, help="seed of --widest's restarts")
    args = ap.parse_args(argv)
    if not args.task and args.widest <= 0:
        ap.error("expected --task TASK BANK (one or more) or --widest N")
    desc = load_description()
    arm = ArmKinematics.wrist(desc)
    q_home = np.asarray(desc.arm.q_home, dtype=np.float64)
    q_start = start_configuration(arm, q_home)
    margin = lambda q: np.minimum(q - arm.q_min, arm.q_max - q).min(axis=-1)  # [rad] to the nearest limit
    print(f"q_start {np.round(q_start, 3).tolist()} ({np.abs(q_start - q_home).max():.2f} rad from q_home; "
          f"{margin(q_start):.3f} rad from the nearest limit)")
    if args.widest > 0:
        pos, quat = arm.fk(q_start[None])
        q_init = np.random.default_rng(args.seed).uniform(arm.q_min, arm.q_max, size=(args.widest, 7))
        res = arm.ik(np.repeat(pos, args.widest, 0), np.repeat(quat, args.widest, 0), q_init)
        q = res.q[res.converged]
        if len(q) == 0:
            raise SystemExit(f"--widest: none of {args.widest} restarts converged")
        best = q[np.argmax(margin(q))]
        print(f"widest of {len(q)} converged restarts: {np.round(best, 2).tolist()} "
              f"({margin(best):.3f} rad from the nearest limit)")
    for task, bank in args.task:
        cfg = load_rl_config("cpu", task=task, action="kinematic_retargeting",
                             references={"source": "bank", "bank": bank})
        x = make_reference_sampler(cfg, None, make_sim_config(cfg).physics.policy_dt).features[:, 0]  # (M, 93)
        quat = kernels.matrix_to_quat(np.ascontiguousarray(kernels.rot6d_to_matrix(np.ascontiguousarray(x[:, 3:9]))))
        q_from_home = arm.ik(np.ascontiguousarray(x[:, 0:3]), quat, np.repeat(q_home[None], len(x), axis=0)).q
        q_now = start_ik(arm, q_start, q_home, x[:, 0:3], quat)
        off = np.abs(q_from_home - q_start).max(axis=1) > args.tolerance
        print(f"{task}: {len(x)} references; solved from q_home, {off.mean():.1%} on another branch; "
              f"warm-started at q_start, at most {np.abs(q_now - q_start).max():.3f} rad from it")


if __name__ == "__main__":
    main()
