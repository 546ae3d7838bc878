"""Environment throughput against the raw physics bound, in one run.

For N in {64, 256, 1024}, threads in {1, 2} and two contact regimes:
- env: DexEnv policy steps/s with the full pipeline (task-space residual action with random actions, quintic
  interpolation, arm DLS IK per substep, hand IK, mujoco.rollout, observations with histories, teacher reward);
- bound: ``mujoco.rollout`` alone on the same model, N, threads and contact regime, from the state the env run
  started its timed window in, replaying the controls the env sent (recorded), in one call of 6 K steps; its
  physics steps/s divided by the 6 substeps is the policy steps/s the physics allows;
- ratio = env / bound (goal >= 0.90), from wall-clock time; and two load-robust variants: the in-run fraction
  (the share of the env's timed window spent inside mujoco.rollout, measured in the same window) and the CPU
  ratio (process CPU time of the bound window / of the env window, same work; with 2 threads it compares total
  CPU work, not wall time).
Regimes: "free" (the hand moves through free space above the table, no contacts) and "grasp" (the bottle demo
from its closest hand-object approach on: the hand closes on the can, in contact). Domain randomization is off
(one shared model in both measurements). Every figure is the best of ``--repeats`` timed windows.

Usage: PYTHONPATH=python python benchmarks/rollout_throughput.py [--steps 20] [--repeats 2] [--sizes 64 256 1024]
"""
from __future__ import annotations

import argparse
import os
import time

import mujoco
import mujoco.rollout
import numpy as np

from dsr import kernels
from dsr.data.demos import make_demo
from dsr.data.features import to_features
from dsr.data.schema import FEATURE_DIM
from dsr.sim.config import load_sim_config
from dsr.sim.env import DexEnv
from dsr.sim.reference import ReferenceBank
from dsr.sim.scene import build_scene


def free_reference(T: int = 400) -> np.ndarray:
    """The wrist circles 40 cm above the table, fingers flexing; the object rests far below."""
    s = np.linspace(0.0, 2 * np.pi, T)[:, None]
    x = np.zeros((T, FEATURE_DIM))
    x[:, 0:3] = np.array([0.40, 0.0, 0.45]) + 0.08 * np.concatenate([np.cos(s), np.sin(s), 0 * s], axis=1)
    R = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]])
    x[:, 3:9] = kernels.matrix_to_rot6d(R)
    x[:, 9:12] = np.array([0.55, 0.0, 0.06])
    x[:, 12:18] = kernels.matrix_to_rot6d(np.eye(3))
    hand = kernels.HandKinematics.from_description()
    q = hand.q_min + (0.3 + 0.2 * np.sin(3 * s)) * (hand.q_max - hand.q_min)
    tips = hand.fk(q)
    kp = np.zeros((T, 25, 3))
    for f in range(4):
        kp[:, 5 * f + 4] = tips[:, f]
    x[:, 18:] = kp.reshape(T, 75)
    return x


def grasp_reference(seed: int = 0) -> np.ndarray:
    """The bottle demo from its closest fingertip-object approach, minus a few frames, on."""
    x = to_features(make_demo("bottle", yaw=0.0, seed=seed))
    bank = ReferenceBank(1)
    bank.assign([0], [x])
    tips = bank.tips_world[0].reshape(-1, 4, 3).mean(axis=1)
    g = int(np.argmin(np.linalg.norm(tips - bank.object_pos[0], axis=1)))
    return x[max(0, g - 5):]


def measure(model, index, refs, n: int, nthread: int, steps: int, warmup: int, repeats: int) -> dict:
    cfg = load_sim_config(task="bottle", num_envs=n, seed=0, randomization={"enabled": False},
                          physics={"nthread": nthread}, max_episode_steps=10_000)
    env = DexEnv(cfg, [refs[i % len(refs)] for i in range(n)], model=model, index=index)
    rng = np.random.default_rng(0)
    act = lambda: rng.uniform(-0.3, 0.3, (n, env.num_actions))  # noqa: E731
    for _ in range(warmup):
        env.step(act())
    best_env, best_bound, contacts, fractions = 0.0, 0.0, [], []
    cpu_env, cpu_bound = np.inf, np.inf  # process CPU seconds (all threads) per window: robust to other load
    be = env.backend
    for _ in range(repeats):  # env and bound windows alternate, so that a load change hits both
        state0 = be._state.copy()
        ctrls = np.empty((steps, n, env.substeps, env.model.nu))
        actions = [act() for _ in range(steps)]
        r0 = be.rollout_seconds
        c0, t0 = time.process_time(), time.perf_counter()
        for k, a in enumerate(actions):
            obs, *_ = env.step(a)
            ctrls[k] = env.ctrl
        dt_env = time.perf_counter() - t0
        cpu_env = min(cpu_env, time.process_time() - c0)
        fractions.append((be.rollout_seconds - r0) / dt_env)
        contacts.append(float(obs["b"].sum(axis=1).mean()))
        best_env = max(best_env, n * steps / dt_env)
        # the bound: the same model, state, controls and threads, one rollout call of 6 K physics steps
        ctrl = np.ascontiguousarray(ctrls.transpose(1, 0, 2, 3).reshape(n, steps * env.substeps, -1))
        S = ctrl.shape[1]
        out_state = np.empty((n, S, state0.shape[1]))
        out_sens = np.empty((n, S, model.nsensordata))
        with mujoco.rollout.Rollout(nthread=nthread) as pool:
            datas = [mujoco.MjData(env.model) for _ in range(max(1, nthread))]
            models = [env.model] * n
            warm = np.zeros((n, env.model.nv))
            c0, t0 = time.process_time(), time.perf_counter()
            pool.rollout(models, datas, initial_state=state0, control=ctrl,
                         control_spec=mujoco.mjtState.mjSTATE_CTRL.value, skip_checks=True, nstep=S,
                         initial_warmstart=warm, state=out_state, sensordata=out_sens, chunk_size=be._chunk_size)
            dt_phys = time.perf_counter() - t0
            cpu_bound = min(cpu_bound, time.process_time() - c0)
        best_bound = max(best_bound, n * S / dt_phys / env.substeps)
    env.close()
    return {"env_steps_per_s": best_env, "bound_steps_per_s": best_bound, "ratio": best_env / best_bound,
            "physics_steps_per_s": best_bound * 6, "mean_active_zones": float(np.mean(contacts)),
            "in_rollout_fraction": float(np.max(fractions)), "cpu_ratio": float(cpu_bound / cpu_env)}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[64, 256, 1024])
    ap.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--steps", type=int, default=20, help="timed policy steps per window")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--warmup", type=int, default=8)
    ap.add_argument("--json", default=None, help="write the results here too")
    args = ap.parse_args(argv)
    model, index = build_scene("bottle")
    regimes = {"free": [free_reference()], "grasp": [grasp_reference(s) for s in range(4)]}
    print(f"# load average before: {os.getloadavg()}, cpus: {os.cpu_count()}, mujoco {mujoco.__version__}")
    print(f"{'regime':6} {'N':>5} {'thr':>3} {'env/s':>9} {'bound/s':>9} {'ratio':>6} {'phys/s':>9} {'zones':>5} {'in-rollout':>10} {'cpu ratio':>9}")
    rows = []
    for regime, refs in regimes.items():
        for n in args.sizes:
            for thr in args.threads:
                r = measure(model, index, refs, n, thr, args.steps, args.warmup, args.repeats)
                r.update(regime=regime, num_envs=n, threads=thr)
                rows.append(r)
                print(f"{regime:6} {n:5d} {thr:3d} {r['env_steps_per_s']:9.0f} {r['bound_steps_per_s']:9.0f} "
                      f"{r['ratio']:6.3f} {r['physics_steps_per_s']:9.0f} {r['mean_active_zones']:5.2f} "
                      f"{r['in_rollout_fraction']:10.3f} {r['cpu_ratio']:9.3f}", flush=True)
    print(f"# load average after: {os.getloadavg()}")
    if args.json:
        from dsr.io_utils import atomic_write_json

        atomic_write_json(args.json, {"rows": rows, "args": vars(args)})


if __name__ == "__main__":
    main()
