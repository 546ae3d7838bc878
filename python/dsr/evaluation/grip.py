"""How hard a policy's hand squeezes while it holds the object: the torque its position actuators ask for.

A position actuator's force is ``kp (target - q) - kv qdot``, clamped to its force range. Where the demand
exceeds the range the joint already gives all it has, and a grasp that slips there cannot be saved by a target
deeper inside the object, only by other joints or other contacts. ``grip_torque_demand`` runs a teacher or
student on a bank, every Table 9 term at its nominal value but the hand's friction, pinned at each given value,
and reports, over the steps on which the object is lifted, how often each hand joint asks for more than its
limit.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
import torch

__all__ = ["GripDemand", "actuator_demand", "grip_torque_demand", "write_grip_table"]


def actuator_demand(model, actuator_ids, target, q, qdot) -> np.ndarray:
    """(..., A) |kp (target - q) - kv qdot| over the force limit of MuJoCo position actuators ``actuator_ids``
    (A,) of ``model``, for joint targets, positions and velocities (..., A): above 1 the actuator is clamped.
    A target outside a limited actuator's control range is clamped into it first, as MuJoCo does."""
    ids = np.asarray(actuator_ids)
    kp, kv = model.actuator_gainprm[ids, 0], -model.actuator_biasprm[ids, 2]
    lo, hi = model.actuator_ctrlrange[ids].T
    limited = model.actuator_ctrllimited[ids].astype(bool)
    target = np.where(limited, np.clip(target, lo, hi), target)
    return np.abs(kp * (target - q) - kv * np.asarray(qdot)) / model.actuator_forcerange[ids, 1]


@dataclass
class GripDemand:
    """One policy at one hand friction."""

    robot_friction: float
    #: fraction of all steps on which the object was lifted
    lifted_share: float
    #: (16,) per hand joint (hand order), the fraction of the lifted steps whose demand exceeds the force limit
    saturated_share: list
    #: (16,) per hand joint, the median demand over the force limit on the lifted steps
    median_demand: list
    episodes: int

    def to_json(self) -> dict:
        return asdict(self)


def grip_torque_demand(checkpoint, references: dict, frictions=(1.0, 0.8, 0.6), num_envs: int = 100,
                       lift_m: float = 0.03, seed: int = 0, threads: int = 1) -> list[GripDemand]:
    """The hand's torque demand of ``checkpoint`` on ``references`` (a references section, e.g.
    ``{"source": "bank", "bank": PATH}``), one episode per instance for each robot friction in ``frictions``.

    A step counts as lifted where the object's centre is more than ``lift_m`` above its height at the start.
    The demand uses the last substep's targets and the state after the policy step, and the instance's own
    gains (nominal here, as every term but the robot's friction is)."""
    from dsr.evaluation.harness import _eval_sim_overrides, load_policy
    from dsr.evaluation.sensitivity import nominal_parameters, randomize_only
    from dsr.rl.config import rl_config_from_dict
    from dsr.rl.train import ACTOR_GROUPS, make_env

    frictions = [float(f) for f in frictions]
    if not frictions or any(not np.isfinite(f) or f <= 0 for f in frictions):
        raise ValueError(f"grip_torque_demand: frictions must be positive and finite, got {frictions}")
    if lift_m <= 0:
        raise ValueError(f"grip_torque_demand: lift_m must be > 0, got {lift_m}")
    ck = torch.load(checkpoint, map_location="cpu", weights_only=False)
    if "dsr_config" not in ck:
        raise ValueError(f"{checkpoint}: not a dsr teacher or student checkpoint (no 'dsr_config')")
    student = ck.get("dsr_kind") == "student"
    nominal = nominal_parameters(checkpoint)
    out = []
    for friction in frictions:
        d = dict(ck["dsr_config"])
        d.update(num_envs=int(num_envs), seed=int(seed), threads=int(threads))
        d["references"] = {**d["references"], **references}
        pinned = {**randomize_only((), nominal), "robot_static_friction": [friction, friction]}
        d["sim"] = _eval_sim_overrides(d.get("sim", {}), {"randomization": pinned})
        env, vec = make_env(rl_config_from_dict(d, "grip_torque_demand"),
                            groups=ACTOR_GROUPS + ("priv",) + (("student",) if student else ()))
        try:
            policy = load_policy(checkpoint, vec)
            lay = env.layout
            z_adr = lay.object_qpos_adr[2]
            z0 = env.backend.qpos()[:, z_adr].copy()
            obs = vec.get_observations()
            demand, lifted = [], []
            for _ in range(int(env.episode_length().min()) - 1):  # within every instance's first episode
                with torch.inference_mode():
                    obs = vec.step(policy(obs))[0]
                q, qd = env.backend.qpos()[:, lay.hand_qpos_adr], env.backend.qvel()[:, lay.hand_qvel_adr]
                target = np.asarray(env.joint_target[:, 7:], dtype=np.float64)
                demand.append(actuator_demand(env.model, lay.actuator_ids[7:], target, q, qd))
                lifted.append(env.backend.qpos()[:, z_adr] - z0 > lift_m)
        finally:
            env.close()
        demand_tn, lifted_tn = np.stack(demand), np.stack(lifted)  # (T, N, 16), (T, N)
        held = demand_tn[lifted_tn]  # (steps lifted, 16)
        out.append(GripDemand(
            robot_friction=friction, lifted_share=float(lifted_tn.mean()),
            saturated_share=((held >= 1.0).mean(axis=0) if len(held) else np.zeros(16)).tolist(),
            median_demand=(np.median(held, axis=0) if len(held) else np.zeros(16)).tolist(),
            episodes=int(num_envs)))
    return out


def write_grip_table(results: list[GripDemand], joint_names, out_md) -> str:
    """A markdown table: a row per friction, a column per hand joint (saturated share / median demand)."""
    from dsr.io_utils import atomic_write_text

    names = list(joint_names)
    lines = ["| robot friction | lifted steps | " + " | ".join(names) + " |", "|---:|---:|" + "---:|" * len(names)]
    for r in results:
        cells = [f"{s:.2f} / {d:.2f}" for s, d in zip(r.saturated_share, r.median_demand)]
        lines.append(f"| {r.robot_friction:g} | {r.lifted_share:.3f} | " + " | ".join(cells) + " |")
    lines += ["", "Each joint: the share of the lifted steps on which its torque demand exceeds its force limit / "
              "the median demand over the limit on those steps.", ""]
    md = "\n".join(lines)
    atomic_write_text(out_md, md)
    return md
