"""Teacher training: asymmetric actor-critic PPO (rsl-rl-lib 5.5.1) on DexEnv, resumable.

A run folder holds:
- ``config.yaml`` (the resolved RlConfig) and ``sim_config.yaml`` (the resolved SimConfig), written first;
- ``model_<it>.pt`` rsl-rl checkpoints, written atomically (temporary file, then rename), each also carrying the
  resolved config under ``dsr_config``;
- ``progress.csv``: one row per iteration (env steps, wall time, success rate and mean return of the episodes
  that ended in it, the six reward terms, the action std), rewritten atomically each iteration;
- TensorBoard events (rsl-rl's logger: losses, the per-term rewards under ``Episode/reward/...``);
- ``bank_<task>.npz`` when the references come from a bank generated for the run.

``train(cfg, run_dir)`` starts a run, or, when ``run_dir`` already holds checkpoints, resumes from the last one
with the saved config (a different config is refused, naming the keys that differ). ``max_wall_s`` (``dsr rl train
--max-wall-s``) also ends it, after the first iteration that ends that many seconds after this process's learning
started, with a checkpoint of that iteration (a stop condition of the process, not of the run: not saved in the
config, so a resumed run may take another).
"""
from __future__ import annotations

import contextlib
import dataclasses
import io
import math
import os
import re
import time
from pathlib import Path

import numpy as np
import torch

from dsr.config_loader import config_diff
from dsr.io_utils import atomic_torch_save
from dsr.kernels.reward import RewardParams
from dsr.rl.config import (RlConfig, load_rl_config, make_sim_config, reference_overrides, rl_config_to_dict,
                           save_rl_config)
from dsr.sim.randomization import intrinsics_of

__all__ = ["ppo_train_cfg", "make_env", "uses_device_env", "TeacherRunner", "train", "train_teacher",
           "latest_checkpoint", "ACTOR_GROUPS", "CRITIC_GROUPS", "PROGRESS_COLUMNS", "ablation_groups",
           "intrinsics_columns"]

ACTOR_GROUPS = ("e", "p_hand", "p_arm", "b", "f", "tau_hat")
CRITIC_GROUPS = ("priv", "p_hand", "p_arm", "b", "f", "tau_hat", "e")
PROGRESS_COLUMNS = ("iteration", "env_steps", "wall_s", "episodes", "success_rate", "mean_return",
                    "reward_per_step", "r_obj", "r_hand", "r_wrist", "r_contact", "p_col", "p_reg", "action_std",
                    "diverged", "collect_s", "learn_s", "learning_rate", "value_loss", "surrogate_loss", "entropy",
                    "policy_kl")


def intrinsics_columns(groups=ACTOR_GROUPS) -> tuple[int, int]:
    """(lo, hi): the columns of the intrinsics e in the observation vector of these groups, concatenated in
    order (dsr.sim.observations.OBS_DIMS)."""
    from dsr.sim.observations import OBS_DIMS

    groups = tuple(groups)
    if "e" not in groups:
        raise ValueError(f"intrinsics_columns: no 'e' among the groups {groups}")
    lo = sum(OBS_DIMS[g] for g in groups[:groups.index("e")])
    return lo, lo + OBS_DIMS["e"]


def ablation_groups(ablation: str) -> tuple[tuple, tuple]:
    """(actor groups, critic groups) of an ablation: ``full``; ``no_contact`` drops b and f; ``no_dynamics``
    drops e (and so z_dyna) -- the teacher ablations of Table 3."""
    drop = {"full": (), "no_contact": ("b", "f"), "no_dynamics": ("e",)}.get(ablation)
    if drop is None:
        raise ValueError(f"ablation: expected 'full', 'no_contact' or 'no_dynamics', got {ablation!r}")
    return (tuple(g for g in ACTOR_GROUPS if g not in drop), tuple(g for g in CRITIC_GROUPS if g not in drop))


def ppo_train_cfg(cfg: RlConfig, ablation: str = "full") -> dict:
    """The rsl-rl 5.5.1 runner config of an RlConfig (Tables 5 and 7)."""
    n, p = cfg.network, cfg.ppo
    actor_groups, critic_groups = ablation_groups(ablation)
    return {
        "num_steps_per_env": cfg.num_steps_per_env,
        "save_interval": cfg.save_interval,
        "obs_groups": {"actor": list(actor_groups), "critic": list(critic_groups)},
        "actor": {"class_name": "dsr.rl.models:TeacherModel", "hidden_dims": list(n.actor_hidden_dims),
                  "activation": n.activation, "obs_normalization": True, "intrinsics_group": "e",
                  "encoder_hidden_dims": list(n.encoder_hidden_dims), "latent_dim": n.latent_dim,
                  "distribution_cfg": {"class_name": "GaussianDistribution", "init_std": n.init_noise_std,
                                       "std_type": "scalar"}},
        "critic": {"class_name": "MLPModel", "hidden_dims": list(n.critic_hidden_dims), "activation": n.activation,
                   "obs_normalization": True},
        "algorithm": {"class_name": "PPO", "value_loss_coef": p.value_loss_coef,
                      "use_clipped_value_loss": p.use_clipped_value_loss, "clip_param": p.clip_param,
                      "entropy_coef": p.entropy_coef, "num_learning_epochs": p.num_learning_epochs,
                      "num_mini_batches": p.num_mini_batches, "learning_rate": p.learning_rate,
                      "schedule": p.schedule, "gamma": p.gamma, "lam": p.lam, "desired_kl": p.desired_kl,
                      "max_grad_norm": p.max_grad_norm},
        "logger": "tensorboard",
        "check_for_nan": True,
    }


def uses_device_env(cfg: RlConfig) -> bool:
    """Whether ``cfg.device_env`` selects DeviceDexEnv ("auto": warp backend and task-space residual action)."""
    if cfg.device_env == "auto":
        return cfg.backend == "warp" and cfg.action == "task_residual"
    return cfg.device_env == "on"


def make_env(cfg: RlConfig, run_dir: Path | None = None, device: str = "cpu", reference_sampler=None,
             groups=ACTOR_GROUPS + ("priv",), device_env: bool = False):
    """(env, vec_env) for the config: DexEnv and RslRlVecEnv, or (``device_env``, training passes
    ``uses_device_env(cfg)``) DeviceDexEnv on ``device`` and RslRlVecEnv on its device; the action representation's sim
    config, references from the config's source (or ``reference_sampler``) drawn for the first episodes and at
    every reset. Evaluation, play and distillation use DexEnv (NumPy results), on either backend."""
    from dsr.references.samplers import make_reference_sampler
    from dsr.sim.env import DexEnv
    from dsr.sim.rslrl import RslRlVecEnv

    sim = make_sim_config(cfg)
    sampler = reference_sampler or make_reference_sampler(cfg, run_dir, sim.physics.policy_dt)
    rng = np.random.default_rng(cfg.seed + 7919)
    first = sampler(np.arange(sim.num_envs), rng)
    model = index = backend = None
    if cfg.backend == "warp":
        from dsr.sim.scene import build_scene, contact_settings_from_dict
        from dsr.sim.warp_backend import WarpBackend

        model, index = build_scene(sim.task, contact=contact_settings_from_dict(sim.contact, "sim.contact"))
        model.opt.timestep = sim.physics.policy_dt / sim.physics.substeps
        backend = WarpBackend(model, sim.num_envs, device=cfg.device, max_qvel=sim.physics.max_qvel)
    groups = tuple(dict.fromkeys(groups))
    learner_reward = dict(reward_scale=cfg.reward_scale, success_bonus=cfg.success_bonus,
                          bootstrap_time_outs=cfg.bootstrap_time_outs)
    if device_env:
        from dsr.sim.device_env import DeviceDexEnv

        env = DeviceDexEnv(sim, first, model=model, index=index, reference_sampler=sampler, backend=backend,
                           device=device, kernels=cfg.device_kernels)
        return env, RslRlVecEnv(env, groups=groups, **learner_reward)
    env = DexEnv(sim, first, model=model, index=index, reference_sampler=sampler, backend=backend)
    return env, RslRlVecEnv(env, device=device, groups=groups, **learner_reward)


_CKPT = re.compile(r"model_(\d+)\.pt$")


def run_checkpoints(run_dir) -> list[tuple[int, Path]]:
    """The run folder's checkpoints as (iteration, path), in iteration order."""
    return sorted((int(m.group(1)), p) for p in Path(run_dir).glob("model_*.pt") if (m := _CKPT.search(p.name)))


def latest_checkpoint(run_dir) -> Path | None:
    """The run folder's checkpoint with the highest iteration, or None."""
    found = run_checkpoints(run_dir)
    return found[-1][1] if found else None


def _ramp(iteration: int, start: int, iterations: int) -> float:
    """A linear curriculum: 0 before ``start``, 1 from ``start + iterations`` on (1 throughout if iterations is 0)."""
    if iterations <= 0:
        return 1.0
    return float(np.clip((iteration - start) / iterations, 0.0, 1.0))


class _WallBudgetReached(Exception):
    """Raised from the iteration's log to end rsl-rl's learning loop once the wall-clock budget is spent."""


class TeacherRunner:
    """rsl-rl's OnPolicyRunner with atomic checkpoints, a progress CSV, a progress bar and quiet stdout.

    ``cfg`` is the config this process trains with; ``run_cfg`` (default ``cfg``) the run's, saved in the
    checkpoints. Under torchrun they differ in the rank's seed and device (``train``). The checkpoints, the
    TensorBoard events, ``progress.csv`` and the progress bar are rank 0's only (rsl-rl writes no checkpoint or
    event on another rank).
    """

    def __init__(self, env, vec_env, cfg: RlConfig, run_dir: Path, ablation: str = "full", progress: bool = True,
                 run_cfg: RlConfig | None = None):
        from rsl_rl.runners import OnPolicyRunner

        self.cfg, self.env, self.vec_env, self.run_dir = cfg, env, vec_env, Path(run_dir)
        self.run_cfg = run_cfg or cfg
        self.ablation = ablation
        outer = self

        class _Runner(OnPolicyRunner):
            def save(self, path, infos=None):  # atomic: a crash mid-write leaves the previous checkpoint intact
                saved = self.alg.save()
                saved["iter"] = self.current_learning_iteration
                saved["infos"] = infos
                saved["dsr_config"] = rl_config_to_dict(outer.run_cfg)
                saved["dsr_ablation"] = outer.ablation
                atomic_torch_save(saved, path)

            def _configure_multi_gpu(self):
                # rsl-rl's own setup joins torchrun's group with nccl and requires a cuda:LOCAL_RANK device;
                # train() joins it first (gloo on the CPU, nccl on CUDA), so here only rsl-rl's settings are made
                import torch.distributed as dist

                if not (dist.is_available() and dist.is_initialized()):
                    return super()._configure_multi_gpu()
                self.gpu_world_size, self.gpu_global_rank = dist.get_world_size(), dist.get_rank()
                self.gpu_local_rank = int(os.environ.get("LOCAL_RANK", "0"))
                self.is_distributed = self.gpu_world_size > 1
                self.cfg["multi_gpu"] = {"global_rank": self.gpu_global_rank, "local_rank": self.gpu_local_rank,
                                         "world_size": self.gpu_world_size} if self.is_distributed else None
                if self.is_distributed and str(self.device).startswith("cuda") \
                        and self.device != f"cuda:{self.gpu_local_rank}":
                    raise ValueError(f"device: {self.device!r} is not local rank {self.gpu_local_rank}'s "
                                     f"'cuda:{self.gpu_local_rank}'")

        with contextlib.redirect_stdout(io.StringIO()):
            self.runner = _Runner(vec_env, ppo_train_cfg(cfg, ablation), log_dir=str(self.run_dir), device=cfg.device)
        self.is_main = self.runner.gpu_global_rank == 0  # the rank that writes the run folder
        if cfg.ppo.actor_learning_rate > 0:
            self._split_learning_rates()
        self.rows: list[dict] = []
        self._t0 = time.perf_counter()
        self._wall_before = 0.0
        self._bar = None
        self._progress = progress and self.is_main
        self._actor_frozen = False  # the critic warm-up (set_curricula)
        self._max_wall_s = None  # learn()'s wall-clock budget
        log = self.runner.logger.log

        def log_and_record(**kw):
            with contextlib.redirect_stdout(io.StringIO()):  # rsl-rl prints a block per iteration
                log(**kw)
            self._record(kw)
            self.set_curricula(int(kw["it"]) + 1)  # for the next iteration's rollouts
            if self._max_wall_s is not None and time.perf_counter() - self._t0 >= self._max_wall_s:
                raise _WallBudgetReached

        self.runner.logger.log = log_and_record

    def randomization_strength(self, iteration: int) -> float:
        """The curriculum's strength (dsr.sim.randomization.DomainRandomizer.ranges) at an iteration."""
        return _ramp(iteration, self.cfg.randomization_ramp_start, self.cfg.randomization_ramp_iterations)

    def penalty_weight(self, iteration: int) -> float:
        """The collision-penalty curriculum's w_penalty at an iteration (Table 5's value once ramped)."""
        return RewardParams().w_penalty * _ramp(iteration, self.cfg.penalty_ramp_start,
                                                self.cfg.penalty_ramp_iterations)

    def set_curricula(self, iteration: int) -> None:
        """The randomization strength, the penalty weight and the critic warm-up of the rollouts of ``iteration``."""
        starts_from_behaviour = bool(self.cfg.init_checkpoint) or self.cfg.network.zero_init_actor_output
        warming_up = starts_from_behaviour and iteration < self.cfg.critic_warmup_iterations
        if warming_up != self._actor_frozen:
            self._set_actor_frozen(warming_up)
        self.env.randomizer.strength = self.randomization_strength(iteration)
        w = self.penalty_weight(iteration)
        if w != self.env.reward_fn.params.w_penalty:
            self.env.set_reward_params(dataclasses.replace(self.env.reward_fn.params, w_penalty=w))

    def init_from(self, checkpoint) -> None:
        """Actor and critic (normalizers and action std included) from a teacher checkpoint; optimizer fresh.

        A shipped teacher (``dsr.assets.strip_checkpoint``) carries no critic: only the actor is loaded and the
        critic starts fresh. ``cfg.init_action_std`` > 0 then replaces the loaded action std.
        """
        ck = torch.load(checkpoint, map_location=self.cfg.device, weights_only=False)
        if "dsr_config" not in ck or "actor_state_dict" not in ck:
            raise ValueError(f"init_checkpoint: {checkpoint} is not a dsr teacher checkpoint "
                             "(no 'dsr_config' or 'actor_state_dict')")
        source = ck.get("dsr_ablation", "full")
        if source == "full" and self.ablation == "no_dynamics":
            ck = self._fold_intrinsics(ck)
        elif source != self.ablation:
            raise ValueError(f"init_checkpoint: {checkpoint} is a {source!r} teacher; this run's ablation is "
                             f"{self.ablation!r} (a 'full' teacher can start a 'no_dynamics' run)")
        if self.cfg.init_blind_intrinsics and self.ablation == "full":
            ck = self._blind_intrinsics(ck)  # a no_dynamics run was folded at the same e: the same start
        if not self.cfg.init_critic:
            ck = {k: v for k, v in ck.items() if k != "critic_state_dict"}
        has_critic = "critic_state_dict" in ck
        try:
            self.runner.alg.load(ck, {"actor": True, "critic": has_critic}, strict=True)
        except RuntimeError as e:
            raise ValueError(f"init_checkpoint: {checkpoint} does not fit this run's networks: {e}") from None
        if self.cfg.init_action_std > 0:
            dist = self.runner.alg.get_policy().distribution
            with torch.no_grad():
                if hasattr(dist, "std_param"):
                    dist.std_param.fill_(self.cfg.init_action_std)
                else:
                    dist.log_std_param.fill_(math.log(self.cfg.init_action_std))

    def zero_actor_output(self) -> None:
        """Zeroes the weights and bias of the actor MLP's last layer: the mean action is 0 until it learns."""
        last = [m for m in self.runner.alg.get_policy().mlp.modules() if isinstance(m, torch.nn.Linear)][-1]
        with torch.no_grad():
            last.weight.zero_()
            last.bias.zero_()

    def _intrinsics_layout(self):
        """(e: (8,) the nominal object's e, the one a teacher trained without randomization saw, and
        cols(groups) -> e's (lo, hi) in that group order)."""
        e = torch.as_tensor(self.env.randomizer.intrinsics_of(self.env.randomizer.nominal), dtype=torch.float32)
        return e, intrinsics_columns

    def _blind_intrinsics(self, ck: dict) -> dict:
        """ck with its actor's encoder and its critic blind to e (dsr.rl.models.blind_intrinsics)."""
        from dsr.rl.models import blind_intrinsics

        e, cols = self._intrinsics_layout()
        r = self.env.randomizer
        # a uniform range's std, over the configured (full) Table 9 ranges, whatever the curriculum's start
        std = {name: np.full(np.shape(value), (float(getattr(r.cfg, name)[1]) - float(getattr(r.cfg, name)[0]))
                             / np.sqrt(12.0) if r.cfg.enabled else 0.0) for name, value in r.nominal.items()
               if name.startswith("object_")}
        e_std = torch.as_tensor(intrinsics_of(std), dtype=torch.float32)
        e_std = torch.where(e_std > 0, e_std, torch.ones_like(e_std))  # an unrandomized component: unit scale
        out = dict(ck)
        out["actor_state_dict"] = blind_intrinsics(ck["actor_state_dict"], e, cols(ACTOR_GROUPS),
                                                   "intrinsic_encoder.", e_std)
        if "critic_state_dict" in ck:
            out["critic_state_dict"] = blind_intrinsics(ck["critic_state_dict"], e, cols(CRITIC_GROUPS), None, e_std)
        return out

    def _fold_intrinsics(self, ck: dict) -> dict:
        """A Full teacher's networks without e, at the nominal e: with randomization off they act exactly as the
        Full teacher (dsr.rl.models.fold_intrinsics)."""
        from dsr.rl.models import fold_intrinsics, intrinsic_encoder

        e, cols = self._intrinsics_layout()
        actor = ck["actor_state_dict"]
        out = dict(ck)
        encoder = intrinsic_encoder(actor, self.cfg.network)
        out["actor_state_dict"] = fold_intrinsics(actor, e, cols(ACTOR_GROUPS), encoder)
        if "critic_state_dict" in ck:
            out["critic_state_dict"] = fold_intrinsics(ck["critic_state_dict"], e, cols(CRITIC_GROUPS))
        return out

    def set_learning_rate(self, lr: float) -> None:
        """PPO's rate: every parameter's, or with ppo.actor_learning_rate the critic's (the actor keeps its own)."""
        alg = self.runner.alg
        alg.learning_rate = lr
        rates = {"actor": self.cfg.ppo.actor_learning_rate, "encoder": self.cfg.ppo.encoder_learning_rate}
        for group in alg.optimizer.param_groups:
            group["lr"] = rates.get(group.get("name"), lr)

    def _split_learning_rates(self) -> None:
        """rsl-rl's Adam over actor and critic, rebuilt as groups: the critic at ppo.learning_rate (first, so that
        rsl-rl's logged and resumed rate is the critic's), the actor at ppo.actor_learning_rate, and with
        ppo.encoder_learning_rate the actor's intrinsic encoder at that rate."""
        alg, p = self.runner.alg, self.cfg.ppo
        own_encoder_rate = p.encoder_learning_rate > 0
        actor, encoder = [], []
        for name, q in alg.actor.named_parameters():
            (encoder if own_encoder_rate and name.startswith("intrinsic_encoder.") else actor).append(q)
        groups = [{"params": list(alg.critic.parameters()), "lr": p.learning_rate, "name": "critic"},
                  {"params": actor, "lr": p.actor_learning_rate, "name": "actor"}]
        if encoder:
            groups.append({"params": encoder, "lr": p.encoder_learning_rate, "name": "encoder"})
        alg.optimizer = type(alg.optimizer)(groups, lr=p.learning_rate)

    def _set_actor_frozen(self, frozen: bool) -> None:
        """Freezes (or thaws) the actor's parameters for the critic warm-up.

        PPO's adaptive schedule raises the learning rate while the frozen actor's KL is 0, so the rate is set
        back to the configured one when the actor thaws.
        """
        alg = self.runner.alg
        for prm in alg.get_policy().parameters():
            prm.requires_grad_(not frozen)
        if not frozen and self._actor_frozen:
            self.set_learning_rate(self.cfg.ppo.learning_rate)
        self._actor_frozen = frozen

    def _record(self, kw: dict) -> None:
        from dsr.kernels.reward import TERM_NAMES

        st = self.vec_env.drain_stats()
        steps = max(st["steps"], 1)
        prev_steps = self.rows[-1]["env_steps"] if self.rows else 0
        row = {"iteration": kw["it"], "env_steps": prev_steps + st["steps"],
               "wall_s": self._wall_before + time.perf_counter() - self._t0, "episodes": st["episodes"],
               "success_rate": st["successes"] / st["episodes"] if st["episodes"] else float("nan"),
               "mean_return": st["return_sum"] / st["episodes"] if st["episodes"] else float("nan"),
               "reward_per_step": float("nan"), "action_std": float(kw["action_std"].detach().mean()),
               "diverged": st["diverged"], "collect_s": kw["collect_time"], "learn_s": kw["learn_time"],
               "learning_rate": float(kw["learning_rate"]), "value_loss": float(kw["loss_dict"]["value"]),
               "surrogate_loss": float(kw["loss_dict"]["surrogate"]), "entropy": float(kw["loss_dict"]["entropy"]),
               "policy_kl": self._update_kl()}
        w = self.env.reward_fn.params
        weights = {"r_obj": w.w_obj, "r_hand": w.w_hand, "r_wrist": w.w_wrist, "r_contact": w.w_contact,
                   "p_col": w.w_penalty, "p_reg": w.w_penalty}
        for i, name in enumerate(TERM_NAMES):
            row[name] = st["terms_sum"][i] / steps
        row["reward_per_step"] = sum(weights[k] * row[k] for k in TERM_NAMES)
        self.rows.append(row)
        self._write_progress()
        if self._bar is not None:
            self._bar.update(1)
            self._bar.set_postfix(sr=f"{row['success_rate']:.2f}", ret=f"{row['mean_return']:.0f}",
                                  std=f"{row['action_std']:.2f}")

    def _update_kl(self) -> float:
        """The mean KL divergence from the iteration's rollout policy to the updated one, over the rollout's
        observations (the step PPO took, which its adaptive learning rate aims at desired_kl)."""
        alg = self.runner.alg
        storage, actor = alg.storage, alg.actor
        if getattr(storage, "distribution_params", None) is None or actor.is_recurrent:
            return float("nan")
        with torch.inference_mode():
            actor(storage.observations.flatten(0, 1), stochastic_output=True)
            old = tuple(p.flatten(0, 1) for p in storage.distribution_params)
            return float(actor.get_kl_divergence(old, actor.output_distribution_params).mean())

    def _write_progress(self) -> None:
        from dsr.io_utils import atomic_write_text

        if not self.is_main:
            return
        lines = [",".join(PROGRESS_COLUMNS)]
        for r in self.rows:
            lines.append(",".join(f"{r[c]:.6g}" if isinstance(r[c], float) else str(r[c]) for c in PROGRESS_COLUMNS))
        atomic_write_text(self.run_dir / "progress.csv", "\n".join(lines) + "\n")

    def _load_progress(self) -> None:
        path = self.run_dir / "progress.csv"
        if not path.is_file():
            return
        lines = path.read_text().strip().splitlines()
        header = lines[0].split(",")
        for line in lines[1:]:
            vals = dict(zip(header, line.split(",")))
            # a column the file lacks (written before it was recorded) resumes as NaN
            row = {c: (int(vals[c]) if c in ("iteration", "env_steps", "episodes", "diverged")
                       else float(vals.get(c, "nan"))) for c in PROGRESS_COLUMNS}
            self.rows.append(row)
        if self.rows:
            self._wall_before = self.rows[-1]["wall_s"]

    def resume(self, checkpoint: Path) -> int:
        """Loads a checkpoint (models, optimizer, iteration) onto this process's device; returns the next iteration
        to run."""
        self.runner.load(str(checkpoint), map_location=self.cfg.device)
        self.runner.current_learning_iteration += 1  # the checkpoint's iteration is complete
        self._load_progress()
        self.rows = [r for r in self.rows if r["iteration"] < self.runner.current_learning_iteration]
        return self.runner.current_learning_iteration

    def learn(self, iterations: int, max_wall_s: float | None = None) -> bool:
        """Runs ``iterations`` PPO iterations, or fewer: with ``max_wall_s``, the last is the first iteration that
        ends ``max_wall_s`` seconds or more after this call began; it is checkpointed as rsl-rl checkpoints the
        last iteration of a loop. Returns whether the wall-clock budget ended it."""
        if iterations <= 0:
            return False
        if max_wall_s is not None and not max_wall_s > 0:
            raise ValueError(f"max_wall_s: expected > 0 seconds, got {max_wall_s}")
        if self._progress:
            from tqdm import tqdm

            self._bar = tqdm(total=iterations, desc=f"teacher {self.cfg.task}/{self.cfg.action}", unit="it")
        self._t0 = time.perf_counter()
        self._max_wall_s = max_wall_s
        try:
            with contextlib.redirect_stdout(io.StringIO()):
                try:
                    self.runner.learn(iterations)
                except _WallBudgetReached:  # rsl-rl's end of the loop: the last iteration's checkpoint
                    r = self.runner
                    if r.logger.writer is not None:
                        r.save(os.path.join(r.logger.log_dir, f"model_{r.current_learning_iteration}.pt"))
                        r.logger.stop_logging_writer()
                    return True
            return False
        finally:
            self._max_wall_s = None
            if self._bar is not None:
                self._bar.close()
                self._bar = None


def _torchrun_ranks() -> tuple[int, int, int]:
    """(rank, local rank, world size) from torchrun's environment; (0, 0, 1) outside torchrun."""
    world = int(os.environ.get("WORLD_SIZE", "1"))
    if world <= 1:
        return 0, 0, 1
    return int(os.environ.get("RANK", "0")), int(os.environ.get("LOCAL_RANK", "0")), world


def _join_process_group(device: str, rank: int, world: int) -> bool:
    """Joins torchrun's process group: nccl for a CUDA device (made the current one), gloo for the CPU. Returns
    whether this call created it (False: one was joined already)."""
    import torch.distributed as dist

    if dist.is_initialized():
        return False
    if device.startswith("cuda"):
        torch.cuda.set_device(torch.device(device))
    dist.init_process_group(backend="nccl" if device.startswith("cuda") else "gloo", rank=rank, world_size=world)
    return True


def _barrier(world: int) -> None:
    """Waits for every rank (nothing outside torchrun)."""
    if world <= 1:
        return
    import torch.distributed as dist

    if dist.get_backend() == "nccl":
        dist.barrier(device_ids=[torch.cuda.current_device()])
    else:
        dist.barrier()


def train(cfg: RlConfig, run_dir, ablation: str = "full", progress: bool = True, reference_sampler=None,
          log=print, max_wall_s: float | None = None) -> Path:
    """Trains (or resumes) a teacher in ``run_dir`` up to ``cfg.iterations``, or (``max_wall_s``) until the first
    iteration that ends that many seconds after learning began (TeacherRunner.learn; a single process only, not
    under torchrun); returns the last checkpoint.

    Under torchrun (WORLD_SIZE > 1) every rank runs this with the same ``cfg``, the run's config: each checks
    it against the run folder's saved config, then trains with seed ``cfg.seed + RANK`` on ``cuda:LOCAL_RANK``
    (a CUDA ``cfg.device``; process group nccl) or the CPU (gloo), and resumes from the same last checkpoint.
    Rank 0 alone writes the run folder (config.yaml with ``cfg`` as given, the sim config, a generated bank,
    checkpoints, progress.csv, events); each rank logs one line with its rank, seed and first iteration.
    """
    from dsr.sim.config import save_sim_config

    run_dir = Path(run_dir)
    rank, local_rank, world = _torchrun_ranks()
    if max_wall_s is not None and not max_wall_s > 0:
        raise ValueError(f"max_wall_s: expected > 0 seconds, got {max_wall_s}")
    if max_wall_s is not None and world > 1:
        raise ValueError("max_wall_s: a wall-clock budget is for a single process (the ranks would stop at "
                         "different iterations); under torchrun use the iterations")
    # this process's config: the run's, with the rank's seed and device under torchrun
    device = (f"cuda:{local_rank}" if cfg.device.startswith("cuda") else cfg.device) if world > 1 else cfg.device
    own = dataclasses.replace(cfg, seed=cfg.seed + rank, device=device) if world > 1 else cfg
    own_group = _join_process_group(device, rank, world) if world > 1 else False
    try:
        last = latest_checkpoint(run_dir)
        if last is not None:
            saved = load_rl_config(run_dir / "config.yaml")
            diff = config_diff(rl_config_to_dict(saved), rl_config_to_dict(cfg))
            # only the iteration budget may change on resume
            diff = [d for d in diff if not d.startswith("iterations")]
            if diff:
                raise ValueError(f"resume: {run_dir} was trained with a different config ({'; '.join(diff[:5])}); "
                                 "use a new run folder or the same config")
        _barrier(world)  # every rank has read the run folder before rank 0 rewrites it

        def build_env():
            torch.manual_seed(own.seed)
            np.random.seed(own.seed)
            torch.set_num_threads(own.torch_threads)
            return make_env(own, run_dir, device=own.device, reference_sampler=reference_sampler,
                            device_env=uses_device_env(own))

        if rank == 0:  # a bank the references need is generated here, with the run's seed
            run_dir.mkdir(parents=True, exist_ok=True)
            save_rl_config(cfg, run_dir / "config.yaml")
            env, vec = build_env()
            save_sim_config(env.cfg, run_dir / "sim_config.yaml")
        _barrier(world)  # the other ranks read what rank 0 wrote
        if rank != 0:
            env, vec = build_env()
        try:
            runner = TeacherRunner(env, vec, own, run_dir, ablation=ablation, progress=progress, run_cfg=cfg)
            start = runner.resume(last) if last is not None else 0
            if last is None and cfg.init_checkpoint:
                runner.init_from(cfg.init_checkpoint)
            elif last is None and cfg.network.zero_init_actor_output:
                runner.zero_actor_output()
            if world > 1:
                log(f"rank {rank}/{world} ({torch.distributed.get_backend()}, {own.device}): seed {own.seed}, "
                    f"iterations {start} to {cfg.iterations - 1}" + (f" from {last.name}" if last is not None else ""))
            runner.set_curricula(start)
            if runner.learn(cfg.iterations - start, max_wall_s=max_wall_s):
                log(f"stopped after iteration {runner.runner.current_learning_iteration}: the wall-clock budget "
                    f"of {max_wall_s:g} s is spent")
        finally:
            env.close()
        _barrier(world)  # rank 0's last checkpoint is on disk before any rank looks for it
    finally:
        if own_group:
            import torch.distributed as dist

            dist.destroy_process_group()
    out = latest_checkpoint(run_dir)
    if out is None:
        raise RuntimeError(f"train: no checkpoint was written in {run_dir}")
    return out


def train_teacher(task: str = "bowl", action: str = "task_residual", profile="cpu", out=None,
                  iterations: int | None = None, num_envs: int | None = None, seed: int | None = None,
                  threads: int | None = None, device: str | None = None, backend: str | None = None,
                  device_env: str | None = None, references: str | None = None, bank=None, data=None, prior=None,
                  ablation: str = "full", init_from=None, resume: bool = False, progress: bool = True,
                  max_wall_s: float | None = None, log=print) -> Path:
    """``dsr rl train``: a teacher run from the options (each None: the profile's value), trained by ``train``;
    returns the last checkpoint.

    The config is the profile (a name or a YAML path) with the task, action and overrides; ``references`` /
    ``bank`` / ``data`` / ``prior`` set the references (``dsr.rl.config.reference_overrides``, ``prior`` its
    ``prior_checkpoint``), ``init_from`` a teacher checkpoint (or run folder: its last) to start from. ``out`` defaults to
    ``runs/rl/<task>_<action>_<profile>_s<seed>``. With ``resume``, a run folder holding a config and
    checkpoints continues with its saved config (``iterations`` may be raised); without it, a folder that holds
    checkpoints is refused (ValueError). ``max_wall_s`` ends training after the first iteration that ends that many
    seconds after learning began (``train``).
    """
    refs = reference_overrides(references, bank, data, prior_checkpoint=prior)
    out = Path(out or f"runs/rl/{task}_{action}_{profile}_s{seed or 0}")
    if init_from is not None and Path(init_from).is_dir():  # a run folder: its last checkpoint
        found = latest_checkpoint(Path(init_from))
        if found is None:
            raise ValueError(f"--init-from: {init_from} holds no model_*.pt checkpoint")
        init_from = str(found)
    if resume and (out / "config.yaml").is_file() and latest_checkpoint(out) is not None:
        cfg = load_rl_config(out / "config.yaml", iterations=iterations)
        log(f"resuming {out} from {latest_checkpoint(out).name}")
    else:
        cfg = load_rl_config(profile, task=task, action=action, seed=seed, num_envs=num_envs, iterations=iterations,
                             threads=threads, device=device, backend=backend, device_env=device_env,
                             references=refs or None, init_checkpoint=init_from)
        if latest_checkpoint(out) is not None and not resume:
            raise ValueError(f"--out: {out} already holds checkpoints; pass --resume to continue it or choose "
                             "another folder")
    t0 = time.perf_counter()
    ckpt = train(cfg, out, ablation=ablation, progress=progress, log=log, max_wall_s=max_wall_s)
    log(f"trained {cfg.task}/{cfg.action} ({cfg.profile}, seed {cfg.seed}) in {time.perf_counter() - t0:.1f} s: "
        f"{ckpt}")
    return ckpt
