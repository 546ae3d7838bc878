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

__all__ = ["TeacherModel", "MeanActionEnsemble", "check_ensemble_members", "fold_intrinsics", "intrinsic_encoder",
           "blind_intrinsics", "intrinsics_never_varied"]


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
    different seeds fail on different references (docs/experiments.md, "Ensembles of teachers and their
    students"), and their mean action removes part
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


def intrinsic_encoder(actor_state: dict, network) -> torch.nn.Module:
    """A Full teacher's encoder mu (e -> z_dyna) as a stand-alone MLP, loaded from its actor state dict
    (TeacherModel's ``intrinsic_encoder.*``); ``network`` is the run's NetworkConfig (widths and activation)."""
    prefix = "intrinsic_encoder."
    weights = {k[len(prefix):]: v for k, v in actor_state.items() if k.startswith(prefix)}
    if not weights:
        raise ValueError("intrinsic_encoder: the actor has no intrinsic_encoder (not a Full teacher)")
    width_e = weights["0.weight"].shape[1]
    encoder = MLP(width_e, network.latent_dim, list(network.encoder_hidden_dims), network.activation)
    encoder.load_state_dict(weights)
    return encoder


def _normalized_intrinsics(state: dict, e, cols: tuple[int, int], eps: float, who: str):
    """(e as a (hi - lo,) tensor, e through the state's observation normalizer); ValueError on a wrong shape."""
    lo, hi = cols
    mean, std = state["obs_normalizer._mean"][0, lo:hi], state["obs_normalizer._std"][0, lo:hi]
    e = torch.as_tensor(e, dtype=mean.dtype).reshape(-1)
    if e.shape != mean.shape:
        raise ValueError(f"{who}: e has shape {tuple(e.shape)}, expected ({hi - lo},)")
    return e, (e - mean) / (std + eps)


def fold_intrinsics(state: dict, e: torch.Tensor, cols: tuple[int, int], encoder: torch.nn.Module | None = None,
                    eps: float = 1e-2) -> dict:
    """The state dict of the same network without the intrinsics input e, for one fixed value of e.

    The w/o dynamics ablation drops e (and z_dyna = mu(e)) from the inputs. At a fixed e (no randomization: the
    nominal object), the first layer's response to it is a constant, so folding that constant into the first
    bias gives a network without e that computes exactly what the full one does: a Full teacher becomes an
    exact starting point for a w/o dynamics fine-tune, with no other difference between the two.

    Args:
        state: an actor (TeacherModel) or critic (MLPModel) state dict with an ``obs_normalizer`` and ``mlp``.
        e: (8,) the raw intrinsics (before normalization) to fold in.
        cols: (lo, hi): e's columns in the network's observation vector.
        encoder: mu for an actor (its first layer then reads z_dyna at column lo); None for a critic (the first
            layer reads the normalized e itself).
        eps: the normalizer's eps (rsl-rl EmpiricalNormalization: (x - mean) / (std + eps)).
    """
    lo, hi = cols
    e, x = _normalized_intrinsics(state, e, cols, eps, "fold_intrinsics")
    with torch.no_grad():
        feature = encoder(x[None])[0] if encoder is not None else x
    w, b = state["mlp.0.weight"], state["mlp.0.bias"]
    width = feature.shape[0]
    keep = [c for c in range(w.shape[1]) if not lo <= c < lo + width]
    out = {k: v for k, v in state.items() if not k.startswith("intrinsic_encoder.")}
    out["mlp.0.weight"] = w[:, keep].clone()
    out["mlp.0.bias"] = b + w[:, lo:lo + width] @ feature
    obs_keep = [c for c in range(state["obs_normalizer._mean"].shape[1]) if not lo <= c < hi]
    for k in ("obs_normalizer._mean", "obs_normalizer._var", "obs_normalizer._std"):
        out[k] = state[k][:, obs_keep].clone()
    return out


def intrinsics_never_varied(actor_state: dict, cols: tuple[int, int]) -> bool:
    """Whether a Full teacher's training saw one e only (randomization off): its normalizer's std of e is 0.

    Such a teacher has no learned response to e: its first layer reads any other e divided by the normalizer's
    eps (~100x amplified), so under randomization it acts on an artefact of its normalizer, not on the object.
    Its evaluation there holds e at its training value (blind_intrinsics), which is what it was trained on.
    """
    lo, hi = cols
    std = actor_state.get("obs_normalizer._std")
    return std is not None and "intrinsic_encoder.0.weight" in actor_state and bool((std[0, lo:hi] == 0).all())


def blind_intrinsics(state: dict, e: torch.Tensor, cols: tuple[int, int], encoder_prefix: str | None = None,
                     e_std: torch.Tensor | None = None, eps: float = 1e-2) -> dict:
    """The state dict of the same network made blind to e: it computes, for every e, what it computed at ``e``.

    A teacher trained without randomization never saw e vary, so its response to other values is arbitrary
    (and its normalizer's std of e is ~0, so a randomized e reaches it ~100x amplified). Zeroing the first
    weights that read e and folding their response at ``e`` into the bias removes that response: the Full
    teacher then starts a randomized fine-tune acting exactly as the w/o dynamics teacher folded from it
    (fold_intrinsics), and any gain of Full over w/o dynamics is what it learns from e.

    Args:
        state: an actor (TeacherModel) or critic (MLPModel) state dict.
        e: (8,) raw intrinsics to keep the response of (the nominal object).
        cols: (lo, hi): e's columns in the observation vector.
        encoder_prefix: "intrinsic_encoder." for an actor (mu's first layer reads e); None for a critic (the
            MLP's first layer reads e at columns lo:hi).
        e_std: (8,) the std the normalizer starts from for e (e.g. that of the randomization ranges), its mean
            set to ``e``; the network's output does not depend on them, only its later learning does.
    """
    lo, hi = cols
    e, x = _normalized_intrinsics(state, e, cols, eps, "blind_intrinsics")
    out = dict(state)
    if encoder_prefix is not None:
        w, b = state[f"{encoder_prefix}0.weight"], state[f"{encoder_prefix}0.bias"]
        out[f"{encoder_prefix}0.bias"] = b + w @ x
        out[f"{encoder_prefix}0.weight"] = torch.zeros_like(w)
    else:
        w, b = state["mlp.0.weight"], state["mlp.0.bias"]
        out["mlp.0.bias"] = b + w[:, lo:hi] @ x
        out["mlp.0.weight"] = w.clone()
        out["mlp.0.weight"][:, lo:hi] = 0.0
    if e_std is not None:
        e_std = torch.as_tensor(e_std, dtype=e.dtype).reshape(-1)
        for key, value in (("_mean", e), ("_std", e_std), ("_var", e_std ** 2)):
            out[f"obs_normalizer.{key}"] = state[f"obs_normalizer.{key}"].clone()
            out[f"obs_normalizer.{key}"][0, lo:hi] = value
    return out
