"""``dsr demo``: the main job on the shipped checkpoints, from synthesized references to simulated robot actions.

Stages (each with a progress bar and its wall time):
1. assets: the shipped prior and per-task policies (``dsr.assets``: manifest, sha256 checked);
2. references: the prior synthesizes N references per task for initial object poses drawn uniformly from the
   task's initial region (``dsr.references.banks.generate_task_bank``, written to
   ``<out>/references/<task>.npz``);
3. plots: the references' wrist/object paths (``dsr.data.plot.plot_trajectories``) and their wrist jerk over time
   against the scripted demonstrations' (``dsr.prior.metrics.wrist_jerk``);
4. kinematic retargeting: the references executed in MuJoCo through IK, no policy
   (``dsr.evaluation.harness.evaluate(task, "kinematic_retargeting")``);
5. policy: the task's shipped student (or teacher) refining the same references
   (``evaluate(checkpoint=...)``; tasks without a shipped policy show kinematic retargeting only);
6. videos: per task, one rollout side by side with its reference played back kinematically (arm IK of the
   reference wrist, hand IK of the reference fingertips, the object at the reference pose), where an offscreen
   OpenGL context works (``dsr.evaluation.play.render_available``: EGL or OSMesa).

The run folder gets ``results.json|md|csv``, ``references/``, ``plots/*.png``, ``videos/*.mp4``, ``config.yaml``
(the resolved demo config and the evaluated RL configs) and ``timings.json``.
"""
from __future__ import annotations

import dataclasses
import json
import os
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

__all__ = ["DemoRunConfig", "run_demo", "reference_playback_frames", "render_side_by_side", "plot_reference_jerk"]


@dataclass
class DemoRunConfig:
    """Settings of a ``dsr demo`` run (not to be confused with dsr.data.config.DemoConfig, the scripted
    demonstration generator's)."""
    out: str = "runs/demo"
    seed: int = 0
    num_envs: int = 100  #: per task; at 16 a cell moves by +-10 % between seeds (bowl: 18.8 % vs 1.0 % at 100)
    tasks: tuple = ()  #: empty: every task
    trials: int = 1  #: episodes per environment and method
    profile: str = "cpu"  #: the RL/sim profile of the kinematic-retargeting baseline
    assets: str = ""  #: assets folder ('' : the package's, or $DSR_ASSETS_DIR)
    policy: str = "auto"  #: auto (student if shipped, else teacher), teacher, student
    video: bool = True
    width: int = 320
    height: int = 240
    max_episode_steps: int = 0  #: 0: the task's episode length
    #: Table 9 domain randomization of every rollout, kinematic retargeting and policy alike: "off" (the
    #: nominal object and robot) or "on" (the sim config's Table 9 ranges)
    randomization: str = "off"
    progress: bool = True


class _Stages:
    """Wall time per stage, printed as each ends."""

    def __init__(self, log):
        self.log, self.times, self._t = log, {}, None

    def start(self, name):
        self._name, self._t = name, time.perf_counter()

    def end(self, note=""):
        dt = time.perf_counter() - self._t
        self.times[self._name] = self.times.get(self._name, 0.0) + dt
        self.log(f"[{self._name}] {dt:.1f} s" + (f": {note}" if note else ""))


def _bar(items, desc, enabled):
    if not enabled:
        return items
    from tqdm import tqdm

    return tqdm(items, desc=desc, unit="task", leave=False)


def _pick_policy(manifest, task, want):
    kinds = ("student", "teacher") if want == "auto" else (want,)
    for k in kinds:
        if manifest.entries(k, task):
            return k, manifest.entries(k, task)[0]
    return None, None


def plot_reference_jerk(per_task: dict, path) -> dict:
    """PNG of the wrist jerk over time per task (mean over the references, 10-90 % band), translational and
    rotational, against the scripted demonstrations'. ``per_task``: task -> {"x": (M, T, 93), "fps": float,
    "demo_x": list of (T_k, 93), "demo_fps": float}. Returns the jerk summaries (RMS) per task."""
    import io

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from dsr.io_utils import atomic_write_bytes
    from dsr.prior.metrics import jerk_summary, wrist_jerk

    tasks = list(per_task)
    fig, axs = plt.subplots(len(tasks), 2, figsize=(11, 2.6 * len(tasks)), squeeze=False)
    summary = {}
    for row, task in zip(axs, tasks):
        d = per_task[task]
        demo = [jerk_summary(x[None], d["demo_fps"]) for x in d["demo_x"]]  # demonstrations differ in length
        summary[task] = {"prior": jerk_summary(d["x"], d["fps"]),
                         "demos": {k: float(np.mean([s[k] for s in demo])) for k in demo[0]}}
        for ax, k, unit, name in ((row[0], 0, "m/s$^3$", "translational"), (row[1], 1, "rad/s$^3$", "rotational")):
            rms_key = "trans_rms" if k == 0 else "rot_rms"
            j = wrist_jerk(d["x"], d["fps"])[k]
            t = (np.arange(j.shape[1]) + 1.5) / d["fps"]
            lo, hi = np.percentile(j, [10, 90], axis=0)
            ax.fill_between(t, lo, hi, color="tab:blue", alpha=0.2, lw=0)
            ax.plot(t, j.mean(0), color="tab:blue", lw=1.2,
                    label=f"prior references, mean (RMS {summary[task]['prior'][rms_key]:.1f})")
            for i, x in enumerate(d["demo_x"]):
                jd = wrist_jerk(x[None], d["demo_fps"])[k][0]
                ax.plot((np.arange(jd.size) + 1.5) / d["demo_fps"], jd, color="tab:gray", lw=0.6, alpha=0.6,
                        label=f"scripted demonstrations (RMS {summary[task]['demos'][rms_key]:.1f})" if i == 0 else None)
            ax.set_yscale("log")
            # the demonstrations' piecewise minimum-jerk segments have numerically zero jerk (1e-20 and below):
            # a floor keeps the axis on the scale where the curves differ
            ax.set_ylim(bottom=max(1e-3, 1e-5 * ax.get_ylim()[1]))
            ax.set_title(f"{task}: {name} wrist jerk", fontsize=9)
            ax.set_ylabel(unit)
            ax.legend(fontsize=7, loc="upper right")
        row[0].set_xlabel("time [s]"), row[1].set_xlabel("time [s]")
    fig.suptitle("Wrist jerk of the synthesized references (mean, 10-90 % band)", fontsize=11)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=90)
    plt.close(fig)
    atomic_write_bytes(path, buf.getvalue())
    return summary


def _camera():
    """The camera of dsr.evaluation.play.rollout_frames, so both halves of a video share the view."""
    import mujoco

    cam = mujoco.MjvCamera()
    cam.lookat[:] = (0.45, 0.0, 0.15)
    cam.distance, cam.azimuth, cam.elevation = 1.5, 135.0, -25.0
    opt = mujoco.MjvOption()
    opt.geomgroup[:] = 1
    opt.sitegroup[:] = 0
    return cam, opt


def reference_playback_frames(env, ref: dict, frames_t, width: int, height: int) -> list:
    """Renders a reference kinematically in the environment's scene: the arm at the IK solution of the reference
    wrist pose, the hand at the IK of the reference fingertips (wrist frame), the object at the reference pose.

    ``ref``: one instance's ReferenceBank rows (wrist_pos (T, 3), wrist_quat (T, 4), tips_wrist (T, 12),
    object_pos (T, 3), object_quat (T, 4)); ``frames_t``: the reference frame index of each output frame."""
    import mujoco

    T = ref["wrist_pos"].shape[0]
    q = np.array(env.q_start, dtype=np.float64)  # the environment's start IK warm start
    arm_q = np.empty((T, 7))
    for t in range(T):  # warm-started frame to frame: the IK follows the continuous branch
        res = env.arm.ik(np.ascontiguousarray(ref["wrist_pos"][t:t + 1]), np.ascontiguousarray(ref["wrist_quat"][t:t + 1]),
                         q[None])
        q = res.q[0]
        arm_q[t] = q
    hand_q, _ = env.hand.ik(np.ascontiguousarray(ref["tips_wrist"].reshape(T, 4, 3)))
    renderer = mujoco.Renderer(env.model, height, width)
    data = mujoco.MjData(env.model)
    cam, opt = _camera()
    lay = env.layout
    out = []
    for t in frames_t:
        t = min(int(t), T - 1)
        data.qpos[:] = env.qpos0
        data.qpos[lay.arm_qpos_adr] = arm_q[t]
        data.qpos[lay.hand_qpos_adr] = hand_q[t]
        data.qpos[lay.object_qpos_adr[:3]] = ref["object_pos"][t]
        data.qpos[lay.object_qpos_adr[3:]] = ref["object_quat"][t]
        mujoco.mj_forward(env.model, data)
        renderer.update_scene(data, cam, opt)
        out.append(renderer.render().copy())
    renderer.close()
    return out


def _label(frame: np.ndarray, text: str) -> np.ndarray:
    from PIL import Image, ImageDraw

    im = Image.fromarray(frame)
    d = ImageDraw.Draw(im)
    d.rectangle([0, 0, 8 + 6 * len(text), 14], fill=(0, 0, 0))
    d.text((4, 2), text, fill=(255, 255, 255))
    return np.asarray(im)


def render_side_by_side(task: str, bank: str, checkpoint, path, seed: int, width: int, height: int, profile: str,
                        max_episode_steps: int = 0, label: str = "") -> dict:
    """One episode of ``checkpoint`` (None: kinematic retargeting) on a reference of ``bank``, rendered next to
    the reference played back kinematically; writes ``path`` (mp4). Returns {frames, success, route, policy}."""
    import torch

    from dsr.evaluation.play import rollout_frames, write_mp4
    from dsr.rl.config import load_rl_config, rl_config_from_dict, rl_config_to_dict
    from dsr.rl.train import make_env

    refs = {"source": "bank", "bank": str(bank)}
    note = ""
    policy = None
    if checkpoint is not None:
        ck = torch.load(checkpoint, map_location="cpu", weights_only=False)
        d = dict(ck["dsr_config"])
    else:
        d = rl_config_to_dict(load_rl_config(profile, task=task, action="kinematic_retargeting", references=refs))
    d.update(num_envs=1, seed=int(seed))
    d["references"] = {**d["references"], **refs}
    if max_episode_steps:
        d["sim"] = {**d.get("sim", {}), "max_episode_steps": int(max_episode_steps)}
    cfg = rl_config_from_dict(d, "demo video")
    from dsr.rl.train import ACTOR_GROUPS

    student = checkpoint is not None and ck.get("dsr_kind") == "student"  # a student reads the 'student' group
    env, vec = make_env(cfg, groups=ACTOR_GROUPS + ("priv",) + (("student",) if student else ()))
    if checkpoint is not None:
        from dsr.evaluation.harness import load_policy

        try:
            policy = load_policy(checkpoint, vec)
        except (ValueError, KeyError, RuntimeError) as e:  # a policy kind load_policy cannot run here
            env.close()
            return {"frames": 0, "success": None, "policy": None,
                    "note": f"no video of {checkpoint}: load_policy failed ({type(e).__name__}: {e})"}
    ref = {k: getattr(env.refs, k)[0].copy() for k in ("wrist_pos", "wrist_quat", "tips_wrist", "object_pos",
                                                       "object_quat")}
    length = int(env.refs.length[0])
    steps = int(env.episode_length()[0]) - 1  # the last step resets the instance: stop before it
    torch.manual_seed(int(seed))
    sim_frames, infos = rollout_frames(env, vec, policy, steps, width=width, height=height)
    env.close()
    ref_frames = reference_playback_frames(env, {k: v[:length] for k, v in ref.items()}, range(1, steps + 1),
                                           width, height)
    left = f"simulated: {label or ('policy' if policy is not None else 'kinematic retargeting')}"
    frames = [np.concatenate([_label(a, left), _label(b, "reference (kinematic playback)")], axis=1)
              for a, b in zip(sim_frames, ref_frames)]
    write_mp4(frames, path, fps=1.0 / env.dt)
    err = [float(i["object_pos_err"][0]) for i in infos]
    return {"frames": len(frames), "policy": str(checkpoint) if checkpoint else None, "note": note,
            "object_pos_err_final_m": err[-1] if err else None}


def render_in_subprocess(jobs: dict, route: str, folder, progress: bool = True) -> dict:
    """Runs ``render_side_by_side`` for each job in a child process whose MUJOCO_GL is ``route``: MuJoCo picks
    its OpenGL platform when it is first imported, which in this process happened before the route was known.
    ``jobs``: task -> render_side_by_side keyword arguments. Returns task -> its result (``path`` None on failure,
    with the reason in ``note``)."""
    import subprocess
    import sys

    from dsr.io_utils import atomic_write_json

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    spec, result = folder / ".render_jobs.json", folder / ".render_results.json"
    atomic_write_json(spec, jobs)
    result.unlink(missing_ok=True)
    pkg_parent = str(Path(__file__).resolve().parents[1])
    env = {**os.environ, "MUJOCO_GL": route,
           "PYTHONPATH": os.pathsep.join([pkg_parent] + [p for p in os.environ.get("PYTHONPATH", "").split(os.pathsep) if p])}
    r = subprocess.run([sys.executable, "-m", "dsr.demo", str(spec), str(result)] + ([] if progress else ["--quiet"]),
                       env=env, capture_output=not progress, text=True)
    done = json.loads(result.read_text()) if result.is_file() else {}
    for task in jobs:
        if task not in done:
            why = (r.stderr or "").strip().splitlines()[-1:] if not progress else []
            done[task] = {"path": None, "frames": 0, "note": f"renderer process failed (exit {r.returncode}) "
                          + (why[0] if why else "")}
    spec.unlink(missing_ok=True)
    result.unlink(missing_ok=True)
    return done


def _render_main(argv) -> int:
    """``python -m dsr.demo JOBS.json RESULTS.json [--quiet]``: the child of render_in_subprocess."""
    from dsr.io_utils import atomic_write_json

    jobs = json.loads(Path(argv[0]).read_text())
    quiet = "--quiet" in argv
    done = {}
    items = list(jobs.items())
    for task, kw in _bar(items, "videos", not quiet):
        path = kw.pop("path")
        try:
            v = render_side_by_side(kw.pop("task"), kw.pop("bank"), kw.pop("checkpoint"), path, **kw)
            v["path"] = path if v["frames"] else None
        except Exception as e:  # one task's failure must not lose the others' videos
            v = {"path": None, "frames": 0, "note": f"{type(e).__name__}: {e}"}
        done[task] = v
        atomic_write_json(argv[1], done)
    return 0


def _write_config(cfg: DemoRunConfig, path, extra: dict) -> None:
    import yaml

    from dsr.io_utils import atomic_write_text

    d = {"demo": {k: (list(v) if isinstance(v, tuple) else v) for k, v in dataclasses.asdict(cfg).items()}, **extra}
    atomic_write_text(path, "# resolved `dsr demo` config, the shipped assets used and the evaluated RL configs\n"
                      + yaml.safe_dump(d, sort_keys=False))


def _print_table(rows, log) -> str:
    lines = [f"{'task':<13} {'method':<34} {'SR':>6} {'OTE [m]':>8} {'OOE [deg]':>9} {'episodes':>8}"]
    for r in rows:
        if r.get("result") is None:
            lines.append(f"{r['task']:<13} {r['method']:<34} {'-':>6} {'-':>8} {'-':>9} {'':>8}  {r['note']}")
        else:
            e = r["result"]
            lines.append(f"{r['task']:<13} {r['method']:<34} {100 * e.sr:5.1f}% {e.ote_m:8.3f} {e.ooe_deg:9.1f} "
                         f"{e.episodes:>8}" + (f"  ({e.diverged} diverged)" if e.diverged else ""))
    text = "\n".join(lines)
    log(text)
    return text


def _policy_sim(checkpoint, sim: dict | None) -> dict | None:
    """The sim overrides a shipped policy was trained with, under the demo's own ``sim`` (its randomization
    switch wins), so that kinematic retargeting is scored in the same simulator settings as the policy."""
    import torch

    from dsr.config_loader import deep_merge

    trained = torch.load(checkpoint, map_location="cpu", weights_only=False)["dsr_config"].get("sim", {}) or {}
    return deep_merge(trained, sim or {}) or None


def run_demo(cfg: DemoRunConfig | None = None, log=print, **overrides) -> dict:
    """Runs the demo (see the module docstring); returns {"results": [...], "timings": {...}, "out": Path}.
    Raises dsr.assets.AssetError when the shipped prior is missing or a shipped file is corrupt."""
    from dsr.assets import AssetError, load_manifest, verify
    from dsr.data.demos import TASK_NAMES
    from dsr.io_utils import atomic_write_json

    cfg = dataclasses.replace(cfg or DemoRunConfig(), **overrides)
    if cfg.num_envs < 1 or cfg.trials < 1:
        raise ValueError(f"num_envs, trials: expected >= 1, got {cfg.num_envs}, {cfg.trials}")
    if cfg.policy not in ("auto", "teacher", "student"):
        raise ValueError(f"policy: expected auto, teacher or student, got {cfg.policy!r}")
    if cfg.randomization not in ("off", "on"):
        raise ValueError(f"randomization: expected off or on, got {cfg.randomization!r}")
    tasks = tuple(cfg.tasks) or TASK_NAMES
    bad = [t for t in tasks if t not in TASK_NAMES]
    if bad:
        raise ValueError(f"tasks: unknown {bad}; known {list(TASK_NAMES)}")
    out = Path(cfg.out)
    stages = _Stages(log)
    t_all = time.perf_counter()
    load0 = os.getloadavg()

    stages.start("assets")
    manifest = load_manifest(cfg.assets or None)
    priors = manifest.entries("prior")
    if not priors:
        raise AssetError(f"{manifest.root / 'manifest.json'} lists no prior checkpoint; create it with "
                         "`dsr demo --retrain`")
    used = {"prior": verify(priors[0], manifest.root)}
    policies = {}
    for task in tasks:
        kind, entry = _pick_policy(manifest, task, cfg.policy)
        if entry is not None:
            policies[task] = (kind, verify(entry, manifest.root), entry)
    stages.end(f"{manifest.root}: prior {priors[0].file}; policies for "
               f"{', '.join(f'{t} ({k})' for t, (k, _, _) in policies.items()) or 'no task'}")

    stages.start("references")
    from dsr.prior.api import Prior
    from dsr.references.banks import generate_task_bank

    prior = Prior.load(used["prior"])
    known = set(prior.task_names.values())
    skipped = [t for t in tasks if t not in known]
    tasks = tuple(t for t in tasks if t in known)
    if not tasks:
        raise ValueError(f"the shipped prior was trained on {sorted(known)}, none of the requested tasks")
    banks = {}
    for i, task in enumerate(_bar(tasks, "references", cfg.progress)):
        banks[task] = generate_task_bank(used["prior"], out / "references" / f"{task}.npz", task, cfg.num_envs,
                                         seed=cfg.seed + 1000 * i)
    stages.end(f"{cfg.num_envs} references x {len(tasks)} tasks (HOI-{prior.method.upper()}, "
               f"{prior.cfg.sample.steps} {prior.cfg.sample.solver} steps)"
               + (f"; skipped {skipped}: not tasks of the prior" if skipped else ""))

    stages.start("plots")
    from dsr.data.demos import make_task_demos
    from dsr.data.features import from_features, to_features
    from dsr.data.plot import plot_trajectories
    from dsr.data.schema import TrajectoryMeta
    from dsr.prior.bank import load_bank

    jerk_in, plots = {}, []
    for task in _bar(tasks, "plots", cfg.progress):
        b = load_bank(banks[task])
        fps = float(b["fps"])
        meta = TrajectoryMeta(task_text=str(b["task_text"]), object_name=task, fps=fps, source="prior", synthetic=True)
        p = out / "plots" / f"references_{task}.png"
        plot_trajectories([from_features(x, meta) for x in b["features"][:6]], p,
                          title=f"{task}: synthesized references ({len(b['features'])} initial poses, first 6 shown)")
        plots.append(str(p))
        demos = make_task_demos(task, seed=cfg.seed)
        jerk_in[task] = {"x": b["features"], "fps": fps, "demo_x": [to_features(d) for d in demos],
                         "demo_fps": float(demos[0].meta.fps)}
    jerk = plot_reference_jerk(jerk_in, out / "plots" / "reference_jerk.png")
    plots.append(str(out / "plots" / "reference_jerk.png"))
    stages.end(f"{len(plots)} PNGs in {out / 'plots'}")

    from dsr.evaluation.harness import evaluate, write_tables

    rows, results = [], []
    sim = {"randomization": {"enabled": cfg.randomization == "on"}}
    if cfg.max_episode_steps:
        sim["max_episode_steps"] = cfg.max_episode_steps
    kr = {}
    sims = {task: _policy_sim(policies[task][1], sim) if task in policies else sim for task in tasks}
    stages.start("kinematic retargeting")
    for task in _bar(tasks, "kinematic retargeting", cfg.progress):
        refs = {"source": "bank", "bank": str(banks[task])}
        kr[task] = evaluate(task, "kinematic_retargeting", num_envs=cfg.num_envs, trials=cfg.trials, seeds=[cfg.seed],
                            references=refs, profile=cfg.profile, progress=False, sim=sims[task])
    stages.end(f"{sum(r.episodes for r in kr.values())} episodes")

    stages.start("policy")
    pol = {}
    for task in _bar([t for t in tasks if t in policies], "policy", cfg.progress):
        kind, path, entry = policies[task]
        refs = {"source": "bank", "bank": str(banks[task])}
        pol[task] = evaluate(None, None, checkpoint=path, num_envs=cfg.num_envs, trials=cfg.trials, seeds=[cfg.seed],
                             references=refs, progress=False, label=f"DexSynRefine {kind}", sim=sims[task])
    stages.end(f"{sum(r.episodes for r in pol.values())} episodes" if pol else "no shipped policy for these tasks")
    for task in tasks:
        rows.append({"task": task, "method": "kinematic retargeting", "result": kr[task]})
        results.append(kr[task])
        if task in pol:
            rows.append({"task": task, "method": pol[task].label + f" ({pol[task].method})", "result": pol[task]})
            results.append(pol[task])
        else:
            rows.append({"task": task, "method": "DexSynRefine", "result": None,
                         "note": "no shipped policy for this task: kinematic retargeting only"})

    stages.start("videos")
    videos, video_note = {}, ""
    if cfg.video:
        from dsr.evaluation.play import render_available

        ok, route = render_available()
        if ok:
            video_note = f"rendered offscreen with MUJOCO_GL={route}"
            jobs = {}
            for task in tasks:
                jobs[task] = {"task": task, "bank": str(banks[task]),
                              "checkpoint": str(policies[task][1]) if task in policies else None,
                              "path": str(out / "videos" / f"{task}.mp4"), "seed": cfg.seed, "width": cfg.width,
                              "height": cfg.height, "profile": cfg.profile,
                              "max_episode_steps": cfg.max_episode_steps,
                              "label": f"DexSynRefine {policies[task][0]}" if task in policies
                              else "kinematic retargeting"}
            videos = render_in_subprocess(jobs, route, out / "videos", cfg.progress)
            failed = [t for t, v in videos.items() if not v.get("path")]
            if failed:
                video_note += f"; no video for {', '.join(failed)} (see results.json: videos)"
        else:
            video_note = f"no video: no offscreen OpenGL context works ({route}); plots only"
    else:
        video_note = "no video: disabled (--no-video)"
    stages.end(video_note)

    log("")
    log(f"Results ({cfg.num_envs} environments x {cfg.trials} trial(s), seed {cfg.seed}; SR: success rate, OTE/OOE: "
        "object translation/orientation error to the reference, averaged over each episode):")
    table = _print_table(rows, log)
    md = write_tables(results, out / "results.md", out / "results.csv",
                      title=f"dsr demo: {cfg.num_envs} environments x {cfg.trials} trial(s), seed {cfg.seed}")
    total = time.perf_counter() - t_all
    timings = {"stages_s": stages.times, "total_s": total, "loadavg_start": list(load0),
               "loadavg_end": list(os.getloadavg()), "cpu_count": os.cpu_count()}
    atomic_write_json(out / "timings.json", timings)
    atomic_write_json(out / "results.json", {
        "results": [r.to_json() for r in results], "table": table, "jerk": jerk, "videos": videos,
        "video_note": video_note, "plots": plots, "skipped_tasks": skipped,
        "tasks_without_policy": [t for t in tasks if t not in pol]})
    extra = {"assets": {"root": str(manifest.root), "prior": dataclasses.asdict(priors[0]),
                        "policies": {t: dataclasses.asdict(e) for t, (_, _, e) in policies.items()}},
             "evaluated_rl_configs": _eval_configs(tasks, banks, policies, cfg, sims)}
    _write_config(cfg, out / "config.yaml", extra)
    log(f"{video_note}")
    log(f"wrote {out}/: results.md|json|csv, plots/ ({len(plots)} PNGs), "
        f"videos/ ({sum(1 for v in videos.values() if v.get('path'))} mp4), config.yaml, timings.json")
    log("stage times: " + ", ".join(f"{k} {v:.1f} s" for k, v in stages.times.items())
        + f"; total {total:.1f} s (load average {load0[0]:.1f} at start, {os.cpu_count()} CPUs)")
    del md
    return {"results": results, "rows": rows, "timings": timings, "out": out, "videos": videos,
            "video_note": video_note, "plots": plots}


def _eval_configs(tasks, banks, policies, cfg, sims: dict) -> dict:
    """The RL configs the evaluations ran with: the references section pointing at the demo's banks, and the
    ``sim`` section with the demo's overrides (``sims``: task -> the overrides both methods ran with) laid on."""
    import torch

    from dsr.config_loader import deep_merge
    from dsr.rl.config import load_rl_config, rl_config_to_dict

    out = {}
    for task in tasks:
        refs = {"source": "bank", "bank": str(banks[task])}
        d = {"kinematic_retargeting": rl_config_to_dict(load_rl_config(cfg.profile, task=task,
                                                                       action="kinematic_retargeting",
                                                                       num_envs=cfg.num_envs, seed=cfg.seed,
                                                                       references=refs))}
        if task in policies:
            ck = torch.load(policies[task][1], map_location="cpu", weights_only=False)
            p = dict(ck["dsr_config"])
            p.update(num_envs=cfg.num_envs, seed=cfg.seed)
            p["references"] = {**p["references"], **refs}
            d[policies[task][0]] = p
        for c in d.values():
            c["sim"] = deep_merge(c.get("sim") or {}, sims[task] or {})
        out[task] = d
    return out



if __name__ == "__main__":
    import sys

    sys.exit(_render_main(sys.argv[1:]))
