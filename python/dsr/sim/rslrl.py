"""rsl-rl (``rsl-rl-lib==5.5.1``) ``VecEnv`` adapter for the environment (dsr.sim.env.DexEnv on either kernel set),
with TensorDict observation groups.

Groups (float32 (N, D) tensors; the blocks are those of dsr.sim.observations, Table 8):
- ``actor``   (165): e 8, p_hand 44, p_arm 23, b 11, f 33, tau_hat 46 -- the teacher actor's input (the
  intrinsic encoder z = mu(e) is part of the policy network, so e is given raw);
- ``teacher`` (165): the same as ``actor`` (for distillation: the teacher's input);
- ``critic``  (222): priv 57 followed by the ``actor`` blocks;
- ``student`` (113 + 30 * 67 = 2123): p_hand 44, p_arm 23, tau_hat 46, then the flattened full-body history
  H_full (30, 67) oldest first (its last 44 columns per step are H_hand).
- one group per Table 8 block: ``e`` (8), ``p_hand`` (44), ``p_arm`` (23), ``b`` (11), ``f`` (33), ``tau_hat``
  (46), ``priv`` (57), so that a model can pick (and an ablation drop) blocks by name.
Use e.g. ``obs_groups = {"actor": ["actor"], "critic": ["critic"]}`` for PPO and
``{"student": ["student"], "teacher": ["teacher"]}`` for distillation.

The boundary: the host kernel set's NumPy arrays become torch tensors here (actions go back as float64 NumPy);
a device environment's tensors pass straight through (no NumPy round trip per step).

Episode statistics (returns, successes, reward terms, divergences) accumulate in ``stats`` until
``drain_stats()``, in the environment's namespace (NumPy numbers, or device tensors: one host read per drain, e.g.
once per training iteration); ``drain_stats()`` returns Python numbers. ``extras["log"]`` holds Python floats on
the host and 0-d device tensors on a device (rsl-rl accepts both).
"""
from __future__ import annotations

import numpy as np
import torch
from rsl_rl.env import VecEnv
from tensordict import TensorDict

from dsr.kernels.reward import TERM_NAMES
from dsr.sim.env import DexEnv

__all__ = ["RslRlVecEnv", "GROUP_DIMS", "BLOCKS"]

BLOCKS = ("e", "p_hand", "p_arm", "b", "f", "tau_hat", "priv")
GROUP_DIMS = {"actor": 165, "teacher": 165, "critic": 222, "student": 113 + 30 * 67,
              "e": 8, "p_hand": 44, "p_arm": 23, "b": 11, "f": 33, "tau_hat": 46, "priv": 57}


class RslRlVecEnv(VecEnv):
    """Wraps a DexEnv (host or device kernels); actions are torch tensors (N, num_actions) in [-1, 1] (clipped by
    the environment).

    Args:
        env: the DexEnv (or DeviceDexEnv).
        device: the learner's torch device (None: the environment's device, else the CPU).
        groups: observation groups to build (GROUP_DIMS).
        reward_scale: the learner's reward = reward_scale x the environment's.
        success_bonus: added to the environment's reward (before the scale) at the step where an episode ends
            meeting the task's success criterion (0: off).
        bootstrap_time_outs: pass ``time_outs`` to rsl-rl, which then adds gamma x V(s) at a time-out as if the
            episode went on; false ends the episode there (the reference's end is the task's horizon).
    """

    def __init__(self, env: DexEnv, device=None, groups=("actor", "teacher", "critic", "student"),
                 reward_scale: float = 1.0, success_bonus: float = 0.0, bootstrap_time_outs: bool = True):
        unknown = set(groups) - set(GROUP_DIMS)
        if unknown:
            raise ValueError(f"groups: unknown {sorted(unknown)}; known: {sorted(GROUP_DIMS)}")
        if not reward_scale > 0:
            raise ValueError(f"reward_scale: expected > 0, got {reward_scale}")
        if not (np.isfinite(success_bonus) and success_bonus >= 0):
            raise ValueError(f"success_bonus: expected a finite bonus >= 0, got {success_bonus}")
        self.reward_scale = float(reward_scale)  # the learner's reward = reward_scale x the environment's
        self.success_bonus = float(success_bonus)
        self.bootstrap_time_outs = bool(bootstrap_time_outs)
        self.groups = tuple(groups)  # "student" costs an ordered copy of the (N, 30, 67) history per step
        self.env = env
        self.native = env.device is not None  # the environment's arrays are torch tensors already
        self.num_envs = env.num_envs
        self.num_actions = max(env.num_actions, 1)  # kinematic retargeting: a dummy 1-D action, ignored
        self.device = device if device is not None else (env.device if self.native else "cpu")
        # casts of the statistics and logs: float64 / float32 tensors and 0-d tensors on a device, NumPy numbers
        # and Python floats on the host
        self._casts = ((lambda x: x.to(torch.float64)), (lambda x: x.to(torch.float32)), (lambda x: x)) \
            if self.native else ((lambda x: x), (lambda x: x), float)
        self.cfg = {"task": env.cfg.task, "representation": env.cfg.action.representation}
        self.max_episode_length = int(env.episode_length().max())
        self.episode_length_buf = self._tensor(env.t).clone()
        self.drain_stats()

    def _tensor(self, x) -> torch.Tensor:
        """An environment array as a tensor on the learner's device (host arrays converted, tensors moved only
        when the devices differ)."""
        return (x if isinstance(x, torch.Tensor) else torch.as_tensor(x)).to(self.device)

    def drain_stats(self) -> dict:
        """The statistics since the last call (episodes ended, their summed returns and successes, summed reward
        terms per step and instance, steps, divergences) as Python numbers (terms a NumPy array), then zeroed."""
        out = getattr(self, "stats", None)
        if out is not None:
            host = lambda v: v.detach().cpu().numpy() if isinstance(v, torch.Tensor) else np.asarray(v)  # noqa: E731
            out = {"episodes": int(host(out["episodes"])), "successes": int(host(out["successes"])),
                   "return_sum": float(host(out["return_sum"])), "steps": int(out["steps"]),
                   "diverged": int(host(out["diverged"])), "terms_sum": host(out["terms_sum"]).astype(np.float64)}
        if self.native:
            z = lambda dtype: torch.zeros((), dtype=dtype, device=self.env.device)  # noqa: E731
            self.stats = {"episodes": z(torch.int64), "successes": z(torch.int64), "return_sum": z(torch.float64),
                          "steps": 0, "diverged": z(torch.int64),
                          "terms_sum": torch.zeros(len(TERM_NAMES), dtype=torch.float64, device=self.env.device)}
        else:
            self.stats = {"episodes": 0, "successes": 0, "return_sum": 0.0, "steps": 0, "diverged": 0,
                          "terms_sum": np.zeros(len(TERM_NAMES))}
        return out

    def _groups(self, obs: dict) -> TensorDict:
        obs = {k: self._tensor(obs[k]) for k in BLOCKS}
        actor = torch.cat([obs["e"], obs["p_hand"], obs["p_arm"], obs["b"], obs["f"], obs["tau_hat"]], dim=1)
        out = {"actor": actor, "teacher": actor, **obs}
        if "critic" in self.groups:
            out["critic"] = torch.cat([obs["priv"], actor], dim=1)
        if "student" in self.groups:
            out["student"] = torch.cat([obs["p_hand"], obs["p_arm"], obs["tau_hat"],
                                        self._tensor(self.env.history()).reshape(self.num_envs, -1)], dim=1)
        return TensorDict({k: out[k].to(torch.float32) for k in self.groups}, batch_size=[self.num_envs],
                          device=self.device)

    def get_observations(self) -> TensorDict:
        return self._groups(self.env.observe())

    def step(self, actions: torch.Tensor):
        a = actions.detach()
        if not self.native:
            a = np.zeros((self.num_envs, 0)) if self.env.num_actions == 0 else a.to("cpu", torch.float64).numpy()
        obs, reward, done, info = self.env.step(a)
        self.last_info = info  # the environment's step info (per-instance metrics), for evaluation
        self.episode_length_buf = self._tensor(self.env.t).clone()
        terms = info["reward_terms"]
        f64, f32, log_value = self._casts
        # reductions in the environment's namespace (NumPy numbers, or device tensors: no host read per step)
        st = self.stats
        st["episodes"] += done.sum()
        st["successes"] += info["success"].sum()
        st["return_sum"] += f64(info["episode_return"].sum())
        st["steps"] += self.num_envs
        st["diverged"] += info["num_diverged"]
        st["terms_sum"] += f64(terms.sum(0))
        log = {"/num_diverged": log_value(f32(info["num_diverged"])), "/warnings": float(info["warnings"]),
               **{f"/reward/{k}": log_value(terms[:, i].mean()) for i, k in enumerate(TERM_NAMES)}}
        if info["any_done"]:  # known on the host already (on a device: the environment's one read per step)
            log["/success"] = log_value(f32(info["success"][done]).mean())
        # rsl-rl bootstraps the value at the steps named in ``time_outs``; without the key, a time-out ends the
        # return as a termination does
        extras = {"time_outs": self._tensor(info["time_outs"]), "log": log} if self.bootstrap_time_outs \
            else {"log": log}
        reward = self._tensor(reward)
        if self.success_bonus:
            reward = reward + self.success_bonus * self._tensor(info["success"]).to(reward.dtype)
        return (self._groups(obs), (reward * self.reward_scale).to(torch.float32),
                self._tensor(done).to(torch.long), extras)
