"""Torch calls per policy step of the device-resident environment (dsr.sim.device_env.DeviceDexEnv), the figure
that bounds it on a GPU where each call is a kernel launch (docs/warp_backend.md, "What will bound it on a GPU").

Counted with a torch function mode on the CPU backend (the count does not depend on N or on the device), with
the arm IK's early exit on and off; the CPU wall time per step of DeviceDexEnv and DexEnv is printed beside it
(both measured in this run).

Usage: PYTHONPATH=python python benchmarks/device_step_ops.py [--num-envs 64] [--steps 3]
"""
from __future__ import annotations

import argparse
import time

import numpy as np
import torch
from torch.overrides import TorchFunctionMode

from dsr.rl.config import load_rl_config, make_sim_config
from dsr.rl.references import DataSampler
from dsr.sim.device_env import DeviceDexEnv
from dsr.sim.env import DexEnv


class CallCounter(TorchFunctionMode):
    def __init__(self):
        super().__init__()
        self.calls = 0

    def __torch_function__(self, func, types, args=(), kwargs=None):
        self.calls += 1
        return func(*args, **(kwargs or {}))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--num-envs", type=int, default=64)
    ap.add_argument("--steps", type=int, default=3)
    args = ap.parse_args(argv)
    n = args.num_envs
    cfg = load_rl_config("tiny", task="bowl", num_envs=n, references={"source": "data"},
                         sim={"randomization": {"enabled": False}})
    sim = make_sim_config(cfg)
    sampler = DataSampler("bowl", sim.physics.policy_dt)
    refs = sampler(np.arange(n), np.random.default_rng(0))
    device_ms = {}
    for early_exit in (True, False):
        env = DeviceDexEnv(sim, refs, reference_sampler=sampler, ik_early_exit=early_exit)
        u = torch.zeros(n, env.num_actions, dtype=torch.float64)
        env.step(u)
        counter = CallCounter()
        with counter:
            for _ in range(args.steps):
                env.step(u)
        t0 = time.perf_counter()
        for _ in range(args.steps):
            env.step(u)
        ms = device_ms[early_exit] = (time.perf_counter() - t0) / args.steps * 1e3
        print(f"DeviceDexEnv ik_early_exit={early_exit}: {counter.calls / args.steps:.0f} torch calls per policy "
              f"step; {ms:.1f} ms per step at N = {n} on the CPU")
        env.close()
    host = DexEnv(sim, refs, reference_sampler=sampler)
    t0 = time.perf_counter()
    for _ in range(args.steps):
        host.step(np.zeros((n, host.num_actions)))
    host_ms = (time.perf_counter() - t0) / args.steps * 1e3
    print(f"DexEnv (C++ kernels): {host_ms:.1f} ms per step at N = {n}; ratio DeviceDexEnv / DexEnv on the CPU: "
          f"{device_ms[True] / host_ms:.1f} (early exit), {device_ms[False] / host_ms:.1f} (sync-free)")
    host.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
