"""The three priors of App. B, sharing the trajectory representation (normalized (T, 93)) and the conditioning
interface c = (u (B, 384) unit text embedding, o0n (B, 9) normalized initial object pose).

- ``HOIMMFP``: stage 1 ``MotionAE`` (Transformer encoder -> mean pool -> LayerNorm-Linear -> z* (16); decoder
  MLP expansion broadcast over the tokens + positional embeddings -> Transformer -> linear head), stage 2
  ``LatentFlow`` (16 scalar tokens embedded to d, adaLN-Zero DiT blocks, rectified flow).
- ``TCVAE``: Transformer encoder -> diagonal Gaussian h (16); decoder conditioned on h and c; an auxiliary 3-layer
  MLP f_W predicts c from mu (L1), the encoder/decoder minimize ELBO - alpha L_aux.
- ``DiTFull``: the same DiT backbone on the raw trajectory (frame tokens, learned positional embeddings).

Every model's ``sample(u, o0n, generator=..., steps=, solver=)`` returns normalized trajectories (B, T, 93).
"""
from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from dsr.data.features import FEATURE_SLICES
from dsr.prior.config import PriorConfig
from dsr.prior.nn import (CondEmbed, DiTBlock, FinalLayer, TimeEmbed, bspline_basis, mlp2, patchify, transformer,
                          unpatchify)
from dsr.prior.ode import integrate

__all__ = ["rectified_flow_pair", "MotionAE", "LatentFlow", "HOIMMFP", "TCVAE", "DiTFull", "build_model"]


def rectified_flow_pair(x1: torch.Tensor, x0: torch.Tensor, s: torch.Tensor):
    """x_s = (1 - s) x0 + s x1 and the target velocity x1 - x0 (s is (B,), broadcast over the trailing dims)."""
    sb = s.view(-1, *([1] * (x1.dim() - 1)))
    return (1 - sb) * x0 + sb * x1, x1 - x0


def _pos(n: int, d: int) -> nn.Parameter:
    return nn.Parameter(torch.randn(1, n, d) * 0.02)


class _SeqEncoder(nn.Module):
    """(B, T, D) -> (B, d_out): patch tokens + positional embeddings -> Transformer -> mean pool -> LN -> Linear."""

    def __init__(self, cfg: PriorConfig, d_out: int):
        super().__init__()
        m = cfg.model
        self.p = m.frame_patch
        self.inp = nn.Linear(m.feature_dim * self.p, m.d_model)
        self.pos = _pos(m.num_frames // self.p, m.d_model)
        self.body = transformer(m.d_model, m.num_heads, m.num_layers, m.mlp_ratio, m.dropout)
        self.head = nn.Sequential(nn.LayerNorm(m.d_model), nn.Linear(m.d_model, d_out))

    def forward(self, x):
        h = self.body(self.inp(patchify(x, self.p)) + self.pos)
        return self.head(h.mean(dim=1))


class _SeqDecoder(nn.Module):
    """(B, d) code -> (B, T, D): broadcast over the tokens + positional embeddings -> Transformer -> linear head.

    ``decoder: frames``: one token per frame patch, the head gives the patch's frames. ``decoder: bspline``: one
    token per control point, the head gives the control point (D,), and the frames are basis (T, K) @ points (K, D).
    """

    def __init__(self, cfg: PriorConfig):
        super().__init__()
        m = cfg.model
        self.D = m.feature_dim
        if m.decoder == "bspline":
            self.p = 1
            self.register_buffer("basis", bspline_basis(m.num_frames, m.control_points), persistent=False)
            n_tokens = m.control_points
        else:
            self.p = m.frame_patch
            self.basis = None
            n_tokens = m.num_frames // self.p
        self.pos = _pos(n_tokens, m.d_model)
        self.body = transformer(m.d_model, m.num_heads, m.num_layers, m.mlp_ratio, m.dropout)
        self.head = nn.Linear(m.d_model, m.feature_dim * self.p)

    def forward(self, code):
        out = self.head(self.body(code[:, None, :] + self.pos))
        if self.basis is not None:
            return torch.einsum("tk,bkd->btd", self.basis.to(out.dtype), out)
        return unpatchify(out, self.p, self.D)


class _ResBlock(nn.Module):
    """Pre-norm residual MLP block: x + W2 GELU(W1 LN(x))."""

    def __init__(self, d: int, hidden: int):
        super().__init__()
        self.norm = nn.LayerNorm(d)
        self.mlp = nn.Sequential(nn.Linear(d, hidden), nn.GELU(), nn.Linear(hidden, d))

    def forward(self, x):
        return x + self.mlp(self.norm(x))


def _res_mlp(d_in: int, cfg: PriorConfig, d_out: int) -> nn.Sequential:
    m = cfg.model
    w = m.mlp_width
    return nn.Sequential(nn.Linear(d_in, w), *[_ResBlock(w, 2 * w) for _ in range(m.mlp_blocks)],
                         nn.LayerNorm(w), nn.Linear(w, d_out))


class _MLPEncoder(nn.Module):
    """(B, T, D) -> (B, d_out): the least-squares control points of the trajectory (K, D), flattened, through a
    residual MLP."""

    def __init__(self, cfg: PriorConfig, d_out: int):
        super().__init__()
        m = cfg.model
        self.register_buffer("project", torch.linalg.pinv(bspline_basis(m.num_frames, m.control_points)),
                             persistent=False)
        self.net = _res_mlp(m.control_points * m.feature_dim, cfg, d_out)

    def forward(self, x):
        c = torch.einsum("kt,btd->bkd", self.project.to(x.dtype), x)
        return self.net(c.reshape(x.shape[0], -1))


class _MLPDecoder(nn.Module):
    """(B, d) code -> (B, T, D): a residual MLP gives the K control points, the frames are basis @ points."""

    def __init__(self, cfg: PriorConfig):
        super().__init__()
        m = cfg.model
        self.K, self.D = m.control_points, m.feature_dim
        self.register_buffer("basis", bspline_basis(m.num_frames, m.control_points), persistent=False)
        self.net = _res_mlp(m.d_model, cfg, m.control_points * m.feature_dim)

    def forward(self, code):
        pts = self.net(code).view(code.shape[0], self.K, self.D)
        return torch.einsum("tk,bkd->btd", self.basis.to(pts.dtype), pts)


def _encoder(cfg: PriorConfig, d_out: int) -> nn.Module:
    return _MLPEncoder(cfg, d_out) if cfg.model.backbone == "mlp" else _SeqEncoder(cfg, d_out)


def _decoder(cfg: PriorConfig) -> nn.Module:
    return _MLPDecoder(cfg) if cfg.model.backbone == "mlp" else _SeqDecoder(cfg)


class MotionAE(nn.Module):
    """HOI-MMFP stage 1. encode: (B, T, D) -> z* (B, latent); decode: (B, latent) -> (B, T, D)."""

    def __init__(self, cfg: PriorConfig):
        super().__init__()
        m = cfg.model
        self.cfg = cfg
        self.encoder = _encoder(cfg, m.latent_dim)
        self.expand = mlp2(m.latent_dim, m.d_model, m.d_model)
        self.decoder = _decoder(cfg)
        # L_recon's per-feature weights (D,), mean 1: the pose features (wrist, object) at ae.pose_weight
        w = torch.ones(m.feature_dim)
        w[:FEATURE_SLICES["object_rot6d"].stop] = cfg.ae.pose_weight
        self.register_buffer("recon_weight", w / w.mean(), persistent=False)

    def encode(self, x):
        return self.encoder(x)

    def decode(self, z):
        return self.decoder(self.expand(z))

    def loss(self, x, generator=None) -> dict:
        """L_recon + eta L_norm + delta L_smooth; L_smooth on D(alpha z* + (1 - alpha) z_perm), alpha ~ U."""
        a = self.cfg.ae
        z = self.encode(x)
        B = z.shape[0]
        alpha = torch.rand(B, 1, generator=generator, device="cpu").to(z.device) * (a.alpha_max - a.alpha_min) + a.alpha_min
        perm = torch.randperm(B, generator=generator, device="cpu").to(z.device)
        z_mix = alpha * z + (1 - alpha) * z[perm]
        out = self.decode(torch.cat([z, z_mix]))  # one decoder pass for both
        x_rec, x_mix = out[:B], out[B:]
        if self.cfg.ae.pose_weight == 1.0:  # App. B's plain MSE, the kernel every shipped prior was trained with
            recon = F.mse_loss(x_rec.float(), x)
        else:
            recon = ((x_rec.float() - x).pow(2) * self.recon_weight).mean()
        norm = z.float().pow(2).sum(-1).mean()
        smooth = (x_mix[:, 1:] - x_mix[:, :-1]).float().pow(2).mean()
        loss = recon + a.eta * norm + a.delta * smooth
        return {"loss": loss, "recon": recon, "norm": norm, "smooth": smooth}


class LatentFlow(nn.Module):
    """v_theta(z_s, s, c): (B, latent) -> (B, latent) over one token per latent coordinate."""

    def __init__(self, cfg: PriorConfig):
        super().__init__()
        m = cfg.model
        d = m.d_model
        self.tok = nn.Linear(1, d)
        self.pos = _pos(m.latent_dim, d)
        self.time = TimeEmbed(m.time_embed_dim, d, m.time_scale)
        self.cond = CondEmbed(m.text_dim, m.o0_dim, d)
        self.blocks = nn.ModuleList(DiTBlock(d, m.num_heads, m.mlp_ratio) for _ in range(m.num_layers))
        self.final = FinalLayer(d, 1)

    def forward(self, z, s, u, o0n):
        c = self.time(s) + self.cond(u, o0n)
        h = self.tok(z[..., None]) + self.pos
        for blk in self.blocks:
            h = blk(h, c)
        return self.final(h, c)[..., 0]


class HOIMMFP(nn.Module):
    method = "mmfp"

    def __init__(self, cfg: PriorConfig):
        super().__init__()
        self.cfg = cfg
        self.ae = MotionAE(cfg)
        self.flow = LatentFlow(cfg)
        # the flow's coordinates: (z* - z_mean) / z_std (identity unless model.standardize_latent; set_latent_stats)
        self.register_buffer("z_mean", torch.zeros(cfg.model.latent_dim))
        self.register_buffer("z_std", torch.ones(cfg.model.latent_dim))

    def set_latent_stats(self, z_star: torch.Tensor) -> None:
        """Standardize the flow's coordinates by the (N, latent) training codes (when the config asks for it)."""
        if self.cfg.model.standardize_latent:
            self.z_mean.copy_(z_star.mean(0))
            self.z_std.copy_(z_star.std(0).clamp_min(1e-6))

    def flow_loss(self, z_star, u, o0n, generator=None) -> dict:
        z_star = (z_star - self.z_mean) / self.z_std
        B = z_star.shape[0]
        z0 = torch.randn(z_star.shape, generator=generator, device="cpu").to(z_star.device)
        s = torch.rand(B, generator=generator, device="cpu").to(z_star.device)
        zs, target = rectified_flow_pair(z_star, z0, s)
        loss = F.mse_loss(self.flow(zs, s, u, o0n).float(), target)
        return {"loss": loss}

    @torch.no_grad()
    def sample_latent(self, u, o0n, generator=None, steps=50, solver="heun"):
        z0 = torch.randn((u.shape[0], self.cfg.model.latent_dim), generator=generator, device="cpu").to(u.device)
        return integrate(lambda z, s: self.flow(z, s, u, o0n), z0, steps, solver) * self.z_std + self.z_mean

    @torch.no_grad()
    def sample(self, u, o0n, generator=None, steps=50, solver="heun", return_latent=False):
        z = self.sample_latent(u, o0n, generator, steps, solver)
        x = self.ae.decode(z)
        return (x, z) if return_latent else x


class TCVAE(nn.Module):
    method = "tcvae"

    def __init__(self, cfg: PriorConfig):
        super().__init__()
        m = cfg.model
        self.cfg = cfg
        self.encoder = _encoder(cfg, 2 * m.latent_dim)
        self.expand = mlp2(m.latent_dim, m.d_model, m.d_model)
        self.cond = CondEmbed(m.text_dim, m.o0_dim, m.d_model)
        self.decoder = _decoder(cfg)
        h = cfg.tcvae.aux_hidden
        self.aux = nn.Sequential(nn.Linear(m.latent_dim, h), nn.SiLU(), nn.Linear(h, h), nn.SiLU(),
                                 nn.Linear(h, m.text_dim + m.o0_dim))

    def main_parameters(self):
        return [p for n, p in self.named_parameters() if not n.startswith("aux.")]

    def encode(self, x):
        mu, logvar = self.encoder(x).chunk(2, dim=-1)
        return mu, logvar.clamp(-10.0, 10.0)

    def decode(self, h, u, o0n):
        return self.decoder(self.expand(h) + self.cond(u, o0n))

    def aux_loss(self, mu, u, o0n):
        return F.l1_loss(self.aux(mu).float(), torch.cat([u, o0n], dim=-1))

    def loss(self, x, u, o0n, generator=None) -> dict:
        """ELBO per element (unit-variance Gaussian likelihood; KL scaled by 1 / (T D)) - alpha L_aux(mu)."""
        c = self.cfg.tcvae
        mu, logvar = self.encode(x)
        eps = torch.randn(mu.shape, generator=generator, device="cpu").to(mu.device)
        h = mu + torch.exp(0.5 * logvar) * eps
        x_rec = self.decode(h, u, o0n)
        nll = 0.5 * (x_rec.float() - x).pow(2).mean()
        kl = (-0.5 * (1 + logvar - mu.pow(2) - logvar.exp()).sum(-1).mean()) / (x.shape[1] * x.shape[2])
        adv = self.aux_loss(mu, u, o0n)  # gradients into the encoder only matter (aux is stepped separately)
        loss = nll + c.beta * kl - c.alpha * adv
        return {"loss": loss, "nll": nll, "kl": kl, "aux": adv, "mu": mu}

    @torch.no_grad()
    def sample(self, u, o0n, generator=None, steps=None, solver=None):
        h = torch.randn((u.shape[0], self.cfg.model.latent_dim), generator=generator, device="cpu").to(u.device)
        return self.decode(h, u, o0n)


class DiTFull(nn.Module):
    """v_theta(x_s, s, c) on the raw trajectory: (B, T, D) -> (B, T, D)."""
    method = "ditfull"

    def __init__(self, cfg: PriorConfig):
        super().__init__()
        m = cfg.model
        d = m.d_model
        self.cfg = cfg
        self.p = m.frame_patch
        self.inp = nn.Linear(m.feature_dim * self.p, d)
        self.pos = _pos(m.num_frames // self.p, d)
        self.time = TimeEmbed(m.time_embed_dim, d, m.time_scale)
        self.cond = CondEmbed(m.text_dim, m.o0_dim, d)
        self.blocks = nn.ModuleList(DiTBlock(d, m.num_heads, m.mlp_ratio) for _ in range(m.num_layers))
        self.final = FinalLayer(d, m.feature_dim * self.p)

    def forward(self, x, s, u, o0n):
        c = self.time(s) + self.cond(u, o0n)
        h = self.inp(patchify(x, self.p)) + self.pos
        for blk in self.blocks:
            h = blk(h, c)
        return unpatchify(self.final(h, c), self.p, self.cfg.model.feature_dim)

    def loss(self, x, u, o0n, generator=None) -> dict:
        x0 = torch.randn(x.shape, generator=generator, device="cpu").to(x.device)
        s = torch.rand(x.shape[0], generator=generator, device="cpu").to(x.device)
        xs, target = rectified_flow_pair(x, x0, s)
        return {"loss": F.mse_loss(self(xs, s, u, o0n).float(), target)}

    @torch.no_grad()
    def sample(self, u, o0n, generator=None, steps=50, solver="heun"):
        m = self.cfg.model
        x0 = torch.randn((u.shape[0], m.num_frames, m.feature_dim), generator=generator, device="cpu").to(u.device)
        return integrate(lambda x, s: self(x, s, u, o0n), x0, steps, solver)


def build_model(method: str, cfg: PriorConfig) -> nn.Module:
    classes = {"mmfp": HOIMMFP, "tcvae": TCVAE, "ditfull": DiTFull}
    if method not in classes:
        raise ValueError(f"method: expected one of {sorted(classes)}, got {method!r}")
    return classes[method](cfg)
