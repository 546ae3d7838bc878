"""The device check: the device env's policy steps/s against the raw physics bound, and the training success rate
against wall-clock time, written as one JSON report (scripts/device_check.sh runs it on a GPU node, or rehearses
it on the CPU with ``--mode dry-run``; docs/warp_backend.md, "The device check").

Parts, in this order (each records its own error and the next one still runs):
1. ``probe``: the versions, the Warp devices, whether Warp's CPU device is there (warp-clang.so), and an NVRTC
   compile of a small kernel to PTX for ``--nvrtc-arch`` (default: the GPU's own arch, else 90): warp.so's CUDA
   compiler, which needs neither a GPU nor warp-clang.so;
2. ``throughput``: for each variant (``--variants KERNELS:DTYPE``, first one only here) and N (``--sizes``): the
   full pipeline, DeviceDexEnv (task-space residual action, random actions, references from the bowl's scripted
   demonstrations, randomization off, long episodes) with that kernel set and dtype on WarpBackend, and the
   bound: WarpBackend.step alone replaying the env's controls with the same substeps (benchmarks/gpu_throughput.py's
   time_env / time_bound);
3. ``training``: ``dsr rl train --task bowl --profile PROFILE --backend warp --device-env on --references data
   --max-wall-s S`` in a subprocess (the training env: DeviceDexEnv with the torch kernel set), then progress.csv's
   wall_s / env_steps / success_rate rows;
4. the other variants' throughput rows, while the deadline allows.
``--deadline-s`` bounds the whole run: a row is skipped (listed under ``skipped``) once it is spent, and the
training's budget is cut to what is left. The report is rewritten after every part, so a run stopped from outside
still leaves the parts it finished.

Usage: PYTHONPATH=python python benchmarks/device_check.py --json OUT.json [--mode device] [--sizes 1024 4096 8192]
       PYTHONPATH=python python benchmarks/device_check.py --json OUT.json --mode dry-run --device cpu --sizes 8 16 \\
           --train-seconds 20 --train-num-envs 8
"""
from __future__ import annotations

import argparse
import csv
import json
import math
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

SCHEMA = "dsr-device-check/1"
#: the report's top-level keys, in both modes
REPORT_KEYS = ("schema", "mode", "device", "versions", "install", "bundle", "probe", "throughput", "training",
               "elapsed_s", "ok", "errors")
#: the keys of a throughput row
ROW_KEYS = ("num_envs", "kernels", "dtype", "env_steps_per_s", "bound_steps_per_s", "env_over_bound",
            "physics_steps_per_s", "setup_s", "warmup_s", "steps", "warmup")
#: the wall-clock marks (s) at which the training's success rate is reported (``training.sr_at``)
SR_MARKS = (30, 60, 120, 180)


# -- the report ---------------------------------------------------------------------------------------------------
def _clean(x):
    """x as strict JSON: NaN and infinities -> None, numpy scalars and arrays -> Python, paths -> str."""
    if isinstance(x, dict):
        return {str(k): _clean(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_clean(v) for v in x]
    if isinstance(x, np.ndarray):
        return _clean(x.tolist())
    if isinstance(x, np.generic):
        x = x.item()
    if isinstance(x, float):
        return x if math.isfinite(x) else None
    if isinstance(x, Path):
        return str(x)
    return x


def new_report(mode: str) -> dict:
    if mode not in ("device", "dry-run"):
        raise ValueError(f"mode: expected 'device' or 'dry-run', got {mode!r}")
    return {"schema": SCHEMA, "mode": mode, "device": None, "versions": {}, "install": None, "bundle": None,
            "probe": None, "throughput": None, "training": None, "elapsed_s": 0.0, "ok": False, "errors": []}


def write_report(path, report: dict) -> Path:
    """The report as strict JSON (NaN -> null), written atomically (a temporary file renamed onto ``path``)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    text = json.dumps(_clean(report), indent=1, allow_nan=False) + "\n"
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text)
    os.replace(tmp, path)
    return path


def _read_json(path):
    if not path:
        return None
    try:
        return json.loads(Path(path).read_text())
    except (OSError, ValueError) as e:
        return {"error": f"{path}: {e}"}


def bundle_summary(manifest: dict | None) -> dict | None:
    """What the report keeps of a bundle manifest: the archive's sha256, the wheels' versions, the git state, and
    whether the working tree's C++ sources are the ones the bundle's compiled module was built from."""
    if not manifest or "archive" not in manifest:
        return manifest
    out = {"archive_sha256": manifest["archive"]["sha256"], "archive_bytes": manifest["archive"]["bytes"],
           "parts": len(manifest.get("parts", [])), "calls": len(manifest.get("calls", [])),
           "wheels": {w["name"]: w["version"] for w in manifest.get("wheels", [])},
           "git": manifest.get("git"), "core_sources_sha256": manifest.get("core_sources_sha256")}
    try:
        sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "scripts"))
        from device_bundle import sources_sha256

        out["core_sources_match"] = sources_sha256(Path(__file__).resolve().parents[1]) == out["core_sources_sha256"]
    except Exception as e:  # no checkout around (the module copied elsewhere)
        out["core_sources_match"] = None
        out["core_sources_error"] = str(e)
    return out


# -- the parts ----------------------------------------------------------------------------------------------------
def versions() -> dict:
    from importlib.metadata import PackageNotFoundError, version

    out = {"python": platform.python_version()}
    for name in ("torch", "numpy", "warp-lang", "mujoco", "mujoco-core", "mujoco-warp", "rsl-rl-lib", "tensordict",
                 "dexsynrefine"):
        try:
            out[name] = version(name)
        except PackageNotFoundError:
            out[name] = None
    return out


def device_info(wp, device) -> dict:
    import torch

    info = {"warp": str(device), "name": device.name, "is_cuda": bool(device.is_cuda),
            "arch": int(device.arch) if device.is_cuda else None, "cpu_count": os.cpu_count(),
            "torch_cuda": torch.cuda.is_available(),
            "torch_cuda_name": torch.cuda.get_device_name() if torch.cuda.is_available() else None,
            "platform": platform.platform()}
    if device.is_cuda:
        info["memory_bytes"] = getattr(device, "total_memory", None)
    return info


def probe(wp, device, arch: int | None) -> dict:
    """Warp's devices, its CUDA toolkit and the driver, an NVRTC compile (warp.so's CUDA compiler, no GPU needed)
    of a small kernel to PTX for ``arch``, and on a CUDA device that kernel launched and checked (``launch_ok``)."""
    arch = arch or (int(device.arch) if device.is_cuda else 90)
    ver = lambda v: ".".join(map(str, v)) if v else None  # noqa: E731
    out = {"warp_version": wp.config.version, "cpu_available": bool(wp.is_cpu_available()),
           "cuda_available": bool(wp.is_cuda_available()), "devices": [str(d) for d in wp.get_devices()],
           "cuda_toolkit": ver(wp.get_cuda_toolkit_version()), "cuda_driver": ver(wp.get_cuda_driver_version()),
           "nvrtc_arch": arch, "nvrtc_ok": False, "nvrtc_s": None, "ptx_bytes": None, "launch_ok": None,
           "error": None}

    @wp.kernel(module="unique")
    def saxpy(a: wp.float32, x: wp.array(dtype=wp.float32), y: wp.array(dtype=wp.float32)):
        i = wp.tid()
        y[i] = a * x[i] + wp.sin(y[i])

    t0 = time.perf_counter()
    try:
        with tempfile.TemporaryDirectory(prefix="dsr_nvrtc_") as d:
            paths = wp.compile_aot_module(saxpy.module, arch=arch, module_dir=d, use_ptx=True)
            out["ptx_bytes"] = sum(Path(p).stat().st_size for p in paths)
        out["nvrtc_ok"] = bool(out["ptx_bytes"])
    except Exception as e:
        out["error"] = f"{type(e).__name__}: {e}"
    out["nvrtc_s"] = time.perf_counter() - t0
    if device.is_cuda:  # the runtime path: compiled for this GPU (PTX or CUBIN, as Warp decides), loaded, launched
        try:
            x = np.linspace(0.0, 1.0, 1024, dtype=np.float32)
            xa, ya = wp.array(x, device=device), wp.zeros(1024, dtype=wp.float32, device=device)
            wp.launch(saxpy, dim=1024, inputs=[2.0, xa, ya], device=device)
            out["launch_ok"] = bool(np.allclose(ya.numpy(), 2.0 * x, atol=1e-6))
        except Exception as e:
            out["launch_ok"] = False
            out["error"] = (out["error"] or "") + f" launch: {type(e).__name__}: {e}"
    return out


def _variants(specs) -> list[tuple[str, str]]:
    out = []
    for s in specs:
        kernels, _, dtype = s.partition(":")
        if kernels not in ("warp", "torch") or dtype not in ("float32", "float64"):
            raise ValueError(f"--variants: expected KERNELS:DTYPE with KERNELS warp|torch and DTYPE float32|float64, "
                             f"got {s!r}")
        out.append((kernels, dtype))
    return out


def throughput_rows(device, sizes, variants, steps: int, warmup: int, deadline: float, report_rows: list,
                    skipped: list, on_row=None) -> None:
    """Appends a row per (variant, N) to ``report_rows`` (or a ``skipped`` entry once ``deadline``, a
    time.perf_counter() value, is passed)."""
    import torch

    sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
    from gpu_throughput import _stepped, time_bound, time_env

    from dsr.references.samplers import DataSampler
    from dsr.sim.config import load_sim_config
    from dsr.sim.device_env import DeviceDexEnv
    from dsr.sim.scene import build_scene, contact_settings_from_dict
    from dsr.sim.warp_backend import WarpBackend

    for kernels, dtype in variants:
        for n in sizes:
            if time.perf_counter() > deadline:
                skipped.append({"num_envs": n, "kernels": kernels, "dtype": dtype, "reason": "deadline"})
                continue
            t0 = time.perf_counter()
            cfg = load_sim_config(task="bowl", num_envs=n, seed=0, randomization={"enabled": False},
                                  max_episode_steps=10_000)
            model, index = build_scene("bowl", contact=contact_settings_from_dict(cfg.contact, "sim.contact"))
            sampler = DataSampler("bowl", cfg.physics.policy_dt)
            refs = sampler(np.arange(n), np.random.default_rng(0))
            backend = WarpBackend(_stepped(model, cfg), n, device=str(device), max_qvel=cfg.physics.max_qvel)
            env = DeviceDexEnv(cfg, refs, model=model, index=index, reference_sampler=sampler, backend=backend,
                               dtype=getattr(torch, dtype), kernels=kernels)
            setup = time.perf_counter() - t0
            try:
                t1 = time.perf_counter()
                time_env(env, 0, warmup, np.random.default_rng(1))  # compiles and captures: timed apart
                warm = time.perf_counter() - t1
                rate, ctrls = time_env(env, steps, 1, np.random.default_rng(0))
                bound = time_bound(env.backend, ctrls)
            finally:
                env.close()
            row = {"num_envs": n, "kernels": kernels, "dtype": dtype, "env_steps_per_s": rate,
                   "bound_steps_per_s": bound, "env_over_bound": rate / bound,
                   "physics_steps_per_s": bound * cfg.physics.substeps, "substeps": cfg.physics.substeps,
                   "setup_s": setup, "warmup_s": warm, "steps": steps, "warmup": warmup}
            report_rows.append(row)
            print(f"{n:6d} {kernels}:{dtype:8s} env {rate:10.0f}/s  bound {bound:10.0f}/s  env/bound "
                  f"{rate / bound:6.3f}  (setup {setup:.1f} s, warm-up {warm:.1f} s)", flush=True)
            if on_row is not None:
                on_row()


def read_progress(path) -> list[dict]:
    """progress.csv's rows: iteration, wall_s, env_steps, success_rate, mean_return, collect_s, learn_s."""
    rows = []
    with open(path) as fh:
        for r in csv.DictReader(fh):
            rows.append({"iteration": int(r["iteration"]), "wall_s": float(r["wall_s"]),
                         "env_steps": int(r["env_steps"]), "success_rate": float(r["success_rate"]),
                         "mean_return": float(r["mean_return"]), "collect_s": float(r["collect_s"]),
                         "learn_s": float(r["learn_s"])})
    return rows


def training_summary(rows: list[dict], marks=SR_MARKS) -> dict:
    """iterations, the last row's wall_s and env_steps, env steps/s (resets and PPO updates included), the last
    and the best success rate, and the success rate of the last iteration ended by each wall-clock mark."""
    if not rows:
        return {"iterations": 0, "wall_s": None, "env_steps": 0, "env_steps_per_s": None, "final_success_rate": None,
                "best_success_rate": None, "sr_at": {str(m): None for m in marks}}
    last = rows[-1]
    srs = [r["success_rate"] for r in rows if math.isfinite(r["success_rate"])]
    sr_at = {}
    for m in marks:
        done = [r for r in rows if r["wall_s"] <= m]
        sr_at[str(m)] = done[-1]["success_rate"] if done else None
    return {"iterations": len(rows), "wall_s": last["wall_s"], "env_steps": last["env_steps"],
            "env_steps_per_s": last["env_steps"] / last["wall_s"] if last["wall_s"] > 0 else None,
            "final_success_rate": last["success_rate"], "best_success_rate": max(srs) if srs else None,
            "sr_at": sr_at}


def train(args, torch_device: str, budget_s: float, hard_timeout_s: float) -> dict:
    """``dsr rl train`` for ``budget_s`` seconds of learning (``--max-wall-s``; stopped from outside after
    ``hard_timeout_s``); its progress.csv's rows and their summary."""
    run = Path(args.train_dir or tempfile.mkdtemp(prefix="dsr_check_train_")) / "run"
    profile = args.train_profile
    if args.train_overrides:  # a derived profile: the named one with these keys on top
        path = run.parent / f"{Path(profile).stem}_check.yaml"
        path.parent.mkdir(parents=True, exist_ok=True)
        over = json.loads(args.train_overrides)
        path.write_text(json.dumps({"base": profile, "profile": f"{Path(profile).stem}_check", **over}) + "\n")
        profile = str(path)
    entry = "import sys; from dsr.cli import main; sys.exit(main(sys.argv[1:]))"
    cmd = [sys.executable, "-c", entry, "rl", "train", "--task", "bowl", "--profile", profile, "--backend", "warp",
           "--device", torch_device, "--device-env", "on", "--references", "data", "--iterations", "100000",
           "--max-wall-s", f"{budget_s:.1f}", "--no-progress", "--out", str(run)]
    if args.train_num_envs:
        cmd += ["--num-envs", str(args.train_num_envs)]
    print(f"# training: dsr {' '.join(cmd[3:])}", flush=True)
    out = {"task": "bowl", "profile": args.train_profile, "overrides": json.loads(args.train_overrides or "{}"),
           "num_envs": args.train_num_envs, "references": "data", "kernels": "torch", "max_wall_s": budget_s,
           "command": ["dsr", *cmd[3:]], "run": str(run), "rc": None, "process_wall_s": None, "rows": [],
           "summary": training_summary([]), "error": None}
    t0 = time.perf_counter()
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        text, _ = proc.communicate(timeout=hard_timeout_s)
    except subprocess.TimeoutExpired:
        proc.terminate()
        try:
            text, _ = proc.communicate(timeout=30)
        except subprocess.TimeoutExpired:
            proc.kill()
            text, _ = proc.communicate()
        out["error"] = f"stopped from outside after {hard_timeout_s:.0f} s"
    out["rc"], out["process_wall_s"] = proc.returncode, time.perf_counter() - t0
    lines = [ln for ln in (text or "").splitlines() if not (ln.startswith("Module ") and " load on device " in ln)]
    out["output_tail"] = "\n".join(lines)[-3000:]
    progress = run / "progress.csv"
    if progress.is_file():
        out["rows"] = read_progress(progress)
        out["summary"] = training_summary(out["rows"])
        if args.json:  # beside the report, for plotting
            import shutil

            shutil.copyfile(progress, Path(args.json).with_name("progress.csv"))
    elif out["error"] is None:
        out["error"] = f"no progress.csv (rc {proc.returncode})"
    if proc.returncode not in (0, None) and out["error"] is None:
        out["error"] = f"rc {proc.returncode}"
    s = out["summary"]
    print(f"# training: {s['iterations']} iterations, {s['env_steps']} env steps in {s['wall_s']} s of learning "
          f"({out['process_wall_s']:.0f} s process), success rate final {s['final_success_rate']} best "
          f"{s['best_success_rate']}", flush=True)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", required=True, help="the report's path")
    ap.add_argument("--mode", choices=("device", "dry-run"), default="device")
    ap.add_argument("--device", default=None, help="Warp device (default: Warp's default, the GPU if any)")
    ap.add_argument("--sizes", type=int, nargs="+", default=[1024, 4096, 8192])
    ap.add_argument("--variants", nargs="+", default=["warp:float32", "warp:float64"],
                    help="KERNELS:DTYPE of the device env; the first is measured before the training")
    ap.add_argument("--steps", type=int, default=20, help="timed policy steps per row")
    ap.add_argument("--warmup", type=int, default=3)
    ap.add_argument("--nvrtc-arch", type=int, default=None, help="the probe's CUDA arch (0 or none: the GPU's, else 90)")
    ap.add_argument("--probe-only", action="store_true",
                    help="only the probe, written as {device, versions, probe} (device_check.sh runs it before the "
                         "dry-run adds Warp's CPU JIT, so that it probes the stripped bundle)")
    ap.add_argument("--train-seconds", type=float, default=180.0, help="seconds of learning (0: no training)")
    ap.add_argument("--train-profile", default="paper")
    ap.add_argument("--train-overrides", default=None, help="JSON keys on top of the profile (a derived YAML)")
    ap.add_argument("--train-num-envs", type=int, default=None)
    ap.add_argument("--train-setup-s", type=float, default=90.0,
                    help="the training's setup (scene, 8192 start poses, compile) allowed beyond its budget")
    ap.add_argument("--train-dir", default=None)
    ap.add_argument("--deadline-s", type=float, default=420.0, help="the whole run's wall-clock budget")
    ap.add_argument("--install-json", default=None, help="the installation's record (device_check.sh)")
    ap.add_argument("--manifest", default=None, help="the bundle's manifest.json")
    args = ap.parse_args(argv)
    t_start = time.perf_counter()
    deadline = t_start + args.deadline_s
    report = new_report(args.mode)
    report["install"] = _read_json(args.install_json)
    report["bundle"] = bundle_summary(_read_json(args.manifest))
    report["versions"] = versions()

    def save():
        report["elapsed_s"] = time.perf_counter() - t_start
        write_report(args.json, report)

    def part(name, fn):
        try:
            return fn()
        except Exception as e:  # the report names it; the next part still runs
            import traceback

            report["errors"].append(f"{name}: {type(e).__name__}: {e}")
            traceback.print_exc()
            return None
        finally:
            save()

    try:
        variants = _variants(args.variants)
    except ValueError as e:
        ap.error(str(e))
    try:
        import mujoco_warp  # noqa: F401
        import warp  # noqa: F401
    except Exception as e:  # not installed, or a library of theirs does not load
        report["errors"].append(f"warp: {type(e).__name__}: {e}")
        save()
        return 1
    from dsr.sim.warp_backend import init_warp
    wp = init_warp()
    wp.config.log_level = getattr(wp, "LOG_WARNING", 30)  # not a line per module load
    device = wp.get_device(args.device)
    report["device"] = device_info(wp, device)
    print(f"# {args.mode}: device {device} ({device.name}), cpus {os.cpu_count()}", flush=True)
    report["probe"] = part("probe", lambda: probe(wp, device, args.nvrtc_arch or None))
    print(f"# probe: {report['probe']}", flush=True)
    if args.probe_only:
        report["ok"] = bool(report["probe"] and report["probe"]["nvrtc_ok"] and report["probe"]["launch_ok"] is not False)
        save()
        return 0 if report["ok"] else 1
    tp = report["throughput"] = {"task": "bowl", "references": "data (scripted demonstrations)",
                                 "randomization": False, "actions": "uniform(-0.3, 0.3)", "steps": args.steps,
                                 "warmup": args.warmup, "rows": [], "skipped": []}
    first, rest = variants[:1], variants[1:]
    part("throughput", lambda: throughput_rows(device, args.sizes, first, args.steps, args.warmup, deadline,
                                               tp["rows"], tp["skipped"], on_row=save))
    if args.train_seconds > 0:
        left = deadline - time.perf_counter() - args.train_setup_s
        budget = min(args.train_seconds, left)
        if budget < 5:
            report["training"] = {"error": f"skipped: {left + args.train_setup_s:.0f} s left of the deadline"}
            report["errors"].append("training: skipped (deadline)")
        else:
            torch_device = "cuda" if device.is_cuda else "cpu"
            # stopped from outside once the deadline is passed (its learning budget plus 30 s at least)
            hard = max(budget + 30, deadline - time.perf_counter() + 20)
            report["training"] = part("training", lambda: train(args, torch_device, budget, hard))
    part("throughput", lambda: throughput_rows(device, args.sizes, rest, args.steps, args.warmup, deadline,
                                               tp["rows"], tp["skipped"], on_row=save))
    tr = report["training"]
    pr = report["probe"] or {}
    report["ok"] = (not report["errors"] and bool(tp["rows"]) and bool(pr.get("nvrtc_ok"))
                    and pr.get("launch_ok") is not False and (args.train_seconds <= 0 or bool(tr and tr.get("rows"))))
    save()
    print(f"# report: {args.json} (ok {report['ok']}, {report['elapsed_s']:.0f} s)", flush=True)
    return 0 if report["ok"] else 1


if __name__ == "__main__":
    sys.exit(main())
