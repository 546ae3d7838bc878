"""Launches per policy step of the device-resident environment (dsr.sim.device_env.DeviceDexEnv), the figure
that bounds it on a GPU where each torch call and each Warp kernel is a kernel launch (docs/warp_backend.md,
"What will bound it on a GPU" and "The Warp kernel set").

``launches per policy step: N`` = torch calls (counted with a torch function mode) + Warp launches (``wp.launch``
wrapped during the measurement), on the CPU backend (the counts do not depend on N or on the device), for the
torch kernel set (the arm IK's early exit on and off) and for the Warp kernel set (``kernels="warp"``, float64
and float32). The torch calls that ``wp.from_torch`` makes to read a tensor's metadata (pointer, shape,
strides; no kernel) are not counted; their number is printed beside. The CPU wall time per step of each is
printed beside DexEnv's (the C++ kernels), measured in the same run, with the ratio to it.

Usage: PYTHONPATH=python python benchmarks/device_step_ops.py [--num-envs 64] [--steps 3] [--no-warp]
"""
from __future__ import annotations

import argparse
import contextlib
import time

import numpy as np
import torch
from torch.overrides import TorchFunctionMode

try:
    from dsr.references import DataSampler
except ImportError:  # the samplers' module before the package exported them
    from dsr.references.samplers import DataSampler
from dsr.rl.config import load_rl_config, make_sim_config
from dsr.sim.device_env import DeviceDexEnv
from dsr.sim.env import DexEnv


class CallCounter(TorchFunctionMode):
    """Counts torch calls (``calls``); those made while ``paused`` go to ``interop`` instead."""

    def __init__(self):
        super().__init__()
        self.calls = 0
        self.interop = 0
        self.paused = False

    def __torch_function__(self, func, types, args=(), kwargs=None):
        if self.paused:
            self.interop += 1
        else:
            self.calls += 1
        return func(*args, **(kwargs or {}))


@contextlib.contextmanager
def count_launches(counter: CallCounter):
    """Counts wp.launch calls (yields a one-item list) and pauses ``counter`` inside wp.from_torch."""
    import warp as wp

    launches = [0]
    launch, from_torch = wp.launch, wp.from_torch

    def counted_launch(*args, **kwargs):
        launches[0] += 1
        return launch(*args, **kwargs)

    def paused_from_torch(*args, **kwargs):
        counter.paused = True
        try:
            return from_torch(*args, **kwargs)
        finally:
            counter.paused = False

    wp.launch, wp.from_torch = counted_launch, paused_from_torch
    try:
        yield launches
    finally:
        wp.launch, wp.from_torch = launch, from_torch


def measure(env, u, steps: int, warp: bool) -> tuple[float, float, float, float]:
    """(torch calls, warp launches, interop reads) per step and the CPU ms per step (after a warm-up step)."""
    env.step(u)
    counter = CallCounter()
    with contextlib.ExitStack() as stack:
        launches = stack.enter_context(count_launches(counter)) if warp else [0]
        stack.enter_context(counter)
        for _ in range(steps):
            env.step(u)
    t0 = time.perf_counter()
    for _ in range(steps):
        env.step(u)
    ms = (time.perf_counter() - t0) / steps * 1e3
    return counter.calls / steps, launches[0] / steps, counter.interop / steps, ms


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--num-envs", type=int, default=64)
    ap.add_argument("--steps", type=int, default=3)
    ap.add_argument("--no-warp", action="store_true", help="the torch kernel set only")
    args = ap.parse_args(argv)
    n = args.num_envs
    cfg = load_rl_config("tiny", task="bowl", num_envs=n, references={"source": "data"},
                         sim={"randomization": {"enabled": False}})
    sim = make_sim_config(cfg)
    sampler = DataSampler("bowl", sim.physics.policy_dt)
    refs = sampler(np.arange(n), np.random.default_rng(0))
    runs = [("torch", torch.float64, True), ("torch", torch.float64, False)]
    if not args.no_warp:
        from dsr.warp_kernels import warp_available

        if warp_available():
            runs += [("warp", torch.float64, True), ("warp", torch.float32, True)]
        else:
            print("warp-lang is not installed: the Warp kernel set is skipped")
    rows = []
    for kernels, dtype, early_exit in runs:
        env = DeviceDexEnv(sim, refs, reference_sampler=sampler, ik_early_exit=early_exit, kernels=kernels,
                           dtype=dtype)
        u = torch.zeros(n, env.num_actions, dtype=dtype)
        calls, launches, interop, ms = measure(env, u, args.steps, kernels == "warp")
        name = f"DeviceDexEnv kernels={kernels} {str(dtype).replace('torch.', '')}" + (
            f" ik_early_exit={early_exit}" if kernels == "torch" else "")
        rows.append((name, calls + launches, ms))
        extra = f" ({interop:.0f} metadata reads in wp.from_torch not counted)" if kernels == "warp" else ""
        print(f"{name}: launches per policy step: {calls + launches:.0f} = {calls:.0f} torch calls + "
              f"{launches:.0f} Warp launches{extra}; {ms:.1f} ms per step at N = {n} on the CPU")
        env.close()
    host = DexEnv(sim, refs, reference_sampler=sampler)
    host.step(np.zeros((n, host.num_actions)))
    t0 = time.perf_counter()
    for _ in range(args.steps):
        host.step(np.zeros((n, host.num_actions)))
    host_ms = (time.perf_counter() - t0) / args.steps * 1e3
    host.close()
    print(f"DexEnv (C++ kernels, the baseline): {host_ms:.1f} ms per step at N = {n}")
    for name, _, ms in rows:
        print(f"  ratio {name} / DexEnv on the CPU: {ms / host_ms:.1f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
