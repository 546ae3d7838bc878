import numpy as np
import pytest


@pytest.fixture
def rng():
    return np.random.default_rng(12345)


def random_rotations(rng: np.random.Generator, n: int) -> np.ndarray:
    """(n, 3, 3) uniformly random rotations."""
    from dsr.reference.rotation import quat_to_matrix

    return quat_to_matrix(rng.normal(size=(n, 4)))
