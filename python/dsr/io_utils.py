"""Atomic file writes: write to a temporary file in the target's folder, fsync, then rename.

A crash or a bad input never leaves a half-written file behind under the final name: the previous file stays
as it was, and the temporary file is removed.

``atomic_path`` is the one mechanism: a context manager that hands out the temporary path for any writer (a
library that takes a file name: torch, ONNX, PyAV) and renames it onto the target when the block succeeds. The
other functions are writers built on it.
"""
from __future__ import annotations

import contextlib
import io
import json
import os
import secrets
from pathlib import Path
from typing import Any, Iterator

import numpy as np

__all__ = ["atomic_path", "atomic_write_bytes", "atomic_write_text", "atomic_write_json", "atomic_save_npz",
           "atomic_torch_save"]


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike, suffix: str = ".tmp") -> Iterator[Path]:
    """A temporary path beside ``path`` to write to; on leaving the block without an exception, the file written
    there is fsynced and renamed onto ``path`` (atomically replacing it); on an exception it is removed and
    ``path`` is left as it was. Creates the parent folders.

    The temporary file is ``.<name>.<pid>.<random><suffix>`` in ``path``'s folder (a hidden name that no
    ``<name>*`` or ``*.pt`` pattern of a reader matches with the default suffix); pass a suffix ending in the
    target's extension (e.g. ``".tmp.mp4"``) for writers that choose a format by it. The block must create
    the file (it is not created beforehand, so the writer's own permissions apply).

    Example::

        with atomic_path(out / "policy.onnx") as tmp:
            torch.onnx.export(module, args, str(tmp))
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.{secrets.token_hex(4)}{suffix}")
    try:
        yield tmp
        fd = os.open(tmp, os.O_RDONLY)  # FileNotFoundError when the block wrote nothing
        try:
            os.fsync(fd)
        finally:
            os.close(fd)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically; creates parent folders. Returns the path."""
    path = Path(path)
    with atomic_path(path) as tmp, open(tmp, "xb") as f:
        f.write(data)
    return path


def atomic_write_text(path: str | os.PathLike, text: str) -> Path:
    return atomic_write_bytes(path, text.encode("utf-8"))


def atomic_write_json(path: str | os.PathLike, obj: Any, indent: int = 2) -> Path:
    """JSON with numpy arrays and scalars converted to lists and Python numbers."""

    def default(o):
        if isinstance(o, np.ndarray):
            return o.tolist()
        if isinstance(o, np.generic):
            return o.item()
        if isinstance(o, Path):
            return str(o)
        raise TypeError(f"not JSON serializable: {type(o).__name__}")

    return atomic_write_text(path, json.dumps(obj, indent=indent, default=default) + "\n")


def atomic_save_npz(path: str | os.PathLike, compressed: bool = True, **arrays: np.ndarray) -> Path:
    """``numpy.savez[_compressed]`` to ``path`` atomically (the name is kept exactly, no .npz appended)."""
    buf = io.BytesIO()
    (np.savez_compressed if compressed else np.savez)(buf, **arrays)
    return atomic_write_bytes(path, buf.getvalue())


def atomic_torch_save(obj: Any, path: str | os.PathLike) -> Path:
    """``torch.save(obj, path)`` atomically (e.g. a training checkpoint: a crash mid-write leaves the previous
    one intact). Returns the path."""
    import torch

    path = Path(path)
    with atomic_path(path) as tmp:
        torch.save(obj, tmp)
    return path
