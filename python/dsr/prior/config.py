"""Typed configuration of the motion priors. YAML files (configs/prior/<profile>.yaml, with ``base:`` inheritance:
dsr.config_loader) may set any field; unknown keys are rejected with the dotted key named in the error. The resolved
config is saved next to every run and inside every checkpoint."""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from pathlib import Path

from dsr.config_loader import build_dataclass, config_diff, read_yaml_profile
from dsr.paths import config_dir

__all__ = ["ModelConfig", "AEConfig", "TCVAEConfig", "TrainConfig", "SampleConfig", "PriorConfig", "load_config",
           "config_from_dict", "config_diff", "CONFIG_DIR"]

CONFIG_DIR = config_dir("prior")


@dataclass
class ModelConfig:
    """Shared backbone (App. B.1) and the networks' sizes."""
    num_frames: int = 220        #: T
    feature_dim: int = 93        #: D
    text_dim: int = 384          #: dim of u (all-MiniLM-L6-v2)
    o0_dim: int = 9              #: initial object pose: position 3 + rot6d 6
    d_model: int = 256           #: d_h
    num_heads: int = 4
    num_layers: int = 3          #: Transformer / DiT layers of every network
    mlp_ratio: float = 4.0
    dropout: float = 0.1         #: AE / VAE Transformers (the DiT blocks have none, as in DiT)
    latent_dim: int = 16         #: z* (HOI-MMFP) and h (TC-VAE)
    time_embed_dim: int = 256    #: sinusoidal time embedding size
    time_scale: float = 1000.0   #: s in [0, 1] is scaled by this before the sinusoids
    frame_patch: int = 1         #: frames per sequence token; 1 = one token per time step (the paper)
    #: AE / VAE decoder output: "frames" (one token per frame patch, a linear head per token: App. B) or "bspline"
    #: (one token per control point of a clamped cubic B-spline over the T frames: smooth by construction)
    decoder: str = "frames"
    control_points: int = 44     #: K of the "bspline" decoder
    #: AE / VAE encoder and decoder: "transformer" (App. B) or "mlp" (pre-norm residual MLP blocks over the whole
    #: trajectory at the B-spline's control points; needs ``decoder: bspline``)
    backbone: str = "transformer"
    mlp_width: int = 512         #: width of the "mlp" backbone (each block: width -> 2 width -> width)
    mlp_blocks: int = 2          #: residual blocks of the "mlp" encoder and of its decoder
    standardize_latent: bool = False  #: HOI-MMFP: the flow runs on z* standardized per coordinate (train split)


@dataclass
class AEConfig:
    """HOI-MMFP stage 1 loss: L_recon + eta L_norm + delta L_smooth, alpha ~ U(alpha_min, alpha_max)."""
    eta: float = 1e-3
    delta: float = 1e-2
    alpha_min: float = -0.4
    alpha_max: float = 1.4
    #: weight of the wrist and object pose features (the first 18) in L_recon against the 75 hand keypoints',
    #: renormalized to a mean weight of 1 (1: App. B's plain MSE)
    pose_weight: float = 1.0


@dataclass
class TCVAEConfig:
    beta: float = 8.0            #: KL weight (Noseworthy et al.)
    alpha: float = 0.05          #: weight of the adversarial term -alpha L_aux (tuned on validation in the paper)
    aux_hidden: int = 256        #: width of the 3-layer auxiliary MLP f_W


@dataclass
class TrainConfig:
    epochs: int = 1000           #: epochs of every method (HOI-MMFP: of each stage)
    flow_epochs: int | None = None  #: HOI-MMFP stage 2 epochs; None: ``epochs``
    ae_epochs: int | None = None    #: HOI-MMFP stage 1 (autoencoder) epochs; None: ``epochs``
    ae_lr_schedule: str = "constant"  #: HOI-MMFP stage 1: "constant" or "cosine" (linear warmup, cosine decay)
    ae_warmup_epochs: int = 0       #: linear warmup of the "cosine" schedule [epochs]
    ae_min_lr_ratio: float = 0.0    #: the "cosine" schedule ends at lr * this
    flow_lr_schedule: str = "constant"  #: HOI-MMFP stage 2: "constant" or "cosine" (cosine decay, no warmup)
    flow_min_lr_ratio: float = 0.0  #: stage 2's "cosine" schedule ends at lr * this
    batch_size: int = 256
    lr: float = 3e-4
    weight_decay: float = 1e-4
    grad_clip: float = 1.0
    val_fraction: float = 0.05   #: the 95/5 split
    seed: int = 0
    bf16: bool = True            #: bf16 autocast on GPU (ignored on CPU)
    max_per_task: int | None = None  #: use at most this many trajectories per task (None: all)
    #: the least per-feature std [m] the normalizer gives a position feature (0: each feature's own spread)
    position_std_floor_m: float = 0.0
    checkpoint_every: int = 10   #: epochs between checkpoints (and always at the end of a stage)
    num_threads: int | None = None  #: torch CPU threads (None: torch's default)


@dataclass
class SampleConfig:
    steps: int = 50
    solver: str = "heun"         #: "heun" or "euler"


@dataclass
class PriorConfig:
    profile: str = "paper"
    model: ModelConfig = field(default_factory=ModelConfig)
    ae: AEConfig = field(default_factory=AEConfig)
    tcvae: TCVAEConfig = field(default_factory=TCVAEConfig)
    train: TrainConfig = field(default_factory=TrainConfig)
    sample: SampleConfig = field(default_factory=SampleConfig)

    def to_dict(self) -> dict:
        return asdict(self)

    def validate(self) -> "PriorConfig":
        m = self.model
        if m.d_model % m.num_heads:
            raise ValueError(f"model.d_model ({m.d_model}) must be divisible by model.num_heads ({m.num_heads})")
        if m.frame_patch < 1 or m.num_frames % m.frame_patch:
            raise ValueError(f"model.frame_patch ({m.frame_patch}) must divide model.num_frames ({m.num_frames})")
        if m.decoder not in ("frames", "bspline"):
            raise ValueError(f"model.decoder: expected 'frames' or 'bspline', got {m.decoder!r}")
        if m.decoder == "bspline" and not 4 <= m.control_points <= m.num_frames:
            raise ValueError(f"model.control_points ({m.control_points}) must be in [4, model.num_frames = {m.num_frames}]")
        if m.backbone not in ("transformer", "mlp"):
            raise ValueError(f"model.backbone: expected 'transformer' or 'mlp', got {m.backbone!r}")
        if m.mlp_width < 1 or m.mlp_blocks < 0:
            raise ValueError(f"model.mlp_width must be >= 1 and model.mlp_blocks >= 0, got {m.mlp_width}, {m.mlp_blocks}")
        if m.backbone == "mlp" and m.decoder != "bspline":
            raise ValueError("model.backbone 'mlp' needs model.decoder 'bspline' (it maps the control points)")
        if self.sample.solver not in ("heun", "euler"):
            raise ValueError(f"sample.solver: expected 'heun' or 'euler', got {self.sample.solver!r}")
        if self.sample.steps < 1 or self.train.epochs < 0 or self.train.batch_size < 1:
            raise ValueError("sample.steps and train.batch_size must be >= 1, train.epochs >= 0")
        if self.train.ae_lr_schedule not in ("constant", "cosine"):
            raise ValueError(f"train.ae_lr_schedule: expected 'constant' or 'cosine', got {self.train.ae_lr_schedule!r}")
        if self.train.ae_warmup_epochs < 0 or not 0.0 <= self.train.ae_min_lr_ratio <= 1.0:
            raise ValueError("train.ae_warmup_epochs must be >= 0 and train.ae_min_lr_ratio in [0, 1]")
        if self.train.flow_lr_schedule not in ("constant", "cosine"):
            raise ValueError(f"train.flow_lr_schedule: expected 'constant' or 'cosine', got {self.train.flow_lr_schedule!r}")
        if not 0.0 <= self.train.flow_min_lr_ratio <= 1.0:
            raise ValueError(f"train.flow_min_lr_ratio: expected in [0, 1], got {self.train.flow_min_lr_ratio}")
        if not (math.isfinite(self.train.position_std_floor_m) and self.train.position_std_floor_m >= 0):
            raise ValueError(f"train.position_std_floor_m: expected a finite std >= 0 [m], got "
                             f"{self.train.position_std_floor_m!r}")
        if not (math.isfinite(self.ae.pose_weight) and self.ae.pose_weight > 0):
            raise ValueError(f"ae.pose_weight: expected a finite weight > 0, got {self.ae.pose_weight!r}")
        if not 0.0 < self.train.val_fraction < 1.0:
            raise ValueError(f"train.val_fraction: expected in (0, 1), got {self.train.val_fraction}")
        return self


def config_from_dict(d: dict, where: str = "config") -> PriorConfig:
    """A validated PriorConfig from a mapping of its sections (``model:``, ``train:``, ...; every key optional)."""
    return build_dataclass(PriorConfig, d, where).validate()


def load_config(profile_or_path: str | Path = "cpu") -> PriorConfig:
    """A profile name ("cpu", "paper": configs/prior/<name>.yaml) or a YAML path -> validated PriorConfig."""
    d, p = read_yaml_profile("prior", profile_or_path, not_found=FileNotFoundError)
    return config_from_dict(d, str(p))

