"""The teacher's networks as rsl-rl-lib 5.5.1 models (``class_name: "dsr.rl.models:TeacherModel"``).

``TeacherModel`` is rsl-rl's ``MLPModel`` with one addition: the observation group named ``intrinsics_group``
(the object intrinsics e, 8) goes through the intrinsic encoder mu ([128, 64] ELU -> 16, Table 7) and the MLP
sees z_dyna = mu(e) in its place. Observation normalization (rsl-rl's EmpiricalNormalization) applies to the raw
concatenation first, e included. The actor uses it on (e, p_hand, p_arm, b, f, tau_hat); the critic is a plain
MLP on (priv, p_hand, p_arm, b, f, tau_hat, e). Without the intrinsics group in its inputs (the "w/o dynamics"
ablation) the model is exactly an MLPModel.
"""
from __future__ import annotations

import torch
from rsl_rl.models import MLPModel
from rsl_rl.modules import MLP
from tensordict import TensorDict

__all__ = ["TeacherModel", "MeanActionEnsemble", "check_ensemble_members"]


class TeacherModel(MLPModel):
    """MLPModel with an intrinsic encoder on one observation group.

    Args (beyond MLPModel's):
        intrinsics_group: the group encoded by mu (None or absent from the inputs: no encoder).
        encoder_hidden_dims: mu's hidden widths; latent_dim: z_dyna's size.
    """

    def __init__(self, obs: TensorDict, obs_groups: dict, obs_set: str, output_dim: int,
                 intrinsics_group: str | None = "e", encoder_hidden_dims=(128, 64), latent_dim: int = 16,
                 activation: str = "elu", **kwargs):
        self._intrinsics_group = intrinsics_group if intrinsics_group in obs_groups[obs_set] else None
        self._encoder_cfg = (tuple(encoder_hidden_dims), int(latent_dim), activation)
        self._intrinsics_cols = None
        if self._intrinsics_group is not None:
            start = 0
            for g in obs_groups[obs_set]:
                width = obs[g].shape[-1]
                if g == self._intrinsics_group:
                    self._intrinsics_cols = (start, start + width)
                start += width
        super().__init__(obs, obs_groups, obs_set, output_dim, activation=activation, **kwargs)

    def _get_latent_dim(self) -> int:
        if self._intrinsics_cols is None:
            return self.obs_dim
        hidden, latent, activation = self._encoder_cfg
        lo, hi = self._intrinsics_cols
        # built here because MLPModel.__init__ sizes its MLP from this value
        self.intrinsic_encoder = MLP(hi - lo, latent, list(hidden), activation)
        return self.obs_dim - (hi - lo) + latent

    def get_latent(self, obs: TensorDict, masks=None, hidden_state=None) -> torch.Tensor:
        x = super().get_latent(obs, masks, hidden_state)
        if self._intrinsics_cols is None:
            return x
        lo, hi = self._intrinsics_cols
        return torch.cat([x[..., :lo], self.intrinsic_encoder(x[..., lo:hi]), x[..., hi:]], dim=-1)

    def z_dyna(self, obs: TensorDict) -> torch.Tensor:
        """z_dyna = mu(e) (B, latent_dim) from the normalized observations: the student's dynamics target."""
        if self._intrinsics_cols is None:
            raise ValueError("z_dyna: this model has no intrinsics group (the w/o dynamics ablation)")
        x = MLPModel.get_latent(self, obs)
        lo, hi = self._intrinsics_cols
        return self.intrinsic_encoder(x[..., lo:hi])

    def as_jit(self):
        raise NotImplementedError("TeacherModel: the teacher is not exported; export the student (dsr.deploy)")

    def as_onnx(self, verbose: bool = False):
        raise NotImplementedError("TeacherModel: the teacher is not exported; export the student (dsr.deploy)")


class MeanActionEnsemble:
    """The mean action of policies that read the same observations: teachers of one recipe trained from
    different seeds fail on different references (docs/rl.md, "Session 7"), and their mean action removes part
    of that spread. A policy is any callable obs -> (N, num_actions) tensor (a TeacherModel, or the inference
    policy of rsl-rl's runner); each applies its own observation normalizer."""

    def __init__(self, members):
        self.members = list(members)
        if not self.members:
            raise ValueError("MeanActionEnsemble: expected at least one policy")

    def __call__(self, obs) -> torch.Tensor:
        return torch.stack([m(obs) for m in self.members]).mean(dim=0)


def check_ensemble_members(members) -> None:
    """ValueError unless every member, given as (name, checkpoint dict), is a teacher with the first one's task,
    action representation and ablation (so the same observation layout and action meaning)."""
    def role(ck):
        stage = "student" if ck.get("dsr_kind") == "student" else "teacher"
        return ck["dsr_config"]["task"], ck["dsr_config"]["action"], ck.get("dsr_ablation", "full"), stage

    roles = [(name, *role(ck)) for name, ck in members]
    first = roles[0]
    for m in roles:
        if m[4] != "teacher":
            raise ValueError(f"ensemble: {m[0]} is a {m[4]}; expected teacher checkpoints only (a student's "
                             "recurrent history is its own)")
        if m[1:4] != first[1:4]:
            raise ValueError(f"ensemble: {m[0]} is {m[1]}/{m[2]}/{m[3]} but {first[0]} is "
                             f"{first[1]}/{first[2]}/{first[3]}; expected one task, action representation and "
                             "ablation (task/action/ablation)")
