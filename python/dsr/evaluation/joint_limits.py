"""App. F, joint-limit compliance: the arm's joints under kinematic retargeting and under a trained policy,
rolled out on the same references, against the Franka Panda limits (``dsr rl joint-limits``).

Both methods run the policy's environment (its config, randomization off by default) on ``episodes``
instances, one episode each: instance i's first reference and initial pose come from the config's sampler and
seed, so that both methods see the same ones (checked). Kinematic retargeting is the ``kinematic_retargeting``
action representation, the reference through the quintic interpolator and the damped least-squares arm IK with
no policy (``dsr rl eval --baseline kinematic_retargeting``); the policy acts with its mean action. Episodes are
run by ``dsr.evaluation.harness.run_episodes``; ``ArmJointRecorder`` is its per-step ``monitor``.

Signals, per episode:
- commanded joint targets ``q_cmd`` at the physics rate, 120 Hz (``policy_dt / substeps``): the position
  actuators' controls, one per physics step, which is the rate at which the simulator commands joint targets
  (the policy acts at 20 Hz; the quintic interpolation and the IK fill in the 6 physics steps between). The
  episode's initial pose leads, so that the first command's velocity is taken from rest. Velocity,
  acceleration and jerk are the first, second and third finite differences at 120 Hz.
- the measured joint state at the policy rate, 20 Hz: the simulator's qpos and qvel at the start of each
  policy step (an episode's state after its last step is not observable: the environment resets it in the
  same step).

Near a limit: a position within ``POSITION_BAND`` (5 %) of the joint's range from either limit; a velocity,
acceleration or jerk above ``DERIVATIVE_FRACTION`` (90 %) of its limit. Both are the limit usage
u = |x - mid| / half_range >= 0.9 (mid and half_range of [q_min, q_max], or of [-limit, limit]); the reported
max/limit is max u (for a derivative max |x| / limit; for a position 1 = at a limit). The limits are the robot
description's (``dsr.robot.description.load_description().arm``: the Franka Panda values).
"""
from __future__ import annotations

import argparse
import io
from dataclasses import dataclass
from pathlib import Path

import numpy as np

__all__ = ["POSITION_BAND", "DERIVATIVE_FRACTION", "ArmLimits", "ArmJointRecorder", "EpisodeTrace",
           "finite_differences", "limit_usage", "near_limit_counts", "episode_signals", "limit_report",
           "representative_episode", "resolve_checkpoint", "rollout_arm_joints", "joint_limits",
           "plot_joint_limits", "write_markdown", "register"]

POSITION_BAND = 0.05  #: fraction of a joint's range from a limit that counts as near it
DERIVATIVE_FRACTION = 0.9  #: fraction of a velocity/acceleration/jerk limit above which a frame is near it
QUANTITIES = ("position", "velocity", "acceleration", "jerk")
METHODS = ("kinematic_retargeting", "policy")
VELOCITY_AXIS_LIMITS = 3.0  #: the figure's velocity axes end at this many times the joint's velocity limit

CLI_DESCRIPTION = """\
Rolls out the run's policy and kinematic retargeting (the reference through the IK, no policy) on the same
references and initial poses (one episode per environment, randomization off by default) and compares the arm's
7 joints with the Franka Panda limits of the robot description. Commanded joint targets are taken at the rate
the simulator commands them, one per physics step (policy_dt / substeps: 120 Hz in the shipped configs), and
velocity, acceleration and jerk are their finite differences at that rate; the measured qpos/qvel at the
policy rate (20 Hz). Near a limit: a position within 5 % of the joint's range from a limit, a velocity,
acceleration or jerk above 90 % of its limit.

Writes PREFIX.png (per joint: position and velocity over one representative episode, both methods, limits
dashed), PREFIX.json and PREFIX.md (per joint and method: frames near each limit, max |x| / limit)."""


@dataclass(frozen=True)
class ArmLimits:
    """The arm's limits, (7,) arrays: q_min, q_max [rad], dq_max [rad/s], ddq_max [rad/s^2], dddq_max [rad/s^3]."""

    names: tuple
    q_min: np.ndarray
    q_max: np.ndarray
    dq_max: np.ndarray
    ddq_max: np.ndarray
    dddq_max: np.ndarray

    @classmethod
    def from_description(cls, desc=None) -> "ArmLimits":
        """The robot description's arm limits (None: the shipped description, the Franka Panda's)."""
        from dsr.robot.description import load_description

        arm = (load_description() if desc is None else desc).arm
        return cls(tuple(arm.joint_names), arm.q_min, arm.q_max, arm.dq_max, arm.ddq_max, arm.dddq_max)

    def bounds(self, quantity: str) -> tuple[np.ndarray, np.ndarray]:
        """(lo (7,), hi (7,)) of a quantity: the position range, or [-limit, limit] for a derivative."""
        if quantity == "position":
            return self.q_min, self.q_max
        lim = {"velocity": self.dq_max, "acceleration": self.ddq_max, "jerk": self.dddq_max}[quantity]
        return -lim, lim


def finite_differences(q: np.ndarray, dt: float, order: int = 3) -> list[np.ndarray]:
    """q (T, J) sampled every dt [s] -> [v (T-1, J), a (T-2, J), j (T-3, J)] (the first ``order`` of them):
    the n-th forward difference / dt^n. Sample k of the n-th derivative sits at time (k + n / 2) dt, where it is
    the exact derivative to O(dt^2)."""
    q = np.asarray(q, dtype=np.float64)
    return [np.diff(q, n=n, axis=0) / dt ** n for n in range(1, order + 1)]


def limit_usage(x: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """x (T, J) -> (T, J) |x - mid| / half_range of [lo, hi] (J,): 0 at the middle, 1 at a limit, > 1 beyond."""
    mid, half = (np.asarray(hi) + np.asarray(lo)) / 2.0, (np.asarray(hi) - np.asarray(lo)) / 2.0
    return np.abs(np.asarray(x, dtype=np.float64) - mid) / half


def near_limit_counts(x: np.ndarray, lo: np.ndarray, hi: np.ndarray, near: float) -> dict:
    """x (T, J) against [lo, hi] (J,): {frames: T, near (J,): frames with usage >= ``near`` (at, near or beyond
    a limit), over (J,): frames beyond a limit, max_usage (J,): max usage (NaN for T = 0)}.
    Position within 5 % of the range from a limit: near = 1 - 2 * 0.05; a derivative above 90 %: near = 0.9."""
    u = limit_usage(x, lo, hi)
    j = u.shape[1]
    return {"frames": int(u.shape[0]), "near": (u >= near).sum(axis=0).astype(np.int64),
            "over": (u > 1.0).sum(axis=0).astype(np.int64),
            "max_usage": u.max(axis=0) if u.shape[0] else np.full(j, np.nan)}


def _near_threshold(quantity: str) -> float:
    return 1.0 - 2.0 * POSITION_BAND if quantity == "position" else DERIVATIVE_FRACTION


@dataclass
class EpisodeTrace:
    """One episode's arm joints: q_cmd (1 + S T, 7) [rad] the initial pose then the commanded targets of every
    physics step, q (T, 7) [rad] and dq (T, 7) [rad/s] measured at the start of each of the T policy steps."""

    q_cmd: np.ndarray
    q: np.ndarray
    dq: np.ndarray
    success: bool
    diverged: bool
    reference: bytes  #: dsr.evaluation.harness's reference identity (object and wrist paths), to pair the methods


class ArmJointRecorder:
    """The ``monitor`` of ``run_episodes`` that records every instance's first episode (an EpisodeTrace).

    Called before each policy step, it reads the state the previous step left (the controls it commanded,
    vec_env.last_info, the new qpos/qvel); ``finish()`` reads the last step's after the rollout. An instance's
    later episodes (a diverged first one is re-run with another reference) are not recorded.
    """

    def __init__(self, env, vec_env):
        self.env, self.vec_env = env, vec_env
        lay = env.layout
        self._act = np.asarray(lay.actuator_ids[:7], dtype=np.int64)
        self._qpos, self._qvel = np.asarray(lay.arm_qpos_adr), np.asarray(lay.arm_qvel_adr)
        n = env.num_envs
        self._cmd = [[] for _ in range(n)]
        self._q = [[] for _ in range(n)]
        self._dq = [[] for _ in range(n)]
        self._open = np.ones(n, dtype=bool)
        self._success = np.zeros(n, dtype=bool)
        self._diverged = np.zeros(n, dtype=bool)
        self._refs: list[bytes] = []
        self._steps = 0

    def _state(self) -> tuple[np.ndarray, np.ndarray]:
        """(q (N, 7), dq (N, 7)) of the backend's current state."""
        return (self.env.backend.qpos()[:, self._qpos].copy(), self.env.backend.qvel()[:, self._qvel].copy())

    def _close_step(self) -> np.ndarray:
        """Appends the last step's commanded targets to the open episodes and closes the ended ones; returns the
        (N,) mask of episodes still open."""
        info = self.vec_env.last_info
        ended = np.asarray(info["time_outs"]) | np.asarray(info["terminated"]) | np.asarray(info["diverged"])
        ctrl = self.env.ctrl[:, :, self._act]  # (N, S, 7): this step's targets, one per physics step
        for i in np.flatnonzero(self._open):
            self._cmd[i].append(ctrl[i].copy())
            if ended[i]:
                self._open[i] = False
                self._success[i], self._diverged[i] = bool(info["success"][i]), bool(info["diverged"][i])
        return self._open

    def __call__(self, obs=None) -> None:
        q, dq = self._state()
        if self._steps == 0:
            from dsr.evaluation.harness import _reference_key

            self._refs = [_reference_key(self.env, i) for i in range(self.env.num_envs)]
            self._cmd = [[q[i][None]] for i in range(self.env.num_envs)]  # the command stream starts at the pose
            still = self._open
        else:
            still = self._close_step()
        for i in np.flatnonzero(still):  # a closed episode's state was reset in the same step
            self._q[i].append(q[i])
            self._dq[i].append(dq[i])
        self._steps += 1

    def finish(self) -> list[EpisodeTrace]:
        """The first episode of every instance; raises RuntimeError if one did not end."""
        if self._steps and self._open.any():
            self._close_step()
        if self._open.any():
            raise RuntimeError(f"joint limits: {int(self._open.sum())} episodes did not end")
        return [EpisodeTrace(np.concatenate(self._cmd[i]), np.array(self._q[i]), np.array(self._dq[i]),
                             bool(self._success[i]), bool(self._diverged[i]), self._refs[i])
                for i in range(self.env.num_envs)]


def episode_signals(tr: EpisodeTrace, dt_cmd: float) -> dict:
    """{"commanded": {quantity: (T_n, 7)}, "measured": {"position": q, "velocity": dq}} of one episode, the
    commanded derivatives by finite differences at dt_cmd [s]."""
    v, a, j = finite_differences(tr.q_cmd, dt_cmd)
    return {"commanded": {"position": tr.q_cmd, "velocity": v, "acceleration": a, "jerk": j},
            "measured": {"position": tr.q, "velocity": tr.dq}}


def limit_report(traces: list[EpisodeTrace], limits: ArmLimits, dt_cmd: float) -> dict:
    """{signal: {quantity: {joint name: {frames, near, fraction, over, max_usage}}}} over the episodes that did
    not diverge (counts summed over episodes; no difference spans two episodes; NaN fraction and max_usage
    without frames)."""
    acc: dict = {}
    for tr in traces:
        if tr.diverged:
            continue
        for sig, qs in episode_signals(tr, dt_cmd).items():
            for qty, x in qs.items():
                lo, hi = limits.bounds(qty)
                c = near_limit_counts(x, lo, hi, _near_threshold(qty))
                a = acc.setdefault(sig, {}).setdefault(qty, {"frames": 0, "near": np.zeros(7, np.int64),
                                                             "over": np.zeros(7, np.int64),
                                                             "max_usage": np.full(7, np.nan)})
                a["frames"] += c["frames"]
                a["near"] += c["near"]
                a["over"] += c["over"]
                a["max_usage"] = np.fmax(a["max_usage"], c["max_usage"])  # fmax: NaN only where both are
    return {sig: {qty: {name: {"frames": a["frames"], "near": int(a["near"][k]),
                               "fraction": float(a["near"][k] / a["frames"]) if a["frames"] else float("nan"),
                               "over": int(a["over"][k]), "max_usage": float(a["max_usage"][k])}
                        for k, name in enumerate(limits.names)}
                  for qty, a in qs.items()}
            for sig, qs in acc.items()}


def representative_episode(traces: dict, limits: ArmLimits) -> int:
    """The episode whose kinematic-retargeting commanded positions spend the median number of frames near a
    limit (summed over joints; the lower median, then the lowest index), among those that diverged in neither
    method: neither the best nor the worst case."""
    kr, pol = traces["kinematic_retargeting"], traces["policy"]
    ok = [i for i in range(len(kr)) if not kr[i].diverged and not pol[i].diverged]
    if not ok:
        raise RuntimeError("joint limits: every episode diverged in one of the methods")
    lo, hi = limits.bounds("position")
    count = {i: int(near_limit_counts(kr[i].q_cmd, lo, hi, _near_threshold("position"))["near"].sum()) for i in ok}
    order = sorted(ok, key=lambda i: (count[i], i))
    return order[(len(order) - 1) // 2]


def resolve_checkpoint(run) -> Path:
    """A run folder's last checkpoint, or the .pt file itself; ValueError if there is none."""
    from dsr.rl.train import latest_checkpoint

    p = Path(run)
    ckpt = latest_checkpoint(p) if p.is_dir() else p
    if ckpt is None or not ckpt.is_file():
        raise ValueError(f"joint-limits: {run}: no checkpoint (expected a teacher run folder with model_*.pt, or "
                         "a .pt file)")
    return ckpt


def _configs(ck: dict, checkpoint, task: str | None, episodes: int, seed: int, threads: int,
             references: dict | None, randomization: bool) -> dict:
    """{method: the RlConfig dict of its environment}: the checkpoint's, with N = episodes, the seed, the threads,
    ``references`` merged in, the evaluation's sim overrides; kinematic retargeting's only changes the action."""
    from dsr.config_loader import deep_merge
    from dsr.evaluation.harness import _eval_sim_overrides

    if "dsr_config" not in ck:
        raise ValueError(f"joint-limits: {checkpoint}: not a dsr teacher checkpoint (no 'dsr_config')")
    d = dict(ck["dsr_config"])
    if task is not None and task != d["task"]:
        raise ValueError(f"--task: {checkpoint} is a {d['task']!r} policy, not {task!r} (give the task it was "
                         "trained on, or leave --task out)")
    d.update(num_envs=int(episodes), seed=int(seed), threads=int(threads))
    if references:
        d["references"] = {**d["references"], **references}
    d["sim"] = _eval_sim_overrides(d.get("sim", {}), None if randomization else {"randomization": {"enabled": False}})
    kr = {**d, "action": "kinematic_retargeting", "device_env": "off",
          "sim": deep_merge(d["sim"], {"action": {"representation": "kinematic_retargeting"}})}
    return {"kinematic_retargeting": kr, "policy": d}


def rollout_arm_joints(cfg_dict: dict, checkpoint=None,
                       student: bool = False) -> tuple[list[EpisodeTrace], float, float]:
    """One episode per instance of the config's environment, by the checkpoint's policy (None: zero actions):
    (the EpisodeTraces in instance order, the commanding interval dt_cmd = policy_dt / substeps [s], policy_dt
    [s])."""
    import torch

    from dsr.evaluation.harness import load_policy, run_episodes
    from dsr.rl.config import rl_config_from_dict
    from dsr.rl.train import ACTOR_GROUPS, make_env

    cfg = rl_config_from_dict(cfg_dict, "joint-limits")
    groups = ACTOR_GROUPS + ("priv",) + (("student",) if student else ())
    env, vec = make_env(cfg, run_dir=Path(checkpoint).parent if checkpoint else None, groups=groups)
    try:
        torch.manual_seed(cfg.seed)
        policy = load_policy(checkpoint, vec) if checkpoint is not None else None
        rec = ArmJointRecorder(env, vec)
        run_episodes(env, vec, policy, trials=1, monitor=rec)
        return rec.finish(), env.dt / env.substeps, env.dt
    finally:
        env.close()


def joint_limits(run, out, task: str | None = None, data: str | None = None, episodes: int = 10, seed: int = 0,
                 threads: int = 1, randomization: bool = False, plot_episode: int | None = None) -> dict:
    """Rolls out kinematic retargeting and the run's policy on the same ``episodes`` references and writes
    OUT.png (the App. F figure: episode ``plot_episode``, default ``representative_episode``), OUT.json and
    OUT.md; returns the JSON's content.

    Raises ValueError for a run without a checkpoint, a task other than the checkpoint's, episodes or threads
    < 1, a plot episode outside [0, episodes), or a --data path that is not a folder."""
    import torch

    from dsr.sim.config import ACTION_NAMES
    from dsr.io_utils import atomic_write_json

    for flag, value in (("episodes", episodes), ("threads", threads)):
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
            raise ValueError(f"--{flag}: expected an integer >= 1, got {value!r}")
    if plot_episode is not None and not 0 <= plot_episode < episodes:
        raise ValueError(f"--plot-episode: expected an episode in [0, {episodes}), got {plot_episode}")
    if data is not None and not Path(data).is_dir():
        raise ValueError(f"--data: expected a folder of .npz trajectories or shards, got {data!r}")
    ckpt = resolve_checkpoint(run)
    ck = torch.load(ckpt, map_location="cpu", weights_only=False)
    refs = {"source": "data", "data": str(data)} if data is not None else None
    cfgs = _configs(ck, ckpt, task, episodes, seed, threads, refs, randomization)
    student = ck.get("dsr_kind") == "student"
    policy_name = "Student" if student else ACTION_NAMES.get(cfgs["policy"]["action"], cfgs["policy"]["action"])
    del ck
    torch.set_num_threads(threads)
    traces, dts = {}, {}
    for method in METHODS:
        traces[method], *dts[method] = rollout_arm_joints(cfgs[method], ckpt if method == "policy" else None,
                                                         student=student and method == "policy")
    pairs = [a.reference == b.reference for a, b in zip(traces["kinematic_retargeting"], traces["policy"])]
    if not all(pairs):
        raise RuntimeError(f"joint limits: episodes {[i for i, p in enumerate(pairs) if not p]} ran different "
                           "references under the two methods")
    dt_cmd, dt_policy = dts["policy"]  # the same physics config for both
    limits = ArmLimits.from_description()
    rep = representative_episode(traces, limits) if plot_episode is None else int(plot_episode)
    names = {"kinematic_retargeting": ACTION_NAMES["kinematic_retargeting"], "policy": f"Policy ({policy_name})"}
    result = {
        "checkpoint": str(ckpt), "task": cfgs["policy"]["task"], "episodes": int(episodes), "seed": int(seed),
        # without randomization an episode is a function of its reference: this is the sample size
        "distinct_references": len({t.reference for t in traces["policy"]}),
        "randomization": "config" if randomization else "off", "references": cfgs["policy"]["references"],
        "rates_hz": {"commanded": 1.0 / dt_cmd, "measured": 1.0 / dt_policy},
        "near": {"position_band_of_range": POSITION_BAND, "derivative_fraction_of_limit": DERIVATIVE_FRACTION},
        "limits": {k: getattr(limits, k).tolist() for k in ("q_min", "q_max", "dq_max", "ddq_max", "dddq_max")},
        "joint_names": list(limits.names), "plotted_episode": rep,
        "methods": {m: {"name": names[m], "success": [t.success for t in traces[m]],
                        "diverged": [t.diverged for t in traces[m]],
                        "policy_steps": [int(t.q.shape[0]) for t in traces[m]],
                        **limit_report(traces[m], limits, dt_cmd)} for m in METHODS},
    }
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_json(out.with_suffix(".json"), result)
    write_markdown(result, out.with_suffix(".md"), figure=out.with_suffix(".png").name)
    plot_joint_limits({m: traces[m][rep] for m in METHODS}, names, limits, dt_cmd, dt_policy, out.with_suffix(".png"),
                      title=f"{result['task']}, episode {rep} of {episodes} (seed {seed})")
    return result


def _cell(j: dict) -> str:
    return "-" if not j["frames"] else f"{j['near']} ({100 * j['fraction']:.1f} %)"


def _ratio(j: dict) -> str:
    return "-" if not np.isfinite(j["max_usage"]) else f"{j['max_usage']:.2f}"


def write_markdown(result: dict, path, figure: str = "") -> str:
    """The per-joint, per-method tables of a ``joint_limits`` result (one per signal) as markdown."""
    from dsr.io_utils import atomic_write_text

    rates = result["rates_hz"]
    methods = result["methods"]
    sr = ", ".join(f"{m['name']} {sum(m['success'])}/{len(m['success'])}"
                   + (f" ({sum(m['diverged'])} diverged, left out)" if any(m["diverged"]) else "")
                   for m in methods.values())
    lines = [f"# Joint limits: {result['task']}", "",
             f"`{result['checkpoint']}`; {result['episodes']} episodes (one per environment, seed {result['seed']}, "
             f"randomization {result['randomization']}, {result['distinct_references']} distinct references), the "
             "same references and initial poses for both methods. "
             f"Success: {sr}." + (f" Figure: `{figure}` (episode {result['plotted_episode']})." if figure else ""),
             "",
             f"Franka Panda limits (the robot description). Near a limit: a position within "
             f"{100 * result['near']['position_band_of_range']:.0f} % of the joint's range from a limit; a velocity, "
             f"acceleration or jerk above {100 * result['near']['derivative_fraction_of_limit']:.0f} % of its limit. "
             "Cells: frames near (% of the frames). max/lim: max |x| / limit; for positions max |q - mid| / half "
             "range (1 = at a limit)."]
    heads = {"commanded": (f"Commanded joint targets, {rates['commanded']:.0f} Hz (the position actuators' "
                           "controls, one per physics step; derivatives by finite differences at "
                           f"{rates['commanded']:.0f} Hz)", QUANTITIES),
             "measured": (f"Measured joint state, {rates['measured']:.0f} Hz (the simulator's qpos and qvel at the "
                          "start of each policy step)", ("position", "velocity"))}
    abbrev = {"position": "pos", "velocity": "vel", "acceleration": "acc", "jerk": "jerk"}
    for sig, (head, qtys) in heads.items():
        if not any(sig in m for m in methods.values()):
            continue
        some = next(m for m in methods.values() if sig in m)
        frames = ", ".join(f"{abbrev[q]} {next(iter(some[sig][q].values()))['frames']}" for q in qtys)
        lines += ["", f"## {head}", "", f"Frames per method: {frames}.", "",
                  "| joint | method | " + " | ".join(f"{abbrev[q]} near | {abbrev[q]} max/lim" for q in qtys) + " |",
                  "|---|---|" + "---:|---:|" * len(qtys)]
        for name in result["joint_names"]:
            for m in methods.values():
                if sig not in m:
                    continue
                cells = []
                for q in qtys:
                    cells += [_cell(m[sig][q][name]), _ratio(m[sig][q][name])]
                lines.append(f"| {name} | {m['name']} | " + " | ".join(cells) + " |")
    md = "\n".join(lines) + "\n"
    atomic_write_text(path, md)
    return md


def plot_joint_limits(traces: dict, names: dict, limits: ArmLimits, dt_cmd: float, dt_policy: float, out,
                      title: str = "") -> Path:
    """One PNG, 7 rows (joints) x 2 columns (position [rad], velocity [rad/s]) over time [s]: per method (traces:
    {method: EpisodeTrace} of one episode) the commanded targets (solid; velocity by finite differences) and the
    measured state (dotted, 20 Hz), the limits (dashed) and the near-limit thresholds (dotted grey)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from dsr.io_utils import atomic_write_bytes

    colors = {"kinematic_retargeting": "tab:red", "policy": "tab:blue"}
    fig, axes = plt.subplots(7, 2, figsize=(12, 15), sharex=True)
    peak = np.zeros(7)  # the largest |velocity| shown, so that no trace leaves its axis
    for m, tr in traces.items():
        sig = episode_signals(tr, dt_cmd)
        v_cmd = sig["commanded"]["velocity"]
        peak = np.maximum(peak, np.abs(np.concatenate([v_cmd, tr.dq])).max(axis=0, initial=0.0))
        t_cmd = np.arange(tr.q_cmd.shape[0]) * dt_cmd
        t_vel = (np.arange(v_cmd.shape[0]) + 0.5) * dt_cmd  # a difference sits between its two samples
        t_meas = np.arange(tr.q.shape[0]) * dt_policy
        for k in range(7):
            axes[k, 0].plot(t_cmd, tr.q_cmd[:, k], color=colors[m], lw=1.2, label=f"{names[m]}, commanded")
            axes[k, 0].plot(t_meas, tr.q[:, k], color=colors[m], lw=0.8, ls=":", label=f"{names[m]}, measured")
            axes[k, 1].plot(t_vel, v_cmd[:, k], color=colors[m], lw=1.2)
            axes[k, 1].plot(t_meas, tr.dq[:, k], color=colors[m], lw=0.8, ls=":")
    band = POSITION_BAND * (limits.q_max - limits.q_min)
    for k in range(7):
        ax_q, ax_v = axes[k]
        for y in (limits.q_min[k], limits.q_max[k]):
            ax_q.axhline(y, color="k", ls="--", lw=0.9)
        for y in (limits.q_min[k] + band[k], limits.q_max[k] - band[k]):
            ax_q.axhline(y, color="0.6", ls=":", lw=0.8)
        ax_q.set_ylim(limits.q_min[k] - 2 * band[k], limits.q_max[k] + 2 * band[k])
        v = limits.dq_max[k]
        for s in (-1, 1):
            ax_v.axhline(s * v, color="k", ls="--", lw=0.9)
            ax_v.axhline(s * DERIVATIVE_FRACTION * v, color="0.6", ls=":", lw=0.8)
        # an IK jump of a whole joint in one physics step is a velocity spike tens of limits high: the axis stops at
        # VELOCITY_AXIS_LIMITS x the limit, so the rest stays readable, and says how high the peak went
        ax_v.set_ylim(-min(max(1.15 * v, 1.05 * peak[k]), VELOCITY_AXIS_LIMITS * v),
                      min(max(1.15 * v, 1.05 * peak[k]), VELOCITY_AXIS_LIMITS * v))
        if peak[k] > VELOCITY_AXIS_LIMITS * v:
            ax_v.text(0.99, 0.96, f"peak {peak[k] / v:.1f} x the limit (off the axis)", transform=ax_v.transAxes,
                      ha="right", va="top", fontsize=7)
        ax_q.set_ylabel(f"{limits.names[k]}\nq [rad]")
        ax_v.set_ylabel("dq [rad/s]")
        for a in (ax_q, ax_v):
            a.grid(alpha=0.3)
    axes[0, 0].set_title("position (limits dashed, 5 % of the range dotted)")
    axes[0, 1].set_title(f"velocity (limits dashed, {100 * DERIVATIVE_FRACTION:.0f} % dotted)")
    axes[-1, 0].set_xlabel("time [s]")
    axes[-1, 1].set_xlabel("time [s]")
    if title:
        fig.suptitle(title, y=0.995, fontsize=11)
    handles, labels = axes[0, 0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="upper center", ncol=2, fontsize=9, bbox_to_anchor=(0.5, 0.98))
    fig.tight_layout(rect=(0, 0, 1, 0.955))
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100)
    plt.close(fig)
    return atomic_write_bytes(out, buf.getvalue())


def _command(args) -> int:
    out = Path(args.out) if args.out else resolve_checkpoint(args.run).parent / "joint_limits"
    res = joint_limits(args.run, out, task=args.task, data=args.data, episodes=args.episodes, seed=args.seed,
                       threads=args.threads, randomization=args.randomization == "config",
                       plot_episode=args.plot_episode)
    for m in res["methods"].values():
        pos = m["commanded"]["position"]
        near = sum(j["near"] for j in pos.values())
        frames = sum(j["frames"] for j in pos.values())
        print(f"{m['name']:<34} commanded positions near a limit: {near}/{frames} joint-frames; "
              f"success {sum(m['success'])}/{len(m['success'])}")
    print(f"wrote {out.with_suffix('.png')}, .json and .md")
    return 0


def register(sub) -> None:
    """Adds ``joint-limits`` to the ``dsr rl`` subcommands."""
    from dsr.tasks.registry import task_names

    p = sub.add_parser("joint-limits", help="App. F: the arm's joints against the Franka limits, kinematic "
                                            "retargeting vs the policy on the same references (PNG, JSON, md)",
                       description=CLI_DESCRIPTION, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("run", help="teacher run folder (its last model_*.pt) or checkpoint")
    p.add_argument("--task", choices=task_names(), default=None, help="a check: the checkpoint's task (default: it)")
    p.add_argument("--data", default=None, metavar="FOLDER",
                   help="references from this folder's demonstrations (default: the run's own reference source)")
    p.add_argument("--episodes", type=int, default=10, help="episodes per method, one per environment (default 10)")
    p.add_argument("--seed", type=int, default=0, help="seeds the references drawn and the initial poses (default 0)")
    p.add_argument("--threads", type=int, default=1, help="physics and torch threads (default 1)")
    p.add_argument("--randomization", choices=("off", "config"), default="off",
                   help="domain randomization: off (default) or as the run's config")
    p.add_argument("--plot-episode", type=int, default=None, metavar="K",
                   help="the episode of the figure (default: the one whose kinematic retargeting spends the median "
                        "number of frames near a position limit)")
    p.add_argument("--out", default=None, metavar="PREFIX",
                   help="writes PREFIX.png, PREFIX.json, PREFIX.md (default RUN/joint_limits)")
    p.set_defaults(func=_command)
