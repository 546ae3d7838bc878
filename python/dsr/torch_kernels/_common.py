"""Argument checks shared by the torch kernels: every error is a ValueError naming the argument and the expected
shape, like the C++ bindings'. Nothing here moves data between devices or reads a tensor's values (no host sync).
"""
from __future__ import annotations

from typing import Sequence

import torch

__all__ = ["check", "shape_text", "as_env_selection"]


def shape_text(tail: Sequence[int | None], lead: str = "N") -> str:
    dims = ([lead] if lead else []) + ["K" if d is None else str(d) for d in tail]
    return "(" + ", ".join(dims) + ("," if len(dims) == 1 else "") + ")"


def check(x, name: str, tail: Sequence[int | None], n: int | None = None, like: torch.Tensor | None = None,
          leading: bool = False) -> torch.Tensor:
    """Return ``x`` as a floating tensor of shape (N, *tail) (or (..., *tail) with ``leading``).

    Non-tensor input (lists, NumPy arrays) is converted with ``torch.as_tensor`` onto ``like``'s device and dtype
    (float64 without ``like``). A tensor is used as it is: no copy, no device move.

    Raises:
        ValueError: naming ``name``: not floating point, wrong shape, batch size differing from ``n``, or a device
            or dtype differing from ``like``'s.
    """
    if not isinstance(x, torch.Tensor):
        try:
            x = torch.as_tensor(x, dtype=like.dtype if like is not None else torch.float64,
                                device=like.device if like is not None else None)
        except (TypeError, ValueError, RuntimeError) as exc:
            raise ValueError(f"{name}: expected a real tensor of shape {shape_text(tail)}, got {type(x).__name__}") from exc
    if not x.is_floating_point():
        raise ValueError(f"{name}: expected a floating-point tensor of shape {shape_text(tail)}, got dtype {x.dtype}")
    tail = tuple(tail)
    k = len(tail)
    fits = x.dim() >= k + (0 if leading else 1) and (leading or x.dim() == k + 1) and all(
        d is None or s == d for s, d in zip(x.shape[x.dim() - k:], tail))
    if not fits:
        raise ValueError(f"{name}: expected shape {shape_text(tail, '...' if leading else 'N')}, got {tuple(x.shape)}")
    if n is not None and x.shape[0] != n:
        raise ValueError(f"{name}: expected batch size N = {n} (from the other arguments), got {x.shape[0]}")
    if like is not None:
        if x.device != like.device:
            raise ValueError(f"{name}: expected a tensor on {like.device} (like the other arguments), got {x.device}")
        if x.dtype != like.dtype:
            raise ValueError(f"{name}: expected dtype {like.dtype} (like the other arguments), got {x.dtype}")
    return x


def as_env_selection(env_ids, num_envs: int, device: torch.device) -> torch.Tensor | None:
    """None (all), a boolean mask (num_envs,) or integer indices -> None, a bool mask or an int64 index tensor on
    ``device``. Index range is checked only for CPU tensors (elsewhere it would need a host sync).

    Raises:
        ValueError: naming ``env_ids``.
    """
    if env_ids is None:
        return None
    ids = env_ids if isinstance(env_ids, torch.Tensor) else torch.as_tensor(env_ids)
    if ids.dtype == torch.bool:
        if ids.shape != (num_envs,):
            raise ValueError(f"env_ids: a boolean mask must have shape ({num_envs},), got {tuple(ids.shape)}")
        return ids.to(device)
    if ids.is_floating_point() or ids.is_complex() or ids.dim() > 1:
        raise ValueError(f"env_ids: expected None, a boolean mask ({num_envs},) or integer indices, "
                         f"got {ids.dtype} {tuple(ids.shape)}")
    ids = ids.reshape(-1).to(device=device, dtype=torch.int64)
    if ids.device.type == "cpu" and ids.numel() and (int(ids.min()) < 0 or int(ids.max()) >= num_envs):
        raise ValueError(f"env_ids: indices must lie in [0, {num_envs})")
    return ids
