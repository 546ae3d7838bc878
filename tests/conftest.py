import os

import numpy as np
import pytest
from hypothesis import settings

# CI runs every property test on a fixed sequence of examples, so a landing never depends on the draw; local
# runs keep exploring new examples.
settings.register_profile("ci", derandomize=True, print_blob=True)
if os.environ.get("CI"):
    settings.load_profile("ci")


@pytest.fixture
def rng():
    return np.random.default_rng(12345)


def random_rotations(rng: np.random.Generator, n: int) -> np.ndarray:
    """(n, 3, 3) uniformly random rotations."""
    from dsr.reference.rotation import quat_to_matrix

    return quat_to_matrix(rng.normal(size=(n, 4)))


REPO_ROOT = __import__("pathlib").Path(__file__).resolve().parents[1]


def menagerie_model(relative: str):
    """Path of a MuJoCo Menagerie model file, or pytest.skip with a message saying where it was looked for.

    The folder comes from the env var DSR_MENAGERIE_DIR (a mujoco_menagerie checkout), default
    ``<repository root>/../shared/robots/menagerie``.
    """
    import os
    from pathlib import Path

    root = Path(os.environ.get("DSR_MENAGERIE_DIR", REPO_ROOT.parent / "shared" / "robots" / "menagerie"))
    path = root / relative
    if not path.is_file():
        pytest.skip(f"Menagerie model not found at {path}: set DSR_MENAGERIE_DIR to a mujoco_menagerie checkout "
                    f"(the folder that holds {relative})")
    return path


@pytest.fixture
def fake_text_cache(tmp_path, monkeypatch):
    """A text encoder whose disk cache already holds unit vectors for the task texts (no model load in CI)."""
    from dsr.tasks import TASKS
    from dsr.prior import text

    enc = text.TextEncoder(cache_dir=tmp_path / "textcache")
    rng = np.random.default_rng(0)
    for spec in TASKS.values():
        e = rng.normal(size=384).astype(np.float32)
        p = enc._disk_path(spec.text)
        p.parent.mkdir(parents=True, exist_ok=True)
        np.save(p, e / np.linalg.norm(e))
    monkeypatch.setattr(text, "_DEFAULT", enc)
    return enc


def tiny_rl_config(**kw):
    """The tiny RL profile on the bowl with 4 environments and randomization off, ``kw`` overriding."""
    from dsr.rl.config import load_rl_config

    base = dict(task="bowl", num_envs=4, sim={"randomization": {"enabled": False}})
    base.update(kw)
    return load_rl_config("tiny", **base)


@pytest.fixture(scope="module")
def tiny_full_teacher(tmp_path_factory):
    """A 2-iteration Full teacher without randomization (the source of the fold, blind and sensitivity tests)."""
    from dsr.rl.train import train

    return train(tiny_rl_config(iterations=2), tmp_path_factory.mktemp("full") / "src", progress=False)
