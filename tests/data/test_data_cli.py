import numpy as np

from dsr.cli import main
from dsr.data.io import load_shard


def test_cli_demos_augment_validate_plot(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["data", "demos", "--out", str(out), "--task", "bowl"]) == 0
    assert len(list((out / "demos" / "bowl").glob("*.npz"))) == 7
    assert main(["data", "augment", "--out", str(out), "--task", "bowl", "--num-per-task", "12"]) == 0
    trajs, meta = load_shard(out / "augmented" / "bowl_000.npz")
    assert len(trajs) == 12 and meta["augmentation"]["d_range_m"] == 0.2 and len(meta["params"]) == 12
    # the bowl's placements stay in its target region (configs/tasks/bowl.yaml), the redraws are recorded
    final_xy = np.array([t.object_pos[-1, :2] for t in trajs])
    assert np.all(np.abs(final_xy - [0.50, 0.23]) <= [0.18, 0.09])
    redrawn = sum(p["redraws"] > 0 for p in meta["params"])
    assert redrawn > 0 and f"{redrawn} of 12 draws redrawn" in capsys.readouterr().out
    assert main(["data", "validate", str(out)]) == 0
    bad = out / "demos" / "bowl" / "bad.npz"
    bad.write_bytes(b"PK\x03\x04junk")
    assert main(["data", "validate", str(out)]) == 1
    assert "bad.npz" in capsys.readouterr().out
    bad.unlink()
    png = tmp_path / "p.png"
    assert main(["data", "plot", str(out / "demos" / "bowl"), "--out", str(png)]) == 0
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_demos_deterministic(tmp_path):
    for k in ("a", "b"):
        assert main(["data", "demos", "--out", str(tmp_path / k), "--task", "hammer", "--seed", "4"]) == 0
    a = np.load(tmp_path / "a" / "demos" / "hammer" / "demo_03.npz")["wrist_pos"]
    b = np.load(tmp_path / "b" / "demos" / "hammer" / "demo_03.npz")["wrist_pos"]
    assert np.array_equal(a, b)


def test_augment_again_with_fewer_removes_the_earlier_runs_shards(tmp_path, capsys):
    from dsr.prior.dataset import load_augmented

    out = tmp_path / "run"
    assert main(["data", "demos", "--out", str(out), "--task", "bowl"]) == 0
    assert main(["data", "augment", "--out", str(out), "--task", "bowl", "--num-per-task", "9",
                 "--config", str(_shards_of(tmp_path, 4))]) == 0
    assert len(list((out / "augmented").glob("bowl_*.npz"))) == 3
    assert main(["data", "augment", "--out", str(out), "--task", "bowl", "--num-per-task", "4",
                 "--config", str(_shards_of(tmp_path, 4))]) == 0
    assert [p.name for p in sorted((out / "augmented").glob("bowl_*.npz"))] == ["bowl_000.npz"]
    assert len(load_augmented(out)) == 4


def _shards_of(tmp_path, size):
    p = tmp_path / f"shards_{size}.yaml"
    p.write_text(f"augment: {{shard_size: {size}}}\n")
    return p
