"""What every Warp kernel module shares: Warp's initialization (kernel cache from ``$DSR_WARP_CACHE``), the
floating types of one precision (``Reals``: the kernels are built once per precision, float32 or float64), and
the torch interop (``as_warp``: a Warp view of a torch tensor, no copy).

Warp literals are float32; every constant in a kernel is written ``real(c)`` so that one kernel source serves
both precisions.
"""
from __future__ import annotations

import functools
import os
from types import SimpleNamespace

__all__ = ["require_warp", "warp_available", "reals", "real_of", "as_warp", "warp_device"]

_INITIALIZED = False


def warp_available() -> bool:
    """True when ``warp`` (warp-lang, the optional extra ``warp``) imports."""
    try:
        import warp  # noqa: F401
    except Exception:
        return False
    return True


def require_warp():
    """Imports and initializes Warp once (kernel cache dir from $DSR_WARP_CACHE, quiet) and returns the module.

    Raises:
        ImportError: warp-lang is not installed (``pip install '.[warp]'``).
    """
    global _INITIALIZED
    try:
        import warp as wp
    except ImportError as exc:
        raise ImportError("the Warp kernel set needs warp-lang (the optional extra 'warp': pip install '.[warp]'); "
                          "use kernels='torch' without it") from exc
    if not _INITIALIZED:
        cache_dir = os.environ.get("DSR_WARP_CACHE")
        if cache_dir:
            wp.config.kernel_cache_dir = str(cache_dir)
        wp.config.quiet = True
        wp.init()
        _INITIALIZED = True
    return wp


@functools.cache
def reals(real) -> SimpleNamespace:
    """The vector and matrix types of one precision ``real`` (wp.float32 or wp.float64): ``vec2`` (an angle's
    (cos, sin)), ``vec3``, ``vec4`` (quaternions, stored w, x, y, z: not Warp's xyzw ``quat``), ``vec6``, ``vec7``
    (arm joints), ``vec15`` (the task-space positions: wrist 3 + fingertips 12), ``mat33``, ``mat66``,
    ``mat67`` (the arm Jacobian), ``mat73`` (7 points or axes as rows)."""
    wp = require_warp()
    v = lambda k: wp.types.vector(length=k, dtype=real)  # noqa: E731
    m = lambda r, c: wp.types.matrix(shape=(r, c), dtype=real)  # noqa: E731
    return SimpleNamespace(real=real, vec2=v(2), vec3=v(3), vec4=v(4), vec6=v(6), vec7=v(7), vec15=v(15), mat33=m(3, 3),
                           mat66=m(6, 6), mat67=m(6, 7), mat73=m(7, 3))


def _torch_reals():
    import torch

    wp = require_warp()
    return {torch.float32: wp.float32, torch.float64: wp.float64}


def real_of(dtype):
    """torch.float32 / torch.float64 -> wp.float32 / wp.float64.

    Raises:
        ValueError: another dtype.
    """
    table = _torch_reals()
    if dtype not in table:
        raise ValueError(f"dtype: the Warp kernels are built for torch.float32 and torch.float64, got {dtype!r}")
    return table[dtype]


def warp_device(torch_device):
    """The Warp device of a torch device (``cpu`` -> Warp's CPU device, ``cuda:k`` -> ``cuda:k``)."""
    wp = require_warp()
    return wp.device_from_torch(torch_device)


def as_warp(t, dtype=None):
    """A Warp array viewing the torch tensor ``t`` (its memory, shape and strides: no copy); ``dtype`` a Warp
    vector dtype to view the last axis as (e.g. vec3 over (N, 3)), else the scalar type."""
    wp = require_warp()
    return wp.from_torch(t, dtype=dtype, requires_grad=False)
