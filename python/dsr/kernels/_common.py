"""Argument handling shared by the kernel wrappers: coerce, infer the batch size, allocate, ``out=``.

The C++ bindings accept only float64, C-contiguous arrays of exact shapes. These helpers turn what a user
passes (lists, float32, a single unbatched item) into that, and give every error the argument's name and the
expected shape.
"""
from __future__ import annotations

from typing import Sequence

import numpy as np

__all__ = ["as_batch", "prepare_out", "shape_text"]


def shape_text(tail: Sequence[int | None], batched: bool = True) -> str:
    dims = (["N"] if batched else []) + ["K" if d is None else str(d) for d in tail]
    return "(" + ", ".join(dims) + ("," if len(dims) == 1 else "") + ")"


def as_batch(x, name: str, tail: Sequence[int | None], n: int | None = None,
             allow_single: bool = True) -> tuple[np.ndarray, bool]:
    """Coerce ``x`` to a float64 C-contiguous array of shape (N, *tail); ``None`` in ``tail`` is a runtime width.

    With ``allow_single``, a single item of shape ``tail`` becomes a batch of one; the second return value says
    so, so that the caller can return unbatched results for unbatched input. Kernels whose unbatched shapes would
    be ambiguous (runtime widths, or an (N, 3) batch that looks like a (4, 3) item) pass ``allow_single=False``.

    Raises:
        ValueError: non-numeric dtype, wrong shape, or N differing from ``n``.
    """
    arr = np.asarray(x)
    if arr.dtype.kind not in "fiub":
        raise ValueError(f"{name}: expected a real numeric array of shape {shape_text(tail)}, got dtype {arr.dtype}")
    tail = tuple(tail)
    fits = lambda shape: len(shape) == len(tail) and all(d is None or s == d for s, d in zip(shape, tail))  # noqa: E731
    single = allow_single and None not in tail and fits(arr.shape)
    if single:
        arr = arr[None]
    if arr.ndim != len(tail) + 1 or not fits(arr.shape[1:]):
        expected = shape_text(tail) + (f" or {shape_text(tail, batched=False)}" if allow_single and None not in tail else "")
        raise ValueError(f"{name}: expected shape {expected}, got {arr.shape}")
    if n is not None and arr.shape[0] != n:
        raise ValueError(f"{name}: expected batch size N = {n} (from the other arguments), got {arr.shape[0]}")
    return np.ascontiguousarray(arr, dtype=np.float64), single


def prepare_out(out: np.ndarray | None, name: str, shape: Sequence[int], dtype=np.float64) -> np.ndarray:
    """Return ``out`` after checking it, or a new array of ``shape`` and ``dtype``."""
    shape = tuple(shape)
    if out is None:
        return np.empty(shape, dtype=dtype)
    if not isinstance(out, np.ndarray):
        raise ValueError(f"{name}: expected a numpy array, got {type(out).__name__}")
    if out.shape != shape or out.dtype != np.dtype(dtype) or not out.flags.c_contiguous or not out.flags.writeable:
        raise ValueError(
            f"{name}: expected a writable C-contiguous {np.dtype(dtype)} array of shape {shape}, "
            f"got {out.dtype} {out.shape} (contiguous={out.flags.c_contiguous}, writable={out.flags.writeable})"
        )
    return out
