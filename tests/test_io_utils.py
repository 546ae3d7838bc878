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


def test_atomic_path_renames_the_written_file_onto_the_target(tmp_path):
    from dsr.io_utils import atomic_path

    target = tmp_path / "sub" / "model.onnx"
    with atomic_path(target) as tmp:
        assert tmp.parent == target.parent and tmp != target and not tmp.exists()
        tmp.write_bytes(b"first")
        assert not target.exists()  # nothing under the final name until the block ends
    assert target.read_bytes() == b"first"
    with atomic_path(target, suffix=".tmp.onnx") as tmp:
        assert tmp.name.startswith(".model.onnx.") and tmp.name.endswith(".tmp.onnx")
        tmp.write_bytes(b"second")
    assert target.read_bytes() == b"second"
    assert sorted(f.name for f in target.parent.iterdir()) == ["model.onnx"]


def test_atomic_path_failure_mid_write_keeps_the_previous_file_and_no_temp(tmp_path):
    from dsr.io_utils import atomic_path

    target = tmp_path / "checkpoint.pt"
    target.write_bytes(b"previous")
    with pytest.raises(RuntimeError, match="disk full"):
        with atomic_path(target) as tmp:
            with open(tmp, "wb") as f:
                f.write(b"half a chec")
            raise RuntimeError("disk full")
    assert target.read_bytes() == b"previous"
    assert sorted(f.name for f in tmp_path.iterdir()) == ["checkpoint.pt"]
    # a block that writes nothing is an error too, and replaces nothing
    with pytest.raises(FileNotFoundError):
        with atomic_path(target):
            pass
    assert target.read_bytes() == b"previous"
    assert sorted(f.name for f in tmp_path.iterdir()) == ["checkpoint.pt"]


def test_atomic_write_bytes_failure_before_the_rename_keeps_the_previous_file(tmp_path, monkeypatch):
    import os

    from dsr.io_utils import atomic_write_bytes

    target = atomic_write_bytes(tmp_path / "a.json", b"{}")
    assert target.read_bytes() == b"{}"

    def failing_fsync(fd):
        raise OSError("fsync failed")

    monkeypatch.setattr(os, "fsync", failing_fsync)
    with pytest.raises(OSError, match="fsync failed"):
        atomic_write_bytes(target, b'{"x": 1}')
    assert target.read_bytes() == b"{}"
    assert sorted(f.name for f in tmp_path.iterdir()) == ["a.json"]


def test_atomic_torch_save_round_trip_and_failure_mid_write(tmp_path):
    import pickle

    torch = pytest.importorskip("torch")
    from dsr.io_utils import atomic_torch_save

    target = tmp_path / "model_1.pt"
    assert atomic_torch_save({"w": torch.arange(4.0)}, target) == target
    assert torch.equal(torch.load(target, weights_only=True)["w"], torch.arange(4.0))
    before = target.read_bytes()
    # the archive is created and the tensor's storage written, then pickling the lambda fails
    with pytest.raises((pickle.PicklingError, AttributeError)):
        atomic_torch_save({"w": torch.zeros(1000), "f": lambda: None}, target)
    assert target.read_bytes() == before
    assert sorted(f.name for f in tmp_path.iterdir()) == ["model_1.pt"]
