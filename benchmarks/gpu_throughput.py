"""Throughput of the MuJoCo Warp backend: policy steps/s of the full pipeline and the raw physics
bound, against the CPU backend (mujoco.rollout) measured in the same run.

For each N (default 1024, 4096, 8192 worlds; ``--smoke``: N = 2 on Warp's CPU device, a few steps):
- ``env``: the device-resident environment (dsr.sim.device_env.DeviceDexEnv) on WarpBackend: task-space residual
  action (random actions), quintic, arm/hand IK, physics, observations and teacher reward, all in torch on the
  Warp device (``--dtype``, default float64; ``--no-early-exit``: the sync-free IK);
- ``bound``: WarpBackend.step alone with the same controls (policy steps/s the physics allows, 6 substeps each);
- ``host_env`` (``--host-env``): DexEnv on WarpBackend (the C++ kernels on the host, controls and state copied
  every step), the path before the device env;
- ``cpu_env``: DexEnv on RolloutBackend (all CPU threads) at the same N, the baseline; ratio = env / cpu_env.
Episodes are long (no resets while timed: resets go through the host and are measured by the training part).

Training (``--train-minutes``, default 4 on a GPU, off with ``--smoke`` unless given): ``dsr rl train --task bowl
--profile paper --backend warp --references data`` (the device env, 8192 worlds, the paper's networks) in a
subprocess for that many minutes, then the training success rate (episodes that ended in each PPO iteration)
against wall-clock time from its progress.csv, with env steps/s including resets and PPO updates. ``--train-profile``
takes another profile or YAML (e.g. one with ``sim.physics.object_deviation_limit: 0.10``, the cpu profile's
termination).

Usage: PYTHONPATH=python python benchmarks/gpu_throughput.py [--sizes 1024 4096 8192] [--steps 20]
       PYTHONPATH=python python benchmarks/gpu_throughput.py --smoke      # CPU, tiny, checks that it runs
Finishes well under 10 minutes on one GPU (the first run compiles Warp's kernels, ~1-2 min, then cached).
"""
from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from rollout_throughput import free_reference, grasp_reference  # noqa: E402

from dsr.sim.config import load_sim_config  # noqa: E402
from dsr.sim.env import DexEnv  # noqa: E402
from dsr.sim.scene import build_scene  # noqa: E402


def _sync(device) -> None:
    import torch

    if getattr(device, "type", "cpu") == "cuda":
        torch.cuda.synchronize(device)


def time_env(env, steps: int, warmup: int, rng) -> tuple[float, list]:
    """Policy steps/s of env (DexEnv: NumPy actions; DeviceDexEnv: actions staged on its device) and the
    controls of the timed steps."""
    n = env.num_envs
    acts = [rng.uniform(-0.3, 0.3, (n, env.num_actions)) for _ in range(warmup + steps)]
    device = getattr(env, "device", None)
    if device is not None:
        import torch

        acts = [torch.as_tensor(a, dtype=env.dtype, device=device) for a in acts]
    for a in acts[:warmup]:
        env.step(a)
    ctrls = []
    _sync(device)
    t0 = time.perf_counter()
    for a in acts[warmup:]:
        env.step(a)
        ctrls.append(env.ctrl.clone() if device is not None else env.ctrl.copy())
    _sync(device)
    return n * steps / (time.perf_counter() - t0), ctrls


def time_bound(backend, ctrls) -> float:
    import torch

    dev = backend.torch_device
    dctrls = [torch.as_tensor(c, device=dev, dtype=torch.float32) for c in ctrls]  # staged on the device
    backend.set_controls(dctrls[0])
    backend.step(dctrls[0].shape[1])
    _sync(dev)
    t0 = time.perf_counter()
    for c in dctrls:
        backend.set_controls(c)
        backend.step(c.shape[1])
    _sync(dev)
    return backend.num_envs * len(dctrls) / (time.perf_counter() - t0)


def _stepped(model, cfg):
    """A copy of the scene model with the physics timestep DexEnv uses (policy_dt / substeps)."""
    import copy

    m = copy.copy(model)
    m.opt.timestep = cfg.physics.policy_dt / cfg.physics.substeps
    return m


def train_bowl(args, device) -> dict:
    """``dsr rl train`` on Bowl with the warp backend for ``args.train_minutes``, stopped then; its progress.csv
    as {iteration, wall_s, env_steps, success_rate} rows (the subprocess's stdout/stderr tail on failure)."""
    import csv
    import signal
    import subprocess
    import tempfile

    torch_device = "cuda" if device.is_cuda else "cpu"
    run = args.train_dir or tempfile.mkdtemp(prefix="dsr_gpu_train_")
    entry = "import sys; from dsr.cli import main; sys.exit(main(sys.argv[1:]))"
    cmd = [sys.executable, "-c", entry, "rl", "train", "--task", "bowl", "--profile", args.train_profile,
           "--backend", "warp", "--device", torch_device, "--references", "data", "--iterations", "100000",
           "--no-progress", "--out", run]
    if args.smoke:
        cmd += ["--num-envs", "2"]
    print(f"# training: dsr {' '.join(cmd[3:])} for {args.train_minutes:g} min", flush=True)
    t0 = time.perf_counter()
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        out, _ = proc.communicate(timeout=args.train_minutes * 60.0)
    except subprocess.TimeoutExpired:
        proc.send_signal(signal.SIGINT)
        try:
            out, _ = proc.communicate(timeout=60)
        except subprocess.TimeoutExpired:
            proc.kill()
            out, _ = proc.communicate()
    wall = time.perf_counter() - t0
    progress = os.path.join(run, "progress.csv")
    if not os.path.isfile(progress):
        print(f"# training: no progress.csv after {wall:.0f} s (rc {proc.returncode}); its output ends:\n"
              f"{(out or '')[-2000:]}")
        return {"run": run, "wall_s": wall, "rows": [], "error": (out or "")[-2000:]}
    with open(progress) as fh:
        rows = [{"iteration": int(r["iteration"]), "wall_s": float(r["wall_s"]), "env_steps": int(r["env_steps"]),
                 "success_rate": float(r["success_rate"])} for r in csv.DictReader(fh)]
    print(f"# training: {len(rows)} iterations in {wall:.0f} s (process wall, setup and Warp compile included)")
    print(f"{'iter':>6} {'wall_s':>8} {'env_steps':>11} {'steps/s':>9} {'train SR':>9}")
    marks = sorted({0, len(rows) - 1, *range(0, len(rows), max(1, len(rows) // 10))}) if rows else []
    for i in marks:
        r = rows[i]
        rate = r["env_steps"] / r["wall_s"] if r["wall_s"] > 0 else float("nan")
        print(f"{r['iteration']:6d} {r['wall_s']:8.1f} {r['env_steps']:11d} {rate:9.0f} {r['success_rate']:9.3f}")
    return {"run": run, "wall_s": wall, "rows": rows, "command": cmd}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[1024, 4096, 8192])
    ap.add_argument("--steps", type=int, default=20, help="timed policy steps per measurement")
    ap.add_argument("--warmup", type=int, default=3)
    ap.add_argument("--device", default=None, help="Warp device (default: Warp's default, the GPU if any)")
    ap.add_argument("--smoke", action="store_true", help="N = 2 on Warp's CPU device, 3 steps")
    ap.add_argument("--dtype", choices=("float64", "float32"), default="float64",
                    help="dtype of the device env's per-step computation")
    ap.add_argument("--no-early-exit", action="store_true", help="sync-free arm IK (fixed iteration count)")
    ap.add_argument("--host-env", action="store_true", help="also time DexEnv on Warp (C++ kernels on the host)")
    ap.add_argument("--train-minutes", type=float, default=None,
                    help="minutes of Bowl training with --train-profile (default 4; 0 = skip; --smoke: 0)")
    ap.add_argument("--train-profile", default="paper")
    ap.add_argument("--train-dir", default=None, help="run folder of the training part (default: a temporary one)")
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)
    if args.smoke:
        args.sizes, args.steps, args.warmup, args.device = [2], 3, 1, "cpu"
    if args.train_minutes is None:
        args.train_minutes = 0.0 if args.smoke else 4.0
    if args.train_minutes < 0:
        ap.error(f"--train-minutes: expected >= 0, got {args.train_minutes}")
    import torch

    from dsr.sim.device_env import DeviceDexEnv
    from dsr.sim.warp_backend import WarpBackend, init_warp, warp_available

    if not warp_available():
        print("mujoco_warp is not installed: pip install '.[warp]'")
        return 1
    wp = init_warp()
    device = wp.get_device(args.device)
    model, index = build_scene("bottle")
    refs = [grasp_reference(s) for s in range(4)] + [free_reference()]
    nthread = os.cpu_count() or 1
    print(f"# device {device} ({device.name}), cpus {nthread}, load average {os.getloadavg()}")
    print(f"# env = DeviceDexEnv ({args.dtype}, IK early exit {not args.no_early_exit}) on WarpBackend")
    print(f"{'N':>6} {'env/s':>10} {'bound/s':>10} {'env/bound':>9} {'host_env/s':>10} {'cpu_env/s':>10} "
          f"{'env/cpu':>8} {'phys/s':>11}")
    rows = []
    for n in args.sizes:
        rr = [refs[i % len(refs)] for i in range(n)]
        cfg = load_sim_config(task="bottle", num_envs=n, seed=0, randomization={"enabled": False},
                              physics={"nthread": nthread}, max_episode_steps=10_000)
        t0 = time.perf_counter()
        warp = lambda: WarpBackend(_stepped(model, cfg), n, device=str(device))  # noqa: E731
        env = DeviceDexEnv(cfg, rr, model=model, index=index, backend=warp(),
                           dtype=getattr(torch, args.dtype), ik_early_exit=not args.no_early_exit)
        env_rate, ctrls = time_env(env, args.steps, args.warmup, np.random.default_rng(0))
        bound = time_bound(env.backend, ctrls)
        env.close()
        setup = time.perf_counter() - t0
        host_rate = float("nan")
        if args.host_env:
            host = DexEnv(cfg, rr, model=model, index=index, backend=warp())
            host_rate, _ = time_env(host, args.steps, args.warmup, np.random.default_rng(0))
            host.close()
        cpu = DexEnv(cfg, rr, model=model, index=index)
        cpu_rate, _ = time_env(cpu, args.steps, args.warmup, np.random.default_rng(0))
        cpu.close()
        r = {"num_envs": n, "env_steps_per_s": env_rate, "bound_steps_per_s": bound, "host_env_steps_per_s": host_rate,
             "cpu_env_steps_per_s": cpu_rate,
             "env_over_bound": env_rate / bound, "env_over_cpu": env_rate / cpu_rate, "warp_seconds": setup}
        rows.append(r)
        print(f"{n:6d} {env_rate:10.0f} {bound:10.0f} {r['env_over_bound']:9.3f} {host_rate:10.0f} {cpu_rate:10.0f} "
              f"{r['env_over_cpu']:8.3f} {bound * 6:11.0f}", flush=True)
    training = train_bowl(args, device) if args.train_minutes > 0 else None
    if training is None:
        print("# training: skipped (--train-minutes 0)")
    print(f"# load average after: {os.getloadavg()}")
    if args.json:
        from dsr.io_utils import atomic_write_json

        atomic_write_json(args.json, {"rows": rows, "training": training, "args": vars(args), "device": str(device)})
    return 0


if __name__ == "__main__":
    sys.exit(main())
