import numpy as np
import pytest

from dsr.io_utils import atomic_save_npz, atomic_write_json


def test_atomic_npz_round_trip(tmp_path):
    p = atomic_save_npz(tmp_path / "a" / "x.npz", x=np.arange(3.0))
    assert np.array_equal(np.load(p)["x"], np.arange(3.0))
    assert sorted(f.name for f in p.parent.iterdir()) == ["x.npz"]


def test_failed_write_leaves_nothing(tmp_path):
    with pytest.raises(TypeError):
        atomic_write_json(tmp_path / "bad.json", {"x": object()})
    assert list(tmp_path.iterdir()) == []
