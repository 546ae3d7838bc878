"""Building blocks: conditioning MLPs, the sinusoidal time embedding, adaLN-Zero DiT blocks (Peebles & Xie),
pre-norm Transformer stacks and frame patching. Shapes: B batch, L tokens, d = d_model."""
from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn

__all__ = ["mlp2", "CondEmbed", "timestep_embedding", "TimeEmbed", "DiTBlock", "FinalLayer", "transformer",
           "patchify", "unpatchify", "bspline_basis"]


def mlp2(d_in: int, d_hidden: int, d_out: int) -> nn.Sequential:
    """Two-layer MLP (Linear-SiLU-Linear)."""
    return nn.Sequential(nn.Linear(d_in, d_hidden), nn.SiLU(), nn.Linear(d_hidden, d_out))


class CondEmbed(nn.Module):
    """c = (u, o0) -> mlp_u(u) + mlp_o0(o0), (B, d): separate two-layer MLPs, added (App. B.1)."""

    def __init__(self, text_dim: int, o0_dim: int, d: int):
        super().__init__()
        self.text = mlp2(text_dim, d, d)
        self.o0 = mlp2(o0_dim, d, d)

    def forward(self, u: torch.Tensor, o0: torch.Tensor) -> torch.Tensor:
        return self.text(u) + self.o0(o0)


def timestep_embedding(s: torch.Tensor, dim: int, scale: float = 1000.0, max_period: float = 10000.0) -> torch.Tensor:
    """(B,) flow times s in [0, 1] -> (B, dim) [cos, sin] sinusoids of scale * s (as DiT/ADM)."""
    half = dim // 2
    freqs = torch.exp(-math.log(max_period) * torch.arange(half, dtype=torch.float32, device=s.device) / half)
    args = (scale * s.float())[:, None] * freqs[None]
    emb = torch.cat([torch.cos(args), torch.sin(args)], dim=-1)
    if dim % 2:
        emb = torch.cat([emb, torch.zeros_like(emb[:, :1])], dim=-1)
    return emb


class TimeEmbed(nn.Module):
    """Sinusoidal embedding (dim, scale) followed by a two-layer MLP to d."""

    def __init__(self, dim: int, d: int, scale: float):
        super().__init__()
        self.dim, self.scale = dim, scale
        self.mlp = mlp2(dim, d, d)

    def forward(self, s: torch.Tensor) -> torch.Tensor:
        return self.mlp(timestep_embedding(s, self.dim, self.scale))


def _modulate(x, shift, scale):
    return x * (1 + scale[:, None]) + shift[:, None]


class SelfAttention(nn.Module):
    def __init__(self, d: int, heads: int):
        super().__init__()
        self.heads = heads
        self.qkv = nn.Linear(d, 3 * d)
        self.proj = nn.Linear(d, d)

    def forward(self, x):
        B, L, d = x.shape
        q, k, v = self.qkv(x).view(B, L, 3, self.heads, d // self.heads).permute(2, 0, 3, 1, 4)
        y = F.scaled_dot_product_attention(q, k, v)
        return self.proj(y.transpose(1, 2).reshape(B, L, d))


class DiTBlock(nn.Module):
    """adaLN-Zero block: x + g1 * Attn(mod(LN(x))) then + g2 * MLP(mod(LN(x))); shifts, scales and gates come from
    a zero-initialized Linear of SiLU(c), so the block is the identity at initialization."""

    def __init__(self, d: int, heads: int, mlp_ratio: float = 4.0):
        super().__init__()
        self.norm1 = nn.LayerNorm(d, elementwise_affine=False, eps=1e-6)
        self.attn = SelfAttention(d, heads)
        self.norm2 = nn.LayerNorm(d, elementwise_affine=False, eps=1e-6)
        hidden = int(d * mlp_ratio)
        self.mlp = nn.Sequential(nn.Linear(d, hidden), nn.GELU(approximate="tanh"), nn.Linear(hidden, d))
        self.ada = nn.Sequential(nn.SiLU(), nn.Linear(d, 6 * d))
        nn.init.zeros_(self.ada[1].weight)
        nn.init.zeros_(self.ada[1].bias)

    def forward(self, x: torch.Tensor, c: torch.Tensor) -> torch.Tensor:
        sh1, sc1, g1, sh2, sc2, g2 = self.ada(c).chunk(6, dim=-1)
        x = x + g1[:, None] * self.attn(_modulate(self.norm1(x), sh1, sc1))
        return x + g2[:, None] * self.mlp(_modulate(self.norm2(x), sh2, sc2))


class FinalLayer(nn.Module):
    """adaLN-modulated LayerNorm and a zero-initialized Linear head (the velocity is 0 at initialization)."""

    def __init__(self, d: int, d_out: int):
        super().__init__()
        self.norm = nn.LayerNorm(d, elementwise_affine=False, eps=1e-6)
        self.ada = nn.Sequential(nn.SiLU(), nn.Linear(d, 2 * d))
        self.linear = nn.Linear(d, d_out)
        for m in (self.ada[1], self.linear):
            nn.init.zeros_(m.weight)
            nn.init.zeros_(m.bias)

    def forward(self, x, c):
        shift, scale = self.ada(c).chunk(2, dim=-1)
        return self.linear(_modulate(self.norm(x), shift, scale))


def transformer(d: int, heads: int, layers: int, mlp_ratio: float, dropout: float) -> nn.TransformerEncoder:
    """Pre-norm Transformer encoder stack (GELU), batch first: (B, L, d) -> (B, L, d)."""
    layer = nn.TransformerEncoderLayer(d, heads, int(d * mlp_ratio), dropout, activation="gelu", batch_first=True,
                                       norm_first=True)
    return nn.TransformerEncoder(layer, layers, norm=nn.LayerNorm(d), enable_nested_tensor=False)


def patchify(x: torch.Tensor, p: int) -> torch.Tensor:
    """(B, T, D) -> (B, T/p, p D): p consecutive frames per token."""
    B, T, D = x.shape
    return x.reshape(B, T // p, p * D)


def unpatchify(x: torch.Tensor, p: int, D: int) -> torch.Tensor:
    B, L, _ = x.shape
    return x.reshape(B, L * p, D)


def bspline_basis(num_frames: int, num_control: int, degree: int = 3) -> torch.Tensor:
    """(T, K) clamped uniform B-spline basis on T evenly spaced frames (Cox-de Boor).

    Row t holds the weights of the K control points at frame t: the rows sum to 1, frame 0 is control point 0 and
    frame T-1 control point K-1, and a trajectory B @ C has a continuous second derivative, so its jerk is bounded by
    the third differences of C (the decoder's output is smooth by construction).
    """
    if num_control < degree + 1:
        raise ValueError(f"num_control ({num_control}) must be >= degree + 1 ({degree + 1})")
    import numpy as np

    inner = np.linspace(0.0, 1.0, num_control - degree + 1)
    knots = np.concatenate([np.zeros(degree), inner, np.ones(degree)])
    t = np.linspace(0.0, 1.0, num_frames)
    # degree 0: the half-open knot spans, the last span closed so that t = 1 has a basis function
    B = np.zeros((num_frames, len(knots) - 1))
    for i in range(len(knots) - 1):
        if knots[i] < knots[i + 1]:
            B[:, i] = (t >= knots[i]) & ((t < knots[i + 1]) | ((knots[i + 1] == 1.0) & (t == 1.0)))
    for k in range(1, degree + 1):
        nxt = np.zeros((num_frames, len(knots) - 1 - k))
        for i in range(len(knots) - 1 - k):
            left = knots[i + k] - knots[i]
            right = knots[i + k + 1] - knots[i + 1]
            if left > 0:
                nxt[:, i] += (t - knots[i]) / left * B[:, i]
            if right > 0:
                nxt[:, i] += (knots[i + k + 1] - t) / right * B[:, i + 1]
        B = nxt
    return torch.as_tensor(B, dtype=torch.float32)
