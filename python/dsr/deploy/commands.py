"""``dsr deploy sim``: the whole deployment loop end to end against the simulated robot.

References (offline): ``--bank PATH`` (a dsr.prior.bank .npz: row i is episode i's reference, its o0 the
object's initial pose) or, by default, the task's shipped scripted demonstrations (dsr.data.demos:
``make_task_demos(task, episodes, seed)``, one per episode), both resampled to the policy rate as the training
environment's reference samplers do (dsr.references.samplers: a bank's first frame set to its o0). The object
starts at the reference's first object pose, the arm at q_home perturbed by up to +/- ``--start-noise`` rad per
joint, the hand at the hand IK of the reference's first fingertips perturbed by half that, so every episode
begins with a move-to-start. Success: the task's criterion
(dsr.tasks.success.SuccessTracker) at the episode's end. With ``--compare-env`` the same policy (``zero``:
kinematic retargeting) runs in the training environment (DexEnv, no randomization) on the same references, through
the same deployable inputs, for the reference SR.

The policy (``--policy``, dsr.deploy.policy.load_deployable): ``zero``, an exported student (``student.onnx`` or
``student.ts`` with the ``export.json`` that ``dsr deploy export`` writes beside it), or a student checkpoint
``.pt``. An exported or checkpointed student brings its task (``--task`` may be left out; a different one is an
error), its action representation and that representation's config from training.

``dsr deploy export``: dsr.deploy.export.export_student.
"""
from __future__ import annotations

import argparse
import logging
import time

import numpy as np

__all__ = ["register", "deploy_sim", "deploy_export", "episode_references"]


def episode_references(task: str, episodes: int, seed: int, bank: str | None = None,
                       policy_dt: float = 0.05) -> list[np.ndarray]:
    """``episodes`` (T, 93) references at the policy rate: the bank's first rows, or the task's demonstrations."""
    if bank:
        from dsr.references.samplers import BankSampler

        feats = BankSampler(bank, policy_dt).features
        if feats.shape[0] < episodes:
            raise ValueError(f"--bank: {bank} has {feats.shape[0]} references, --episodes asks for {episodes}")
        return [np.asarray(f, dtype=np.float64) for f in feats[:episodes]]
    from dsr.data.demos import TASK_NAMES, make_task_demos
    from dsr.data.features import to_features
    from dsr.data.poses import resample_trajectory

    if task not in TASK_NAMES:
        raise ValueError(f"--task: expected one of {TASK_NAMES}, got {task!r}")
    return [to_features(resample_trajectory(tr, fps=1.0 / policy_dt))
            for tr in make_task_demos(task, num=episodes, seed=seed)]


def _env_success(task: str, refs: list, seed: int, policy=None, action: dict | None = None) -> np.ndarray:
    """Success per reference of the same deployable policy in the training environment (task-space residual
    actions, no randomization; ``policy`` None: the zero residual = kinematic retargeting). The policy sees only
    the deployable inputs (dsr.deploy.policy.DEPLOY_INPUTS), one instance at a time, as on the robot; its output
    goes through the runtime's own check (dsr.deploy.runtime.output_problem; a rejected output acts as zero),
    then is clipped to [-1, 1]. ``action``: the policy's action config (fields of dsr.sim.config.ActionConfig;
    None: the default task-space residual)."""
    from dsr.deploy.runtime import PolicyRuntime, output_problem
    from dsr.sim.config import load_sim_config
    from dsr.sim.env import DexEnv

    act = {"representation": "kinematic_retargeting"} if policy is None else dict(action or {})
    act.setdefault("representation", "task_residual")
    cfg = load_sim_config(task=task, num_envs=len(refs), seed=seed, action=act, randomization={"enabled": False})
    env = DexEnv(cfg, refs)
    n = len(refs)
    ok = np.zeros(n, dtype=bool)
    finished = np.zeros(n, dtype=bool)
    err_sum, steps = np.zeros(n), np.zeros(n)
    obj = env.layout.object_qpos_adr
    limit = PolicyRuntime.MAX_ABS_OUTPUT
    if policy is not None:
        policy.reset()
    for _ in range(int(env.episode_length().max())):
        actions = None
        if policy is not None:
            o = env.observe(history=True)
            pose = env.backend.qpos()[:, obj]
            actions = np.zeros((n, env.num_actions))
            for i in range(n):  # the deployable policy's single-robot interface (a comparison tool, not a hot path)
                u = policy.act({"p_arm": o["p_arm"][i], "p_hand": o["p_hand"][i], "tau_hat": o["tau_hat"][i],
                                "H_full": o["H_full"][i], "object_pose": pose[i]})
                u = np.asarray(u, dtype=np.float64)
                actions[i] = 0.0 if output_problem(u, env.num_actions, limit) else np.clip(u, -1.0, 1.0)
        _, _, done, info = env.step(actions)
        err_sum += np.where(finished, 0.0, info["object_pos_err"])
        steps += ~finished
        first = done & ~finished
        ok[first] = info["success"][first]
        finished |= done
        if finished.all():
            break
    env.close()
    return ok, err_sum / np.maximum(steps, 1)


def deploy_sim(task: str | None, policy: str = "zero", episodes: int = 10, seed: int = 0, bank: str | None = None,
               start_noise: float = 0.1, speed_fraction: float = 0.5, compare_env: bool = False,
               max_steps: int = 0) -> dict:
    """Runs ``episodes`` episodes; returns the summary (SR, per-episode success, limit-hit counters, timings).
    ``task`` None: the exported or checkpointed policy's task."""
    from dsr import kernels
    from dsr.data.features import FEATURE_SLICES
    from dsr.deploy.loop import run_episode
    from dsr.deploy.policy import load_deployable
    from dsr.deploy.runtime import FixedReference, PolicyRuntime
    from dsr.deploy.safety import COUNTER_NAMES, SafetyLayer, Watchdog
    from dsr.deploy.sim_robot import SimulatedRobot
    from dsr.deploy.streaming import TaskSpaceStreamer
    from dsr.kernels.arm import ArmKinematics
    from dsr.kernels.hand import HandKinematics
    from dsr.robot.description import load_description
    from dsr.sim.config import sim_config_from_dict
    from dsr.tasks import load_task_config
    from dsr.tasks.success import SuccessTracker

    if episodes < 1:
        raise ValueError(f"--episodes: expected >= 1, got {episodes}")
    if max_steps < 0:
        raise ValueError(f"--max-steps: expected >= 0, got {max_steps}")
    t_all = time.perf_counter()
    pol, info = load_deployable(policy)
    action_cfg = None
    if info is not None:
        if task is None:
            task = info["task"]
        elif task != info["task"]:
            raise ValueError(f"--task {task}: the policy {policy} is a {info['task']} student "
                             f"({info.get('manifest') or info['source']})")
        if info.get("policy_dt") is not None and abs(float(info["policy_dt"]) - 0.05) > 1e-9:
            raise ValueError(f"--policy {policy}: trained at a {info['policy_dt']} s policy period; the runtime "
                             "runs at 20 Hz (0.05 s)")
        if info.get("action") is not None:
            action_cfg = sim_config_from_dict({"action": info["action"]}, f"{policy}: action_config").action
    if task is None:
        raise ValueError("--task: required with --policy zero (an exported student brings its own)")
    refs = episode_references(task, episodes, seed, bank)
    if max_steps > 0:  # a shorter episode: the reference's first max_steps + 1 frames
        refs = [r[:max_steps + 1] for r in refs]
    desc = load_description()
    robot = SimulatedRobot(task)
    lay = robot.layout
    arm = ArmKinematics.wrist(desc, (lay.base_pos, lay.base_quat))
    hand = HandKinematics.from_description(desc)
    safety = SafetyLayer()
    task_config = load_task_config(task)
    tracker = SuccessTracker(task_config, 1)
    rng = np.random.default_rng(seed)
    from dsr.sim.reference import ReferenceBank

    first_frames = ReferenceBank(1)
    success, results = [], []
    totals = {k: 0 for k in COUNTER_NAMES}
    for ep, ref in enumerate(refs):
        safety.counters = {k: 0 for k in COUNTER_NAMES}
        runtime = PolicyRuntime(pol, FixedReference(ref), arm=arm, hand=hand, action=action_cfg, safety=safety,
                                desc=desc, start_near=task_config.arm_start_near)
        streamer = TaskSpaceStreamer(arm, hand)
        obj_pos = ref[0, FEATURE_SLICES["object_pos"]]
        rot6d = np.ascontiguousarray(ref[0, FEATURE_SLICES["object_rot6d"]])
        obj_quat = kernels.matrix_to_quat(kernels.rot6d_to_matrix(rot6d))
        robot.reset(None, obj_pos, obj_quat)
        q0 = robot.read_state().q
        q0[:7] = desc.arm.q_home + rng.uniform(-start_noise, start_noise, 7)
        # the hand starts near the reference's first (open) hand pose: from the scene's home keyframe (thumb
        # joints 1-3 straight) a joint-space move of the thumb's rotation joint runs its medial link into the palm
        # (th_medial_col vs palm_col) and the thumb stays stuck there for the whole episode
        first_frames.assign([0], [ref])
        hand_q, _ = hand.ik(first_frames.tips_wrist[0, :1].reshape(1, 4, 3))
        q0[7:] = hand_q[0] + rng.uniform(-start_noise, start_noise, 16) * 0.5
        q0 = np.clip(q0, safety.limits.q_min, safety.limits.q_max)
        robot.reset(q0, obj_pos, obj_quat)
        tracker.reset(None, np.array([obj_pos[2]]))

        def update(rt, drv):
            pose, vel = drv.object_pose(), drv.object_velocity()
            tracker.update(pose[None, :3], pose[None, 3:], vel[None, :3], vel[None, 3:])

        res = run_episode(robot, robot, runtime, streamer, safety, Watchdog(), speed_fraction=speed_fraction,
                          on_policy_step=update)
        ref_pos, ref_quat = runtime.final_object_pose()
        conds = tracker.conditions(res.object_pose[None, :3], res.object_pose[None, 3:], res.object_velocity[None, :3],
                                   ref_pos[None], ref_quat[None])
        ok = bool(np.logical_and.reduce(list(conds.values()))[0])
        success.append(ok)
        for k, v in safety.counters.items():
            totals[k] += v
        results.append({"episode": ep, "success": ok, "conditions": {k: bool(v[0]) for k, v in conds.items()},
                        "object_pos_error_m": float(np.linalg.norm(res.object_pose[:3] - ref_pos)),
                        "steps": res.steps, "rejected": res.rejected,
                        "move_to_start_error_rad": res.move_error, "wall_s": round(res.wall_s, 3),
                        "ik_not_converged_ticks": streamer.ik_not_converged,
                        "policy_step_ms_p50": float(np.median(res.policy_step_s) * 1e3) if res.policy_step_s else None,
                        "limit_hits": dict(safety.counters)})
        logging.getLogger("dsr.deploy").info("episode %d: success %s", ep, ok)
    out = {"task": task, "policy": policy, "policy_info": info, "episodes": episodes, "seed": seed,
           "references": bank or "dsr.data.demos.make_task_demos", "success_rate": float(np.mean(success)),
           "success": success, "limit_hits": totals, "episodes_detail": results,
           "wall_s": round(time.perf_counter() - t_all, 2)}
    if compare_env:
        ok_env, _ = _env_success(task, refs, seed, None if policy == "zero" else pol,
                                 None if info is None else info.get("action"))
        out["env_success_rate"] = float(ok_env.mean())
        out["env_success"] = ok_env.tolist()
    return out


def _sim(args: argparse.Namespace) -> int:
    logging.basicConfig(level=logging.ERROR if args.quiet else logging.WARNING, format="%(name)s: %(message)s")
    try:
        out = deploy_sim(args.task, args.policy, args.episodes, args.seed, args.bank, args.start_noise, args.speed,
                         args.compare_env, args.max_steps)
    except ImportError as e:  # an .onnx policy without onnxruntime (the optional extra): one line, as a bad input
        raise ValueError(str(e)) from None
    hits = {k: v for k, v in out["limit_hits"].items() if v}
    line = f"deploy sim {out['task']}: SR {out['success_rate']:.2f} over {args.episodes} episodes"
    if out["policy"] != "zero":
        line += f" ({out['policy']})"
    if "env_success_rate" in out:
        line += f" (training env, same policy and references: {out['env_success_rate']:.2f})"
    print(line)
    print(f"limit hits (ticks): {hits if hits else 'none'}; wall {out['wall_s']} s")
    if args.out:
        from dsr.io_utils import atomic_write_json

        atomic_write_json(args.out, out)
        print(f"wrote {args.out}")
    return 0


def deploy_export(source=None, out=None, task: str | None = None, formats=("onnx", "torchscript"),
                  atol: float = 1e-5, opset: int = 17, num_inputs: int = 64, seed: int = 0, log=print) -> dict:
    """``dsr deploy export``: dsr.deploy.export.export_student (torch is imported only here)."""
    from dsr.deploy.export import export_student

    return export_student(source, out, task=task, formats=formats, atol=atol, opset=opset, num_inputs=num_inputs,
                          seed=seed, log=log)


def _export(args: argparse.Namespace) -> int:
    try:
        deploy_export(args.source, args.out, args.task, args.format, args.atol, args.opset, args.inputs, args.seed)
    except ImportError as e:  # the optional extra: one line, as a bad input
        raise ValueError(str(e)) from None
    return 0


def register(subparsers) -> None:
    """Add the ``deploy`` command group to ``dsr``'s subparsers."""
    p = subparsers.add_parser("deploy", help="deployment runtime: 20 Hz policy, 1 kHz safe streaming (simulated robot)")
    sub = p.add_subparsers(dest="deploy_command", required=True)
    s = sub.add_parser("sim", help="the whole loop end to end against the simulated robot; reports SR",
                       description="The whole deployment loop end to end against the simulated robot; reports SR. "
                                   "No --profile: the deployment runtime's own rates and limits (dsr.deploy), the "
                                   "exported policy, and for --compare-env the default sim config "
                                   "(configs/sim/default.yaml) without randomization.")
    s.add_argument("--task", default=None, help="bottle, hammer, watering_can, book or bowl (required with --policy "
                   "zero; an exported student brings its own)")
    s.add_argument("--policy", default="zero", help="'zero' (zero residual = kinematic retargeting, default), an "
                   "exported student.onnx or student.ts (`dsr deploy export`; its export.json beside it), or a "
                   "student checkpoint .pt")
    s.add_argument("--episodes", type=int, default=10, help="episodes (default 10)")
    s.add_argument("--seed", type=int, default=0, help="seed of the references and start configurations (default 0)")
    s.add_argument("--bank", default=None, help="reference bank .npz (dsr prior bank); default: the task's demos")
    s.add_argument("--start-noise", type=float, default=0.1, help="arm start = q_home +/- this [rad] (default 0.1)")
    s.add_argument("--speed", type=float, default=0.5, help="move-to-start speed, fraction of the limits (default 0.5)")
    s.add_argument("--max-steps", type=int, default=0, help="cut each episode to this many policy steps (0: whole)")
    s.add_argument("--compare-env", action="store_true", help="also run the same policy in the training env")
    s.add_argument("--out", default=None, help="write the summary JSON here")
    s.add_argument("--quiet", action="store_true", help="log errors only (limit hits are still counted)")
    s.set_defaults(func=_sim)
    e = sub.add_parser("export", help="a student checkpoint -> ONNX and TorchScript, with the parity check",
                       description="Exports a student (dsr rl distill) to DIR/student.onnx and DIR/student.ts and "
                                   "writes DIR/export.json (source checkpoint and sha256, task, action config, "
                                   "shapes, opset, parity errors), after checking both against PyTorch on student "
                                   "vectors recorded from the runtime. `dsr deploy sim --policy DIR/student.onnx` "
                                   "runs it. Teachers are refused: their actor reads privileged observations.")
    e.add_argument("source", nargs="?", default=None, metavar="RUN_OR_CHECKPOINT",
                   help="a student run folder (its last model_*.pt) or checkpoint; left out: the shipped student of "
                        "--task")
    e.add_argument("--out", required=True, metavar="DIR", help="folder for student.onnx, student.ts, export.json")
    e.add_argument("--task", default=None, help="without RUN_OR_CHECKPOINT: the shipped student of this task; with "
                   "it: a check of the checkpoint's task")
    e.add_argument("--format", nargs="+", choices=("onnx", "torchscript"), default=["onnx", "torchscript"],
                   help="formats to export (default both; ONNX needs the 'deploy' extra)")
    e.add_argument("--atol", type=float, default=1e-5, help="largest allowed |exported - torch| (default 1e-5)")
    e.add_argument("--opset", type=int, default=17, help="ONNX opset (default 17)")
    e.add_argument("--inputs", type=int, default=64, help="recorded student vectors for the parity check (default 64)")
    e.add_argument("--seed", type=int, default=0, help="seed of the recorded inputs (default 0)")
    e.set_defaults(func=_export)
