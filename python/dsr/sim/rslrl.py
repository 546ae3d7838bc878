"""rsl-rl (``rsl-rl-lib==5.5.1``) ``VecEnv`` adapter for DexEnv, with TensorDict observation groups.

Groups (float32 (N, D) tensors; the blocks are those of dsr.sim.env, Table 8):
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

Episode statistics (returns, successes, reward terms, divergences) accumulate in ``stats`` until ``drain_stats()``.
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
    """Wraps a DexEnv; actions are torch tensors (N, num_actions) in [-1, 1] (clipped by the environment)."""

    def __init__(self, env: DexEnv, device: str = "cpu", groups=("actor", "teacher", "critic", "student"),
                 reward_scale: float = 1.0):
        unknown = set(groups) - set(GROUP_DIMS)
        if unknown:
            raise ValueError(f"groups: unknown {sorted(unknown)}; known: {sorted(GROUP_DIMS)}")
        if not reward_scale > 0:
            raise ValueError(f"reward_scale: expected > 0, got {reward_scale}")
        self.reward_scale = float(reward_scale)  # the learner's reward = reward_scale x the environment's
        self.groups = tuple(groups)  # "student" costs an ordered copy of the (N, 30, 67) history per step
        self.env = env
        self.num_envs = env.num_envs
        self.num_actions = max(env.num_actions, 1)  # kinematic retargeting: a dummy 1-D action, ignored
        self.device = device
        self.cfg = {"task": env.cfg.task, "representation": env.cfg.action.representation}
        self.max_episode_length = int(env.episode_length().max())
        self.episode_length_buf = torch.zeros(self.num_envs, dtype=torch.long, device=device)
        self.drain_stats()

    def drain_stats(self) -> dict:
        """The statistics since the last call (episodes ended, their summed returns and successes, summed reward
        terms per step and instance, steps, divergences), then zeroed."""
        out = getattr(self, "stats", None)
        self.stats = {"episodes": 0, "successes": 0, "return_sum": 0.0, "steps": 0, "diverged": 0,
                      "terms_sum": np.zeros(len(TERM_NAMES))}
        return out

    def _groups(self, obs: dict) -> TensorDict:
        actor = np.concatenate([obs["e"], obs["p_hand"], obs["p_arm"], obs["b"], obs["f"], obs["tau_hat"]], axis=1)
        critic = np.concatenate([obs["priv"], actor], axis=1)
        t = lambda x: torch.as_tensor(x, dtype=torch.float32, device=self.device)  # noqa: E731
        out = {"actor": actor, "teacher": actor, "critic": critic, **{k: obs[k] for k in BLOCKS}}
        if "student" in self.groups:
            out["student"] = np.concatenate([obs["p_hand"], obs["p_arm"], obs["tau_hat"],
                                             self.env.history().reshape(self.num_envs, -1)], axis=1)
        return TensorDict({k: t(out[k]) for k in self.groups}, batch_size=[self.num_envs], device=self.device)

    def get_observations(self) -> TensorDict:
        return self._groups(self.env.observe())

    def step(self, actions: torch.Tensor):
        a = actions.detach().to("cpu", torch.float64).numpy()
        if self.env.num_actions == 0:
            a = np.zeros((self.num_envs, 0))
        obs, reward, done, info = self.env.step(a)
        self.last_info = info  # the environment's step info (per-instance metrics), for evaluation
        self.episode_length_buf = torch.as_tensor(self.env.t, dtype=torch.long, device=self.device)
        terms = info["reward_terms"]
        st = self.stats
        st["episodes"] += int(done.sum())
        st["successes"] += int(info["success"].sum())
        st["return_sum"] += float(info["episode_return"].sum())
        st["steps"] += self.num_envs
        st["diverged"] += int(info["num_diverged"])
        st["terms_sum"] += terms.sum(axis=0)
        log = {"/num_diverged": float(info["num_diverged"]), "/warnings": float(info["warnings"]),
               **{f"/reward/{k}": float(terms[:, i].mean()) for i, k in enumerate(TERM_NAMES)}}
        if done.any():
            log["/success"] = float(info["success"][done].mean())
        extras = {"time_outs": torch.as_tensor(info["time_outs"], device=self.device), "log": log}
        return (self._groups(obs), torch.as_tensor(reward * self.reward_scale, dtype=torch.float32, device=self.device),
                torch.as_tensor(done, dtype=torch.long, device=self.device), extras)
