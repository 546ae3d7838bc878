"""Checkpoints: one torch file holding the method, the resolved config, the normalization statistics, the text
embeddings of the training tasks, the weights and (while training) the optimizer and RNG states.

Loading checks the format tag and version, the method, the config (it must rebuild with today's config classes,
and match a given config exactly where one is given) and the weights (strict), and raises ``CheckpointError``
saying what is wrong and in which file.
"""
from __future__ import annotations

import io
import os
from pathlib import Path

__all__ = ["FORMAT", "VERSION", "CheckpointError", "save_checkpoint", "load_checkpoint", "restore_model"]

FORMAT = "dsr-prior-checkpoint"
VERSION = 1
#: config keys that do not change what is trained (a resumed run may change them)
RUNTIME_KEYS = ("train.num_threads", "train.checkpoint_every")
_REQUIRED = ("format", "version", "method", "config", "normalizer", "texts", "model")


class CheckpointError(ValueError):
    """A checkpoint that cannot be used: unreadable, wrong format, or made with another config or code version."""


def save_checkpoint(path: str | os.PathLike, ckpt: dict) -> Path:
    import torch

    from dsr.io_utils import atomic_write_bytes

    buf = io.BytesIO()
    torch.save({"format": FORMAT, "version": VERSION, **ckpt}, buf)
    return atomic_write_bytes(path, buf.getvalue())


def load_checkpoint(path: str | os.PathLike, method: str | None = None, config=None, map_location="cpu") -> dict:
    """Read and check a checkpoint. ``config`` (a PriorConfig), when given, must equal the stored one.
    Returns the dict with ``cfg`` (the rebuilt PriorConfig) added."""
    import torch

    from dsr.prior import METHODS
    from dsr.config_loader import config_diff
    from dsr.prior.config import config_from_dict

    where = str(path)
    if not Path(path).is_file():
        raise CheckpointError(f"{where}: no such checkpoint file")
    try:
        ck = torch.load(path, map_location=map_location, weights_only=True)
    except Exception as e:  # torch raises many types for a corrupt or foreign file
        raise CheckpointError(f"{where}: not a readable prior checkpoint ({type(e).__name__}: {e})") from None
    if not isinstance(ck, dict) or ck.get("format") != FORMAT:
        raise CheckpointError(f"{where}: not a prior checkpoint (format tag {ck.get('format') if isinstance(ck, dict) else type(ck).__name__!r}, "
                              f"expected {FORMAT!r})")
    if ck.get("version") != VERSION:
        raise CheckpointError(f"{where}: checkpoint version {ck.get('version')!r}, this code reads version {VERSION}")
    missing = [k for k in _REQUIRED if k not in ck]
    if missing:
        raise CheckpointError(f"{where}: missing entries {missing}")
    if ck["method"] not in METHODS:
        raise CheckpointError(f"{where}: unknown method {ck['method']!r}; known {list(METHODS)}")
    if method is not None and ck["method"] != method:
        raise CheckpointError(f"{where}: holds method {ck['method']!r}, expected {method!r}")
    try:
        cfg = config_from_dict(ck["config"], f"{where}: config")
    except ValueError as e:
        raise CheckpointError(f"config mismatch between checkpoint and code: {e}") from None
    if config is not None:
        diff = [d for d in config_diff(ck["config"], config.to_dict()) if d.split(":")[0] not in RUNTIME_KEYS]
        if diff:
            raise CheckpointError(f"{where}: config mismatch between checkpoint and the given config: " + "; ".join(diff))
    ck["cfg"] = cfg
    return ck


def restore_model(ck: dict, where: str = "checkpoint"):
    """Build the model of a loaded checkpoint and load its weights (strict)."""
    from dsr.prior.models import build_model

    model = build_model(ck["method"], ck["cfg"])
    try:
        model.load_state_dict(ck["model"], strict=True)
    except RuntimeError as e:
        first = str(e).strip().splitlines()
        raise CheckpointError(f"{where}: weights do not match the {ck['method']} model built from its config "
                              f"(code changed?): {' '.join(first[:3])}") from None
    return model
