"""rsl-rl ``VecEnv`` adapter for the device-resident environment (dsr.sim.device_env.DeviceDexEnv): the same
observation groups, statistics and extras as dsr.sim.rslrl.RslRlVecEnv, with the tensors passed straight
through on the environment's device (float32 groups, no NumPy round trip per step).

Statistics accumulate as device tensors; ``drain_stats()`` converts them to Python numbers (one host read per
call, e.g. once per training iteration). ``extras["log"]`` holds 0-d device tensors (rsl-rl accepts tensors).
"""
from __future__ import annotations

import torch
from rsl_rl.env import VecEnv
from tensordict import TensorDict

from dsr.kernels.reward import TERM_NAMES
from dsr.sim.device_env import DeviceDexEnv
from dsr.sim.rslrl import BLOCKS, GROUP_DIMS

__all__ = ["DeviceRslRlVecEnv", "GROUP_DIMS", "BLOCKS"]


class DeviceRslRlVecEnv(VecEnv):
    """Wraps a DeviceDexEnv; actions are (N, 18) tensors in [-1, 1] (clipped by the environment) on any device.

    Args:
        env: the DeviceDexEnv.
        groups: observation groups to build (dsr.sim.rslrl.GROUP_DIMS).
        reward_scale: the learner's reward = reward_scale x the environment's.
    """

    def __init__(self, env: DeviceDexEnv, groups=("actor", "teacher", "critic", "student"), reward_scale: float = 1.0):
        unknown = set(groups) - set(GROUP_DIMS)
        if unknown:
            raise ValueError(f"groups: unknown {sorted(unknown)}; known: {sorted(GROUP_DIMS)}")
        if not reward_scale > 0:
            raise ValueError(f"reward_scale: expected > 0, got {reward_scale}")
        self.reward_scale = float(reward_scale)
        self.groups = tuple(groups)
        self.env = env
        self.num_envs = env.num_envs
        self.num_actions = env.num_actions
        self.device = env.device
        self.cfg = {"task": env.cfg.task, "representation": env.cfg.action.representation}
        self.max_episode_length = int(env.episode_length().max())
        self.episode_length_buf = env.t.clone()
        self.drain_stats()

    def drain_stats(self) -> dict:
        """The statistics since the last call (as RslRlVecEnv.drain_stats: Python numbers, terms a NumPy array),
        then zeroed."""
        out = getattr(self, "stats", None)
        if out is not None:
            out = {k: (v.detach().cpu().numpy() if k == "terms_sum" else (v if isinstance(v, int) else v.item()))
                   for k, v in out.items()}
        z = lambda dtype: torch.zeros((), dtype=dtype, device=self.device)  # noqa: E731
        self.stats = {"episodes": z(torch.int64), "successes": z(torch.int64), "return_sum": z(torch.float64),
                      "steps": 0, "diverged": z(torch.int64),
                      "terms_sum": torch.zeros(len(TERM_NAMES), dtype=torch.float64, device=self.device)}
        return out

    def _groups(self, obs: dict) -> TensorDict:
        f32 = lambda x: x.to(torch.float32)  # noqa: E731
        actor = torch.cat([obs["e"], obs["p_hand"], obs["p_arm"], obs["b"], obs["f"], obs["tau_hat"]], dim=1)
        out = {"actor": actor, "teacher": actor, **{k: obs[k] for k in BLOCKS}}
        if "critic" in self.groups:
            out["critic"] = torch.cat([obs["priv"], actor], dim=1)
        if "student" in self.groups:
            out["student"] = torch.cat([obs["p_hand"], obs["p_arm"], obs["tau_hat"],
                                        self.env.history().reshape(self.num_envs, -1)], dim=1)
        return TensorDict({k: f32(out[k]) for k in self.groups}, batch_size=[self.num_envs], device=self.device)

    def get_observations(self) -> TensorDict:
        return self._groups(self.env.observe())

    def step(self, actions: torch.Tensor):
        obs, reward, done, info = self.env.step(actions.detach())
        self.last_info = info
        self.episode_length_buf = self.env.t.clone()
        terms = info["reward_terms"]
        st = self.stats
        st["episodes"] += done.sum()
        st["successes"] += info["success"].sum()
        st["return_sum"] += info["episode_return"].sum().to(torch.float64)
        st["steps"] += self.num_envs
        st["diverged"] += info["num_diverged"]
        st["terms_sum"] += terms.sum(dim=0).to(torch.float64)
        log = {"/num_diverged": info["num_diverged"].to(torch.float32), "/warnings": float(info["warnings"]),
               **{f"/reward/{k}": terms[:, i].mean() for i, k in enumerate(TERM_NAMES)}}
        if info["any_done"]:  # known on the host already (the environment's one read per step)
            log["/success"] = info["success"][done].to(torch.float32).mean()
        extras = {"time_outs": info["time_outs"], "log": log}
        return (self._groups(obs), (reward * self.reward_scale).to(torch.float32), done.to(torch.long), extras)
