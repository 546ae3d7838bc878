"""Typed config of a teacher PPO run (``configs/rl/<profile>.yaml``), validated on load.

Every key is optional (a profile may inherit another's with ``base:``, dsr.config_loader); unknown keys, wrong
types and out-of-range values raise ``RlConfigError`` naming the key.
The environment is the action representation's sim config (``configs/sim/<action>.yaml``, or ``default.yaml``
for ``task_residual``) with ``sim`` overrides on top; ``num_envs``, ``seed``, ``task`` and the physics threads
come from this config, and the episode lasts the task's ``episode_s``.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path

from dsr.config_loader import build_dataclass, deep_merge, merge_overrides, plain, read_yaml_profile
from dsr.sim.config import ACTION_REPRESENTATIONS, SimConfig, load_sim_config

__all__ = ["RlConfig", "NetworkConfig", "PPOConfig", "ReferenceConfig", "RlConfigError", "load_rl_config",
           "rl_config_from_dict", "rl_config_to_dict", "save_rl_config", "make_sim_config", "reference_overrides",
           "REFERENCE_SOURCES"]

REFERENCE_SOURCES = ("bank", "prior", "data")
#: rsl-rl's learning-rate schedules: KL-adaptive, or constant
PPO_SCHEDULES = ("adaptive", "fixed")


class RlConfigError(ValueError):
    """A bad RL config: the message names the key, what was expected and what was given."""


@dataclass
class NetworkConfig:
    """Table 7: the actor and critic MLPs, the intrinsic encoder mu(e) -> z_dyna, the initial noise std."""
    actor_hidden_dims: tuple = (1024, 512, 256, 128)
    critic_hidden_dims: tuple = (1024, 512, 256, 128)
    encoder_hidden_dims: tuple = (128, 64)
    latent_dim: int = 16
    activation: str = "elu"
    init_noise_std: float = 1.0
    #: start a fresh run with the actor's output layer at zero, so that the initial mean action is zero: for a
    #: residual action that is kinematic retargeting of the reference (residual policy learning's usual start)
    zero_init_actor_output: bool = False


@dataclass
class PPOConfig:
    """Table 5 (right)."""
    value_loss_coef: float = 1.0
    use_clipped_value_loss: bool = True
    clip_param: float = 0.2
    entropy_coef: float = 0.005
    num_learning_epochs: int = 5
    num_mini_batches: int = 8
    learning_rate: float = 5.0e-4
    schedule: str = "adaptive"
    gamma: float = 0.99
    lam: float = 0.95
    desired_kl: float = 0.01
    max_grad_norm: float = 1.0
    #: the actor's own Adam rate, the critic's staying ``learning_rate``; 0: one rate for both (rsl-rl's
    #: optimizer). Needs ``schedule: fixed`` (the adaptive schedule sets one rate for every parameter). For a
    #: fine-tune of a trained actor: a fresh critic learns at the full rate while the actor moves little per
    #: update (docs/experiments.md, "Randomized fine-tunes")
    actor_learning_rate: float = 0.0
    #: the Adam rate of the actor's intrinsic encoder mu(e), beside the rest of the actor's; 0: the actor's rate.
    #: Needs ``actor_learning_rate`` > 0. For a randomized fine-tune from a blind start (``init_blind_intrinsics``):
    #: the encoder has to learn what e means while the policy it feeds moves little per update
    encoder_learning_rate: float = 0.0


@dataclass
class ReferenceConfig:
    """Where the episodes' references come from (docs/rl.md):

    - ``bank``: drawn at every reset from a bank of ``bank_size`` references that the prior generated for initial
      object poses sampled in the task's initial region (``bank``: a ``dsr prior bank``/``dsr rl bank`` file, or
      empty to generate it from ``prior_checkpoint`` into the run folder);
    - ``prior``: the prior is queried, batched, for the reset instances' freshly sampled initial poses;
    - ``data``: a demonstration trajectory of the task (``data``: a folder of ``.npz`` trajectory files or shards,
      such as ``dsr data demos``/``augment`` outputs, or empty for the scripted demonstrations generated in memory
      from ``demo_seed``) -- no prior needed (tests, kinematic baselines). The demonstrations are the data: they do
      not change with the run's ``seed``, so a seed sweep measures training, not a different data set.
    The object is placed at exactly the reference's first object pose o0. ``anchor`` (prior references, bank and
    prior sources): the object rests at o0 until the hand arrives and the rest of the sample is moved rigidly
    onto it (dsr.references.anchoring.anchor_to_rest). Also for prior references: ``smooth_s`` [s], the standard
    deviation of a Gaussian low-pass along time (0 = off), and ``screen``, keep only references that meet the
    task's success criterion on their own (dsr.references.filters).
    """
    source: str = "bank"
    bank: str = ""
    prior_checkpoint: str = ""
    bank_size: int = 1024
    data: str = ""
    demo_seed: int = 0
    anchor: bool = False
    smooth_s: float = 0.0
    screen: bool = False


@dataclass
class RlConfig:
    profile: str = "cpu"
    task: str = "bowl"
    action: str = "task_residual"
    num_envs: int = 128
    iterations: int = 400
    num_steps_per_env: int = 24
    save_interval: int = 50
    seed: int = 0
    threads: int = 2  #: physics threads (mujoco.rollout)
    #: torch intra-op threads: 1 by default, as the small MLP updates gain nothing from a second thread and lose
    #: up to 6x when the physics or another job holds the other core (measured on this 2-core machine)
    torch_threads: int = 1
    device: str = "cpu"
    #: the optimizer's reward = reward_scale x the Table 5 reward. IsaacLab, where the paper trains, multiplies
    #: every reward term by the step dt (its RewardManager: weight x dt), so Table 5's weights are per second;
    #: 0.05 = the policy dt gives the paper's per-step scale. Unscaled, returns reach ~2000 while PPO's clipped
    #: value loss moves values by at most clip_param per update, and the critic never fits (value loss ~3e4).
    reward_scale: float = 0.05
    #: added to the optimizer's reward at the step where an episode ends meeting the task's success criterion, in
    #: the units of the Table 5 reward (before reward_scale): the per-step tracking reward does not tell an
    #: episode that does the task from one that tracks as closely and fails it (docs/rl.md, "The falling
    #: return"); 0: off, the paper's reward
    success_bonus: float = 0.0
    #: rsl-rl's time-out bootstrap: at the reference's end, gamma x V(s) is added to the reward as if the episode
    #: went on. The references end there, so the task has a finite horizon and the critic sees the episode's
    #: progress; false treats the time-out as the end it is (no value after it)
    bootstrap_time_outs: bool = True
    #: physics backend: "rollout" (CPU, mujoco.rollout threads) or "warp" (MuJoCo Warp on cfg.device; extra `warp`)
    backend: str = "rollout"
    #: the policy step on cfg.device (dsr.sim.device_env.DeviceDexEnv, torch kernels, no host round trip per step):
    #: "auto" = with the warp backend and the task-space residual action; "on" = always (task_residual only; on the
    #: rollout backend its NumPy state is converted at the backend boundary); "off" = DexEnv and the C++ kernels
    device_env: str = "auto"
    #: the device env's kernel set: "torch" (dsr.torch_kernels, ~49.6 k launches per policy step, mostly the arm
    #: IK) or "warp" (dsr.sim.warp_kernel_set.WarpKernels: fused Warp kernels, ~100 launches; extra `warp`)
    device_kernels: str = "torch"
    network: NetworkConfig = field(default_factory=NetworkConfig)
    ppo: PPOConfig = field(default_factory=PPOConfig)
    references: ReferenceConfig = field(default_factory=ReferenceConfig)
    #: overrides of the sim config (dsr.sim.config.SimConfig keys, e.g. {randomization: {enabled: false}})
    sim: dict = field(default_factory=dict)
    #: domain-randomization curriculum: the Table 9 ranges grow linearly from the nominal values (strength 0) to
    #: their full width (strength 1) over iterations [randomization_ramp_start, + randomization_ramp_iterations]
    #: (0 iterations: full width from the start, the paper's setting)
    randomization_ramp_start: int = 0
    randomization_ramp_iterations: int = 0
    #: collision-penalty curriculum: the penalty weight w_penalty (Table 5: 0.1, on p_col + p_reg) is 0 before
    #: iteration penalty_ramp_start and grows linearly to its Table 5 value over penalty_ramp_iterations (0: the
    #: full weight from the start, the paper's setting). Against the no-touch optimum of docs/rl.md.
    penalty_ramp_start: int = 0
    penalty_ramp_iterations: int = 0
    #: a teacher checkpoint whose actor and critic (with their observation normalizers and action std) start a
    #: new run; the optimizer and the iteration count start fresh ("": random initialization). Ignored on resume.
    #: A shipped (stripped) teacher has no critic: the critic then starts fresh, see critic_warmup_iterations.
    init_checkpoint: str = ""
    #: with init_checkpoint (ignored without): the action std the fine-tune starts from (0: the checkpoint's
    #: own). The shipped bowl teacher ends at std ~1.1; 0.5-0.65 is what learned on held-out references
    #: (docs/experiments.md, "Teachers: the two-stage recipe on held-out bowl references")
    init_action_std: float = 0.0
    #: with init_checkpoint or network.zero_init_actor_output (ignored otherwise: a random actor has no
    #: behaviour to keep): the first iterations update only the critic (the actor, its std included, is frozen,
    #: also on a resume inside them), so that a fresh critic's advantages do not pull the starting actor (a
    #: trained one, or kinematic retargeting) off its behaviour; 0: no warm-up
    critic_warmup_iterations: int = 0
    #: with init_checkpoint (ignored without), for a Full run: make the actor's encoder and the critic blind to
    #: e (dsr.rl.models.blind_intrinsics) at the run's initial e, and start e's normalizer at the randomization
    #: ranges' std. For a randomized fine-tune of a teacher trained without randomization, so that it starts as
    #: its w/o dynamics counterpart does (docs/student.md); a no_dynamics run, folded at the same e, starts so
    #: already
    init_blind_intrinsics: bool = False
    #: with init_checkpoint (ignored without): also start from the checkpoint's critic, where it has one; false:
    #: the critic starts fresh, as from a shipped (stripped) teacher. A randomized fine-tune does not take the
    #: critic of a teacher trained without randomization, so that a run folder starts it as its shipped copy does
    init_critic: bool = True


def _check(cfg: RlConfig, where: str) -> RlConfig:
    from dsr.tasks.registry import TASKS

    def bad(key, expected, got):
        raise RlConfigError(f"{where}: {key}: expected {expected}, got {got!r}")

    if cfg.task not in TASKS:
        bad("task", f"a registered task, one of {list(TASKS)} (docs/tasks.md)", cfg.task)
    if cfg.action not in ACTION_REPRESENTATIONS:
        bad("action", f"one of {list(ACTION_REPRESENTATIONS)}", cfg.action)
    for key in ("num_envs", "iterations", "num_steps_per_env", "save_interval", "threads", "torch_threads"):
        if getattr(cfg, key) < 1:
            bad(key, "an integer >= 1", getattr(cfg, key))
    for key in ("randomization_ramp_start", "randomization_ramp_iterations", "penalty_ramp_start",
                "penalty_ramp_iterations", "critic_warmup_iterations"):
        if not (isinstance(getattr(cfg, key), int) and getattr(cfg, key) >= 0):
            bad(key, "an integer >= 0", getattr(cfg, key))
    if cfg.init_checkpoint and not Path(cfg.init_checkpoint).is_file():
        bad("init_checkpoint", "an existing teacher checkpoint (.pt) or ''", cfg.init_checkpoint)
    if not (math.isfinite(cfg.init_action_std) and cfg.init_action_std >= 0):
        bad("init_action_std", "a finite std >= 0 (0: the checkpoint's)", cfg.init_action_std)
    if not cfg.reward_scale > 0:
        bad("reward_scale", "> 0", cfg.reward_scale)
    if not (math.isfinite(cfg.success_bonus) and cfg.success_bonus >= 0):
        bad("success_bonus", "a finite bonus >= 0 (0: off)", cfg.success_bonus)
    if not isinstance(cfg.bootstrap_time_outs, bool):
        bad("bootstrap_time_outs", "true or false", cfg.bootstrap_time_outs)
    if cfg.backend not in ("rollout", "warp"):
        bad("backend", "'rollout' or 'warp'", cfg.backend)
    if not cfg.device.startswith(("cpu", "cuda")):
        bad("device", "'cpu' or 'cuda[:k]'", cfg.device)
    if cfg.device_env not in ("auto", "on", "off"):
        bad("device_env", "'auto', 'on' or 'off'", cfg.device_env)
    if cfg.device_kernels not in ("torch", "warp"):
        bad("device_kernels", "'torch' or 'warp'", cfg.device_kernels)
    if cfg.device_env == "on" and cfg.action != "task_residual":
        bad("device_env", "'auto' or 'off' with action " + repr(cfg.action) + " (the device env implements "
            "'task_residual' only)", cfg.device_env)
    n = cfg.network
    for key in ("actor_hidden_dims", "critic_hidden_dims", "encoder_hidden_dims"):
        dims = getattr(n, key)
        if len(dims) == 0 or any(int(d) < 1 for d in dims):
            bad(f"network.{key}", "a non-empty list of positive widths", list(dims))
    if n.latent_dim < 1:
        bad("network.latent_dim", ">= 1", n.latent_dim)
    if n.activation not in ("elu", "relu", "tanh", "selu", "lrelu", "silu", "gelu"):
        bad("network.activation", "an rsl-rl activation name (elu, relu, tanh, ...)", n.activation)
    if not n.init_noise_std > 0:
        bad("network.init_noise_std", "> 0", n.init_noise_std)
    if not isinstance(n.zero_init_actor_output, bool):
        bad("network.zero_init_actor_output", "true or false", n.zero_init_actor_output)
    p = cfg.ppo
    for key in ("clip_param", "learning_rate", "desired_kl", "max_grad_norm", "value_loss_coef"):
        if not getattr(p, key) > 0:
            bad(f"ppo.{key}", "> 0", getattr(p, key))
    for key in ("gamma", "lam"):
        if not 0 < getattr(p, key) <= 1:
            bad(f"ppo.{key}", "in (0, 1]", getattr(p, key))
    if p.entropy_coef < 0:
        bad("ppo.entropy_coef", ">= 0", p.entropy_coef)
    if p.num_learning_epochs < 1 or p.num_mini_batches < 1:
        bad("ppo.num_learning_epochs/num_mini_batches", ">= 1", (p.num_learning_epochs, p.num_mini_batches))
    if p.schedule not in PPO_SCHEDULES:
        bad("ppo.schedule", " or ".join(repr(x) for x in PPO_SCHEDULES), p.schedule)
    if not (math.isfinite(p.actor_learning_rate) and p.actor_learning_rate >= 0):
        bad("ppo.actor_learning_rate", "a finite rate >= 0 (0: the actor learns at ppo.learning_rate)",
            p.actor_learning_rate)
    if p.actor_learning_rate > 0 and p.schedule != "fixed":
        bad("ppo.actor_learning_rate", "0 with schedule 'adaptive', which sets one rate for every parameter "
            "(use schedule: fixed)", p.actor_learning_rate)
    if not (math.isfinite(p.encoder_learning_rate) and p.encoder_learning_rate >= 0):
        bad("ppo.encoder_learning_rate", "a finite rate >= 0 (0: the encoder learns at the actor's rate)",
            p.encoder_learning_rate)
    if p.encoder_learning_rate > 0 and p.actor_learning_rate <= 0:
        bad("ppo.encoder_learning_rate", "0 unless ppo.actor_learning_rate > 0 (the encoder's rate is one of the "
            "actor's groups)", p.encoder_learning_rate)
    r = cfg.references
    if r.source not in REFERENCE_SOURCES:
        bad("references.source", f"one of {list(REFERENCE_SOURCES)}", r.source)
    if not isinstance(r.anchor, bool):
        bad("references.anchor", "true or false", r.anchor)
    if not isinstance(r.screen, bool):
        bad("references.screen", "true or false", r.screen)
    number = isinstance(r.smooth_s, (int, float)) and not isinstance(r.smooth_s, bool)
    if not (number and math.isfinite(r.smooth_s) and 0 <= r.smooth_s <= 1.0):
        bad("references.smooth_s", "a number in [0, 1] [s]", r.smooth_s)
    if r.bank_size < 1:
        bad("references.bank_size", ">= 1", r.bank_size)
    if not (isinstance(r.demo_seed, int) and not isinstance(r.demo_seed, bool) and r.demo_seed >= 0):
        bad("references.demo_seed", "an integer >= 0", r.demo_seed)
    if r.source == "prior" and not r.prior_checkpoint:
        bad("references.prior_checkpoint", "a prior checkpoint path for source 'prior'", r.prior_checkpoint)
    if r.source == "bank" and not (r.bank or r.prior_checkpoint):
        bad("references.bank", "a bank file, or references.prior_checkpoint to generate one, for source 'bank'",
            r.bank)
    try:
        make_sim_config(cfg, where)  # the sim overrides are validated by the sim config
    except ValueError as e:
        raise RlConfigError(f"{where}: {e}") from None  # the sim config names the key as sim.<key>
    return cfg


def rl_config_from_dict(d: dict, where: str = "rl") -> RlConfig:
    """A validated RlConfig from a mapping of its keys (every key optional); ``where`` names the source."""
    return _check(build_dataclass(RlConfig, d or {}, where, error=RlConfigError), where)


def load_rl_config(profile_or_path: str | Path = "cpu", **overrides) -> RlConfig:
    """A shipped profile (``cpu``, ``paper``, ``tiny``, ...) or a YAML path, then top-level ``overrides`` (None
    values are ignored, nested sections merge: ``references={"source": "data"}``)."""
    d, p = read_yaml_profile("rl", profile_or_path, RlConfigError)
    return rl_config_from_dict(merge_overrides(d, overrides), str(p))


def reference_overrides(references: str | None = None, bank: str | None = None, data: str | None = None,
                        **extra) -> dict:
    """The ``references`` section overrides of the options ``--references`` (a source), ``--bank`` (a bank file:
    implies the bank source) and ``--data`` (a folder of demonstrations: implies the data source), plus ``extra``
    keys (e.g. ``prior_checkpoint``); None values are left out.

    Raises:
        ValueError: a bank file with another source or with data, data with another source, a bank that is not a
            file (unless a prior checkpoint is given to generate it), data that is not a folder.
    """
    refs = {k: v for k, v in (("source", references), ("bank", bank), ("data", data), *extra.items())
            if v is not None}
    if bank is not None:  # like --data: a bank file means the bank source, whatever the config's
        if references not in (None, "bank") or data is not None:
            raise ValueError(f"--bank: a bank file is the 'bank' reference source, not "
                             f"{'--data' if data is not None else '--references ' + references}")
        if not Path(bank).is_file() and not refs.get("prior_checkpoint"):
            raise ValueError(f"--bank: expected a bank .npz file (dsr rl bank), got {bank!r}")
        refs["source"] = "bank"
    if data is not None:
        if references not in (None, "data"):
            raise ValueError(f"--data: demonstration folders are the 'data' reference source, not --references "
                             f"{references}")
        if not Path(data).is_dir():
            raise ValueError(f"--data: expected a folder of .npz trajectories or shards, got {data!r}")
        refs["source"] = "data"
    return refs


def make_sim_config(cfg: RlConfig, where: str = "rl") -> SimConfig:
    """The environment's SimConfig: the action representation's sim file, the ``sim`` overrides, then the run's
    task, N, seed, physics threads and episode length (the task's ``episode_s`` at the policy rate)."""
    from dsr.tasks import load_task_config

    d, _ = read_yaml_profile("sim", "default" if cfg.action == "task_residual" else cfg.action)
    d = deep_merge(d, cfg.sim or {})
    phys = dict(d.get("physics", {}))
    phys.setdefault("nthread", cfg.threads)
    d["physics"] = phys
    sim = load_sim_config(None, **{**d, "task": cfg.task, "num_envs": cfg.num_envs, "seed": cfg.seed})
    if sim.max_episode_steps == 0:
        task = load_task_config(cfg.task)
        sim.max_episode_steps = int(round(task.episode_s / sim.physics.policy_dt))
    return sim


def rl_config_to_dict(cfg: RlConfig) -> dict:
    return plain(dataclasses.asdict(cfg))


def save_rl_config(cfg: RlConfig, path: str | Path) -> Path:
    """The resolved config as YAML (atomically), loadable with ``load_rl_config(path)``."""
    import yaml

    from dsr.io_utils import atomic_write_text

    return atomic_write_text(path, "# resolved dsr.rl.config.RlConfig\n"
                             + yaml.safe_dump(rl_config_to_dict(cfg), sort_keys=False))
