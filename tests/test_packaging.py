"""The installed wheel carries every module and data file of the source tree (a .gitignore pattern or a
packaging rule that drops a subpackage would otherwise pass unnoticed in a developer checkout)."""
from pathlib import Path

import pytest

import dsr
from tests.conftest import REPO_ROOT

SOURCE = REPO_ROOT / "python" / "dsr"


def _files(root: Path) -> set[str]:
    return {str(p.relative_to(root)) for ext in ("*.py", "*.json") for p in root.rglob(ext) if "__pycache__" not in p.parts}


def test_installed_package_has_every_source_file():
    installed = Path(dsr.__file__).resolve().parent
    if installed == SOURCE.resolve():
        pytest.skip("running from the source tree (PYTHONPATH=python), not from an installed wheel")
    missing = _files(SOURCE) - _files(installed)
    assert not missing, f"installed package {installed} lacks: {sorted(missing)}"
    configs = REPO_ROOT / "configs"
    shipped = {str(p.relative_to(configs)) for ext in ("*.yaml", "*.obj", "*.stl") for p in configs.rglob(ext)}
    installed_configs = {str(p.relative_to(installed / "configs")) for ext in ("*.yaml", "*.obj", "*.stl")
                         for p in (installed / "configs").rglob(ext)}
    assert shipped <= installed_configs, f"installed package lacks configs: {sorted(shipped - installed_configs)}"
