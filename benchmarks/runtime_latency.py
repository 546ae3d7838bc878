"""Deployment runtime latency on CPU (single-threaded), in one run:

- the 20 Hz policy step of a student-shaped module (dsr.deploy.export.StudentShapedModule: GRU(H_full),
  GRU(H_hand), MLP actor; 2123 -> 18): the two GRU modules alone, the actor alone, the whole torch forward, the
  same through onnxruntime (if installed), and the whole PolicyRuntime.step (observation, history, policy,
  action representation) with the torch and the zero policy;
- the 1 kHz streaming tick: the arm DLS IK + hand IK of one quintic sample (TaskSpaceStreamer.tick), the
  SafetyLayer.step, and both together;
- the baseline, measured in the same run: a bare numpy matmul of the actor's first layer's size
  ((1, 305) @ (305, 512)), every latency is also printed as a ratio to it.

    python benchmarks/runtime_latency.py [--reps 2000] [--json out.json]

Goals: policy step p99 < 5 ms, streaming tick p99 < 100 us. Shared, loaded machines give noisy
absolute numbers: read p50 and the ratios, and rerun on a quiet machine for the goals.
"""
from __future__ import annotations

import argparse
import logging
import os
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402
import torch  # noqa: E402

from dsr.data.demos import make_demo  # noqa: E402
from dsr.data.features import to_features  # noqa: E402
from dsr.deploy.export import StudentShapedModule  # noqa: E402
from dsr.deploy.move_to_start import clamp_start  # noqa: E402
from dsr.deploy.policy import STUDENT_DIM, TorchPolicy, ZeroResidualPolicy  # noqa: E402
from dsr.deploy.runtime import FixedReference, PolicyRuntime  # noqa: E402
from dsr.deploy.safety import SafetyLayer  # noqa: E402
from dsr.deploy.streaming import TaskSpaceStreamer  # noqa: E402


def latencies(fn, reps: int, warmup: int = 50, before=None) -> np.ndarray:
    """Seconds of each of ``reps`` calls (after ``warmup``); ``before()``, if given, runs untimed before each."""
    for _ in range(warmup):
        if before is not None:
            before()
        fn()
    out = np.empty(reps)
    for i in range(reps):
        if before is not None:
            before()
        t0 = time.perf_counter()
        fn()
        out[i] = time.perf_counter() - t0
    return out


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--reps", type=int, default=2000)
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)
    torch.set_num_threads(1)
    logging.getLogger("dsr.deploy").setLevel(logging.ERROR)
    torch.manual_seed(0)
    rng = np.random.default_rng(0)
    module = StudentShapedModule().eval()
    x = torch.as_tensor(rng.normal(size=(1, STUDENT_DIM)).astype(np.float32))
    H = x[:, 113:].reshape(1, 30, 67)
    feat = module.encode(x).detach()
    W = rng.normal(size=(feat.shape[1], 512)).astype(np.float32)
    f_np = feat.numpy()
    results = {}

    def record(name, fn, reps=args.reps, before=None):
        t = latencies(fn, reps, before=before)
        results[name] = {"p50_us": float(np.median(t) * 1e6), "p99_us": float(np.percentile(t, 99) * 1e6)}

    record("baseline: numpy matmul (1,305)@(305,512)", lambda: f_np @ W)
    with torch.inference_mode():
        record("GRU modules (H_full 30x67 + H_hand 30x44)", lambda: (module.gru_full(H), module.gru_hand(H[:, :, 23:])))
        record("actor MLP (305 -> 512 -> 256 -> 128 -> 18)", lambda: module.actor(feat))
        record("torch forward (GRUs + actor)", lambda: module(x))
    try:
        import tempfile

        from dsr.deploy.export import export_onnx
        from dsr.deploy.policy import OnnxPolicy

        with tempfile.TemporaryDirectory() as d:
            pol = OnnxPolicy(export_onnx(module, os.path.join(d, "s.onnx")))
            xn = x.numpy()
            record("onnxruntime forward", lambda: pol.session.run(None, {pol.input_name: xn}))
    except ImportError:
        pass

    ref = to_features(make_demo("bowl", 0.0, seed=0))
    pose = np.r_[0.55, 0.0, 0.03, 1.0, 0.0, 0.0, 0.0]
    for label, policy in (("torch student", TorchPolicy(module)), ("zero policy", ZeroResidualPolicy())):
        rt = PolicyRuntime(policy, FixedReference(ref))
        q = rt.start(pose)["q"]
        qs = q + rng.normal(0, 0.01, (64, 23))
        k = [0]

        def step():
            qq = qs[k[0] % 64]
            k[0] += 1
            if rt.done:
                rt.t = 0
            rt.step(qq[:7], qq[7:], q, pose)

        record(f"PolicyRuntime.step ({label})", step, reps=min(args.reps, 1000))

    rt = PolicyRuntime(ZeroResidualPolicy(), FixedReference(ref))
    start = rt.start(pose)
    safety = SafetyLayer()
    q = clamp_start(start["q"], safety.limits)
    safety.reset(q)
    streamer = TaskSpaceStreamer(rt.arm, rt.hand)
    streamer.reset(q[:7], start["wrist_pos"], start["wrist_quat"], start["tips_wrist"])

    def refill():
        # the 20 Hz policy step that hands the streamer its next 50 samples: on the policy's thread in a
        # deployment, timed above as PolicyRuntime.step, so it is kept out of the 1 kHz tick's timing
        if streamer.remaining == 0:
            if rt.done:
                rt.t = 0
            c = safety.q[0]
            streamer.push(*rt.step(c[:7], c[7:], c, pose))

    def next_sample():
        refill()
        return streamer.tick()

    record("streaming: IK tick (arm DLS + hand)", streamer.tick, reps=args.reps * 5, before=refill)
    cmds = [next_sample().copy() for _ in range(500)]
    j = [0]

    def safe():
        safety.step(cmds[j[0] % 500])
        j[0] += 1

    record("streaming: SafetyLayer.step", safe, reps=args.reps * 5)
    record("streaming: full tick (IK + safety)", lambda: safety.step(streamer.tick()), reps=args.reps * 5,
           before=refill)

    base = results["baseline: numpy matmul (1,305)@(305,512)"]["p50_us"]
    print(f"{'item':48s} {'p50 [us]':>10s} {'p99 [us]':>10s} {'p50 / baseline':>15s}")
    for name, r in results.items():
        print(f"{name:48s} {r['p50_us']:10.1f} {r['p99_us']:10.1f} {r['p50_us'] / base:15.1f}")
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(f"(1 thread; load average {load:.2f} on {os.cpu_count()} cores)")
    if args.json:
        from dsr.io_utils import atomic_write_json

        atomic_write_json(args.json, {"results": results, "load_average": load})
    return results


if __name__ == "__main__":
    main()
