"""The data stage's profiles (configs/data/*.yaml): `dsr data demos|augment --profile NAME_OR_YAML` (alias
`--config`), the resolved config saved next to the outputs, command-line overrides, and the errors."""
from __future__ import annotations

import dataclasses
import sys

import numpy as np
import pytest

from dsr.cli import main
from dsr.config_loader import config_diff
from dsr.data.config import DATA_CONFIG_FILE, DataConfig, load_config
from dsr.data.io import load_shard


def _as_dict(cfg: DataConfig) -> dict:
    return dataclasses.asdict(cfg)


def test_cpu_is_the_defaults_and_the_others_change_only_their_keys():
    """`cpu` is the dataclass defaults (so a command without --profile makes the same data); each other shipped
    profile differs from it in the keys its header names."""
    cpu = load_config("cpu")
    assert cpu == DataConfig() == load_config(None) == load_config()
    diff = {name: config_diff(_as_dict(cpu), _as_dict(load_config(name)))
            for name in ("tiny", "paper", "augment_5cm", "noise_free")}
    assert diff == {"tiny": ["augment.num_per_task: 300 != 4"],
                    "paper": ["augment.goal_in_region: True != False"],
                    "augment_5cm": ["augment.d_range_m: 0.2 != 0.05"],
                    "noise_free": ["demos.keypoint_noise_m: 0.0005 != 0.0"]}
    paper = load_config("paper").augment
    assert (paper.num_per_task, paper.num_frames, paper.d_range_m) == (300, 220, 0.20)  # App. A


def test_augment_profile_tiny_end_to_end(tmp_path):
    out = tmp_path / "d"
    assert main(["data", "demos", "--out", str(out), "--task", "bowl", "--profile", "tiny"]) == 0
    assert main(["data", "augment", "--out", str(out), "--task", "bowl", "--profile", "tiny"]) == 0
    trajs, meta = load_shard(out / "augmented" / "bowl_000.npz")
    tiny = load_config("tiny")
    assert len(trajs) == tiny.augment.num_per_task == 4 and trajs[0].num_frames == 220
    assert meta["augmentation"] == tiny.augment.to_dict()
    # the resolved sections are saved next to the outputs and load back as the profile
    assert load_config(out / "augmented" / DATA_CONFIG_FILE).augment == tiny.augment
    assert load_config(out / "demos" / DATA_CONFIG_FILE).demos == tiny.demos
    assert "profile tiny" in (out / "augmented" / DATA_CONFIG_FILE).read_text().splitlines()[0]
    assert main(["data", "validate", str(out)]) == 0


def test_noise_free_demos_are_the_twins_of_the_noisy_ones(tmp_path):
    """`noise_free` changes the keypoints' noise only: every pose, the timing and the augmentation draws are the
    same, and the keypoints differ by the noise's std."""
    from dsr.data.demos import KEYPOINT_NOISE_M, make_demo
    from dsr.prior.dataset import load_augmented

    for name in ("cpu", "noise_free"):
        assert main(["data", "demos", "--out", str(tmp_path / name), "--task", "hammer", "--profile", name]) == 0
        assert main(["data", "augment", "--out", str(tmp_path / name), "--task", "hammer", "--profile", name,
                     "--num-per-task", "6", "--seed", "1"]) == 0
    noisy, clean = (load_augmented(tmp_path / name) for name in ("cpu", "noise_free"))
    np.testing.assert_array_equal(noisy.x[..., :18], clean.x[..., :18])  # wrist and object poses
    np.testing.assert_array_equal(noisy.o0, clean.o0)
    a, b = make_demo("hammer", 0.1, seed=3), make_demo("hammer", 0.1, seed=3, keypoint_noise_m=0.0)
    np.testing.assert_array_equal(a.wrist_pos, b.wrist_pos)
    assert np.std(a.keypoints - b.keypoints) == pytest.approx(KEYPOINT_NOISE_M, rel=0.05)
    assert not np.array_equal(noisy.x[..., 18:], clean.x[..., 18:])
    with pytest.raises(ValueError, match="keypoint_noise_m: expected a finite std >= 0"):
        make_demo("hammer", 0.1, seed=3, keypoint_noise_m=-1e-3)


def test_command_line_flags_override_the_profile(tmp_path):
    out = tmp_path / "d"
    assert main(["data", "demos", "--out", str(out), "--task", "book", "--profile", "tiny", "--seed", "2"]) == 0
    assert main(["data", "augment", "--out", str(out), "--task", "book", "--profile", "tiny",
                 "--num-per-task", "2", "--seed", "3"]) == 0
    trajs, meta = load_shard(out / "augmented" / "book_000.npz")
    assert len(trajs) == 2 and meta["seed"] == 3
    saved = load_config(out / "augmented" / DATA_CONFIG_FILE).augment
    assert (saved.num_per_task, saved.seed) == (2, 3)
    assert load_config(out / "demos" / DATA_CONFIG_FILE).demos.seed == 2


def test_config_is_an_alias_of_profile(tmp_path):
    from dsr.cli import build_parser

    parser = build_parser()
    for command in ("demos", "augment"):
        a = parser.parse_args(["data", command, "--config", "augment_5cm"])
        b = parser.parse_args(["data", command, "--profile", "augment_5cm"])
        assert vars(a) == vars(b) and a.profile == "augment_5cm"
        assert parser.parse_args(["data", command]).profile == "cpu"
    arrays = []
    for flag in ("--config", "--profile"):
        out = tmp_path / flag.strip("-")
        assert main(["data", "demos", "--out", str(out), "--task", "bowl"]) == 0
        assert main(["data", "augment", "--out", str(out), "--task", "bowl", "--num-per-task", "3",
                     flag, "augment_5cm"]) == 0
        trajs, meta = load_shard(out / "augmented" / "bowl_000.npz")
        assert meta["augmentation"]["d_range_m"] == 0.05
        arrays.append(np.stack([t.object_pos for t in trajs]))
    assert np.array_equal(*arrays)


def test_an_unknown_key_in_a_data_yaml_names_the_dotted_key(tmp_path):
    bad = tmp_path / "mine.yaml"
    bad.write_text("base: cpu\naugment: {d_range: 0.1}\n")
    with pytest.raises(ValueError, match=r"mine\.yaml: unknown key\(s\) 'augment\.d_range'; known in augment: "
                                         r"\[.*'d_range_m'"):
        main(["data", "augment", "--out", str(tmp_path), "--profile", str(bad)])
    bad.write_text("demos: {num_per_task: seven}\n")
    with pytest.raises(ValueError, match=r"mine\.yaml: demos\.num_per_task: expected an int, got 'seven'"):
        main(["data", "demos", "--out", str(tmp_path), "--config", str(bad)])
    assert not (tmp_path / "demos").exists()


@pytest.mark.parametrize("command", ["demos", "augment"])
def test_a_bad_profile_name_lists_the_shipped_ones(tmp_path, monkeypatch, capsys, command):
    from dsr.cli import run

    monkeypatch.setattr(sys, "argv", ["dsr", "data", command, "--out", str(tmp_path), "--profile", "gpu9000"])
    assert run() == 2
    err = capsys.readouterr().err
    assert err.startswith("dsr: error: data config 'gpu9000' not found: not a shipped profile; known profiles: "
                          "['augment_5cm', 'cpu', 'noise_free', 'paper', 'tiny']") and "Traceback" not in err
    assert not any(tmp_path.iterdir())
