"""Sampling API: ``Prior.load(checkpoint).sample(task_text, o0) -> (N, T, 93)`` features in the world / wrist
frames of docs/data.md (denormalized), batched, on CPU or GPU.

o0: (N, 9) initial object poses [position (3) m world, rot6d (6)], or (N, 4, 4) T_object_to_world.
"""
from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import torch

from dsr.prior.dataset import Normalizer, o0_outside_range

__all__ = ["Prior", "o0_from_pose", "ExtrapolationWarning"]


class ExtrapolationWarning(UserWarning):
    """Initial object poses outside the range a prior was trained on."""


def o0_from_pose(T_object_to_world: np.ndarray) -> np.ndarray:
    """(N, 4, 4) -> (N, 9) [position, rot6d]."""
    from dsr import kernels

    T = np.asarray(T_object_to_world, np.float64)
    if T.ndim != 3 or T.shape[1:] != (4, 4):
        raise ValueError(f"T_object_to_world: expected shape (N, 4, 4), got {T.shape}")
    return np.concatenate([T[:, :3, 3], kernels.matrix_to_rot6d(np.ascontiguousarray(T[:, :3, :3]))], axis=1)


class Prior:
    """A trained prior (any of the three methods)."""

    def __init__(self, model, ckpt: dict, device="cpu"):
        self.model = model.to(device).eval()
        self.ckpt = ckpt
        self.method = ckpt["method"]
        self.cfg = ckpt["cfg"]
        self.device = torch.device(device)
        self.norm = Normalizer.from_dict(ckpt["normalizer"])
        self.texts = {t: np.asarray(e, np.float32) for t, e in ckpt["texts"].items()}
        self.task_fps = dict(ckpt.get("task_fps", {}))
        self.task_names = dict(ckpt.get("task_names", {}))

    @classmethod
    def load(cls, path: str | Path, device: str = "cpu") -> "Prior":
        from dsr.prior.train import load_trained

        model, ck = load_trained(path, device)
        return cls(model, ck, device)

    def text_embedding(self, task_text: str) -> np.ndarray:
        """(384,) embedding: the checkpoint's for a training text, else the (cached) encoder's."""
        if task_text in self.texts:
            return self.texts[task_text]
        from dsr.prior.text import embed_texts

        return embed_texts([task_text])[0]

    def fps(self, task_text: str) -> float:
        return float(self.task_fps.get(task_text, np.median(list(self.task_fps.values())) if self.task_fps else 30.0))

    def _prep(self, task_text, o0):
        o0 = np.asarray(o0, np.float64)
        if o0.ndim == 3:
            o0 = o0_from_pose(o0)
        if o0.ndim != 2 or o0.shape[1] != 9 or not np.all(np.isfinite(o0)):
            raise ValueError(f"o0: expected finite (N, 9) [position, rot6d] or (N, 4, 4), got shape {o0.shape}")
        u = self.text_embedding(task_text)
        box = self.ckpt.get("o0_range", {}).get(task_text)
        if box is not None:
            outside = o0_outside_range(o0, box)
            if outside.any():
                (x0, y0), (x1, y1) = box["xy_min"], box["xy_max"]
                warnings.warn(f"o0: {int(outside.sum())} of {len(o0)} initial object positions lie outside the trained "
                              f"range of '{task_text}' (x in [{x0:.3f}, {x1:.3f}] m, y in [{y0:.3f}, {y1:.3f}] m): the "
                              "prior extrapolates there", ExtrapolationWarning, stacklevel=3)
        return u, o0

    @torch.no_grad()
    def sample(self, task_text: str, o0, seed: int = 0, steps: int | None = None, solver: str | None = None,
               batch_size: int = 4096, return_latent: bool = False):
        """N trajectories (N, T, 93) float64 for one task text and N initial object poses.
        ``return_latent`` (HOI-MMFP only) also returns the sampled latents (N, 16)."""
        u, o0 = self._prep(task_text, o0)
        steps = steps or self.cfg.sample.steps
        solver = solver or self.cfg.sample.solver
        if return_latent and self.method != "mmfp":
            raise ValueError("return_latent: only HOI-MMFP has a latent flow")
        g = torch.Generator().manual_seed(seed)
        xs, zs = [], []
        for i in range(0, o0.shape[0], batch_size):
            on = torch.as_tensor(self.norm.norm_o0(o0[i:i + batch_size]), dtype=torch.float32, device=self.device)
            ub = torch.as_tensor(u, device=self.device).expand(on.shape[0], -1)
            if return_latent:
                x, z = self.model.sample(ub, on, generator=g, steps=steps, solver=solver, return_latent=True)
                zs.append(z.float().cpu().numpy())
            else:
                x = self.model.sample(ub, on, generator=g, steps=steps, solver=solver)
            xs.append(x.float().cpu().numpy())
        x = self.norm.denorm_x(np.concatenate(xs).astype(np.float64))
        return (x, np.concatenate(zs)) if return_latent else x

    def to_trajectories(self, x: np.ndarray, task_text: str) -> list:
        """(N, T, 93) features -> list of validated Trajectory (rot6d re-orthonormalized)."""
        from dsr.data.features import from_features
        from dsr.data.schema import TrajectoryMeta

        meta = TrajectoryMeta(task_text=task_text, object_name=self.task_names.get(task_text, "unknown"),
                              fps=self.fps(task_text), source=f"prior:{self.method}", synthetic=True)
        return [from_features(xi, meta) for xi in x]
