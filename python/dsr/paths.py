"""Where the package finds its shipped files.

The YAML configs live in the repository's top-level ``configs/``; the wheel carries a copy as ``dsr/configs``
(installed by CMakeLists.txt), so an installed package and a source checkout find the same files.
"""
from __future__ import annotations

from pathlib import Path

__all__ = ["config_dir"]

_PACKAGE = Path(__file__).resolve().parent


def config_dir(*parts: str) -> Path:
    """The shipped config folder (``configs/<parts...>``), from the installed package or the source checkout."""
    for root in (_PACKAGE / "configs", _PACKAGE.parents[1] / "configs"):
        if root.is_dir():
            return root.joinpath(*parts)
    raise FileNotFoundError(f"no shipped configs found next to {_PACKAGE} (looked for dsr/configs and ../../configs)")
