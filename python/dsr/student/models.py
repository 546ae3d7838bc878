"""The deployable student (Sec. 3.4, Table 7): GRU adaptation modules over the proprioceptive histories and the
teacher's actor MLP on (z_hat_dyna, p_hand, p_arm, b_hat, f_hat, tau_hat).

The student reads ONE input, the ``student`` observation group of dsr.sim.rslrl (B, 2123) float32:
``p_hand`` 44 | ``p_arm`` 23 | ``tau_hat`` 46 | H_full (30, 67) flattened, oldest row first, each row
[p_arm 23, p_hand 44] (H_hand = the last 44 columns of each row). Nothing privileged (e, b, f, priv) is an input.

- phi_con: GRU over H_hand (30 x 44) -> b_hat (11 logits; sigmoid, threshold 0.5) and f_hat (33);
- phi_dyn: GRU over H_full (30 x 67) -> z_hat_dyna (latent_dim, 16 in the paper);
  both: hidden 32, 2 layers, a linear head on the last step's output.
- The actor is a copy of the teacher's MLP, fed in exactly the teacher's input layout (its ``obs_groups`` order,
  z_dyna in place of e): the shared blocks (p_hand, p_arm, tau_hat) and the predicted b_hat, f_hat go through the
  teacher's frozen observation normalizer (its per-column mean and std), z_hat_dyna enters as the encoder's output
  z_dyna = mu(norm(e)) would. The histories are normalized with the teacher's p_arm / p_hand statistics.

Why the GRUs run over the whole window at every step (zero initial hidden state, nothing carried across steps):
the environment hands over the complete 30-step window each step (refilled with the first proprioception at a
reset), so the window already is the memory. Carrying a hidden state instead would need it reset on done
(a second reset path that can disagree with the history's), truncated back-propagation over rollouts, and a
stateful export; a window-GRU is a pure function of the current observation: per-instance episode boundaries are
exactly the history's, minibatches can be shuffled transitions, and the exported module is stateless.
Cost: 30 GRU steps per policy step, (B, 30, 67) -> 32, small against the physics.

Ablations (Table 3) follow the teacher's input groups: no ``e`` (w/o dynamics): no phi_dyn; no ``b``/``f``
(w/o contact, the RMA equivalent): no phi_con.
"""
from __future__ import annotations

import copy

import torch
from torch import nn

__all__ = ["HISTORY_LEN", "PROPRIO_DIM", "STUDENT_DIM", "STUDENT_LAYOUT", "PRIVILEGED_GROUPS", "ZONE_GROUPS",
           "GROUP_WIDTHS", "HistoryGRU", "StudentPolicy", "DeployableStudent", "split_student_obs"]

HISTORY_LEN = 30
PROPRIO_DIM = 67  #: one history row: [p_arm 23, p_hand 44]
GROUP_WIDTHS = {"e": 8, "p_hand": 44, "p_arm": 23, "b": 11, "f": 33, "tau_hat": 46, "priv": 57}
#: the student group's columns
STUDENT_LAYOUT = {"p_hand": (0, 44), "p_arm": (44, 67), "tau_hat": (67, 113), "H_full": (113, 113 + 30 * 67)}
STUDENT_DIM = 113 + HISTORY_LEN * PROPRIO_DIM  # 2123
#: simulator-only inputs the student must never read
PRIVILEGED_GROUPS = ("e", "b", "f", "priv")
#: the 11 contact zones by group (dsr.sim.env: distal 4, medial 4, proximal 3); f has 3 columns per zone
ZONE_GROUPS = {"distal": (0, 4), "medial": (4, 8), "proximal": (8, 11)}


def split_student_obs(x: torch.Tensor) -> dict:
    """(B, 2123) -> p_hand (B, 44), p_arm (B, 23), tau_hat (B, 46), H_full (B, 30, 67), H_hand (B, 30, 44)."""
    if x.dim() != 2 or x.shape[1] != STUDENT_DIM:
        raise ValueError(f"student_obs: expected (B, {STUDENT_DIM}), got {tuple(x.shape)}")
    out = {k: x[:, lo:hi] for k, (lo, hi) in STUDENT_LAYOUT.items()}
    out["H_full"] = out["H_full"].reshape(x.shape[0], HISTORY_LEN, PROPRIO_DIM)
    out["H_hand"] = out["H_full"][:, :, 23:]
    return out


class HistoryGRU(nn.Module):
    """A GRU over a (B, K, D) window from a zero hidden state; a linear head on the last step's output."""

    def __init__(self, input_dim: int, output_dim: int, hidden_dim: int = 32, num_layers: int = 2):
        super().__init__()
        self.gru = nn.GRU(input_dim, hidden_dim, num_layers, batch_first=True)
        self.head = nn.Linear(hidden_dim, output_dim)

    def forward(self, window: torch.Tensor) -> torch.Tensor:
        out, _ = self.gru(window)
        return self.head(out[:, -1])


class StudentPolicy(nn.Module):
    """The student: adaptation modules and the teacher-initialized actor, on the ``student`` group only.

    Args:
        actor_groups: the teacher actor's input groups in order (e.g. e, p_hand, p_arm, b, f, tau_hat).
        mlp: the teacher actor's MLP (deep-copied here), input = actor layout with z_dyna in place of e.
        norm_mean, norm_std: (D,) the teacher's observation normalizer over the raw actor concatenation;
            norm_eps: its eps (x - mean) / (std + eps).
        latent_dim: z_dyna's size (used when "e" is an actor group).
        hidden_dim, num_layers: the GRUs (Table 7: 32, 2).
        contact_threshold: b_hat's 0/1 threshold; b_input: "probability" (sigmoid) or "threshold" (0/1 with a
            straight-through gradient) as the actor's b input.
    """

    def __init__(self, actor_groups, mlp: nn.Module, norm_mean: torch.Tensor, norm_std: torch.Tensor,
                 norm_eps: float = 1e-2, latent_dim: int = 16, hidden_dim: int = 32, num_layers: int = 2,
                 contact_threshold: float = 0.5, b_input: str = "probability"):
        super().__init__()
        self.actor_groups = tuple(actor_groups)
        unknown = [g for g in self.actor_groups if g not in GROUP_WIDTHS or g == "priv"]
        if unknown:
            raise ValueError(f"actor_groups: unknown or privileged-only {unknown}")
        self.has_dynamics = "e" in self.actor_groups
        self.has_contact = "b" in self.actor_groups or "f" in self.actor_groups
        self.latent_dim = int(latent_dim)
        self.contact_threshold = float(contact_threshold)
        self.b_input = b_input
        den = norm_std.detach().reshape(-1).float() + float(norm_eps)
        mean = norm_mean.detach().reshape(-1).float()
        col = 0
        for g in self.actor_groups:  # per-block frozen statistics of the teacher's normalizer
            w = GROUP_WIDTHS[g]
            if g != "e":
                self.register_buffer(f"mean_{g}", mean[col:col + w].clone())
                self.register_buffer(f"den_{g}", den[col:col + w].clone())
            col += w
        if col != mean.numel():
            raise ValueError(f"norm_mean: {mean.numel()} columns, the actor groups {self.actor_groups} have {col}")
        for g in ("p_arm", "p_hand", "tau_hat"):
            if g not in self.actor_groups:
                raise ValueError(f"actor_groups: the teacher must see {g}")
        self.register_buffer("mean_history", torch.cat([self.mean_p_arm, self.mean_p_hand]))
        self.register_buffer("den_history", torch.cat([self.den_p_arm, self.den_p_hand]))
        self.mlp = copy.deepcopy(mlp)
        self.phi_con = HistoryGRU(44, 11 + 33, hidden_dim, num_layers) if self.has_contact else None
        self.phi_dyn = HistoryGRU(PROPRIO_DIM, self.latent_dim, hidden_dim, num_layers) if self.has_dynamics else None

    def forward_all(self, student_obs: torch.Tensor) -> dict:
        """(B, 2123) -> action (B, A); b_logit (B, 11), b_prob, f_hat (B, 33) with phi_con; z_hat (B, latent)
        with phi_dyn."""
        s = split_student_obs(student_obs)
        window = (s["H_full"] - self.mean_history) / self.den_history
        out = {}
        if self.phi_con is not None:
            con = self.phi_con(window[:, :, 23:])
            out["b_logit"], out["f_hat"] = con[:, :11], con[:, 11:]
            out["b_prob"] = torch.sigmoid(out["b_logit"])
        if self.phi_dyn is not None:
            out["z_hat"] = self.phi_dyn(window)
        parts = []
        for g in self.actor_groups:
            if g == "e":
                parts.append(out["z_hat"])
                continue
            if g == "b":
                x = out["b_prob"]
                if self.b_input == "threshold":
                    # 0/1 forward, the sigmoid's gradient backward (straight-through; export-friendly)
                    x = x + ((x > self.contact_threshold).to(x.dtype) - x).detach()
            elif g == "f":
                x = out["f_hat"]
            else:
                x = s[g]
            parts.append((x - getattr(self, f"mean_{g}")) / getattr(self, f"den_{g}"))
        out["action"] = self.mlp(torch.cat(parts, dim=-1))
        return out

    def forward(self, student_obs: torch.Tensor) -> torch.Tensor:
        return self.forward_all(student_obs)["action"]

    def act(self, obs) -> torch.Tensor:
        """The deterministic action from an observation TensorDict: reads only ``obs["student"]``."""
        return self.forward(obs["student"])

    @classmethod
    def from_teacher(cls, teacher, adaptation=None) -> "StudentPolicy":
        """A student initialized from a dsr.rl.models.TeacherModel (its MLP and normalizer copied)."""
        from dsr.student.config import AdaptationConfig

        a = adaptation or AdaptationConfig()
        norm = teacher.obs_normalizer
        if isinstance(norm, nn.Identity):  # a teacher without normalization: identity statistics
            mean, std, eps = torch.zeros(teacher.obs_dim), torch.ones(teacher.obs_dim), 0.0
        else:
            mean, std, eps = norm._mean, norm._std, norm.eps
        latent = teacher._encoder_cfg[1] if getattr(teacher, "_intrinsics_cols", None) is not None else 0
        return cls(teacher.obs_groups, teacher.mlp, mean, std, eps, latent_dim=latent, hidden_dim=a.hidden_dim,
                   num_layers=a.num_layers, contact_threshold=a.contact_threshold, b_input=a.b_input)


class DeployableStudent(nn.Module):
    """The exportable student: forward(student_obs (B, 2123) float32) -> action (B, num_actions), the raw mean
    action (the environment clips it to [-1, 1], as for the teacher). Self-contained (normalizer statistics,
    GRUs, MLP inside; no state across calls), TorchScript- and ONNX-exportable.

    Attributes (plain Python, for the runtime): input_dim, num_actions, actor_groups, history_len, proprio_dim,
    latent_dim, contact_threshold; ``task``, ``action_representation`` and ``ablation`` when built from a
    checkpoint.
    """

    def __init__(self, student: StudentPolicy, task: str = "", action_representation: str = "",
                 ablation: str = "full"):
        super().__init__()
        self.student = copy.deepcopy(student).eval()
        for p in self.student.parameters():
            p.requires_grad_(False)
        self.input_dim = STUDENT_DIM
        last = [m for m in self.student.mlp.modules() if isinstance(m, nn.Linear)][-1]
        self.num_actions = int(last.out_features)
        self.actor_groups = list(student.actor_groups)
        self.history_len, self.proprio_dim = HISTORY_LEN, PROPRIO_DIM
        self.latent_dim = student.latent_dim
        self.contact_threshold = student.contact_threshold
        self.task, self.action_representation, self.ablation = task, action_representation, ablation

    def forward(self, student_obs: torch.Tensor) -> torch.Tensor:
        return self.student.forward_all(student_obs)["action"]

    def example_input(self, batch: int = 1) -> torch.Tensor:
        return torch.zeros(batch, STUDENT_DIM)

    @classmethod
    def from_checkpoint(cls, checkpoint, device: str = "cpu") -> "DeployableStudent":
        """From a student checkpoint of ``dsr rl distill`` (model_<it>.pt)."""
        from dsr.student.distill import load_student

        student, info = load_student(checkpoint, device=device)
        return cls(student, info["task"], info["action"], info["ablation"])
