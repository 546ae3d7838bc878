import pytest

from dsr.cli import main


def test_demo_without_shipped_checkpoints_is_one_clear_message(tmp_path, capsys):
    # the full demo on tiny shipped checkpoints: tests/test_demo.py
    assert main(["demo", "--assets", str(tmp_path), "--out", str(tmp_path / "demo")]) == 2
    assert "dsr demo --retrain" in capsys.readouterr().err


def test_bad_flag_is_a_clear_error(capsys):
    with pytest.raises(SystemExit) as e:
        main(["demo", "--num-envs", "0"])
    assert e.value.code == 2
    assert "--num-envs must be >= 1" in capsys.readouterr().err


def test_entry_point_reports_bad_input_in_one_line(monkeypatch, capsys):
    import sys

    from dsr.cli import run

    monkeypatch.setattr(sys, "argv", ["dsr", "prior", "train", "--config", "no_such_profile"])
    assert run() == 2
    err = capsys.readouterr().err
    assert err.startswith("dsr: error: prior config") and "no_such_profile" in err and "Traceback" not in err


@pytest.mark.parametrize("argv, section", [
    (["data", "demos", "--profile", "gpu9000"], "data"),
    (["data", "augment", "--config", "gpu9000"], "data"),
    (["prior", "train", "--profile", "gpu9000"], "prior"),
    (["rl", "train", "--profile", "gpu9000"], "rl"),
    (["rl", "eval", "--task", "bowl", "--baseline", "kinematic_retargeting", "--profile", "gpu9000"], "rl"),
])
def test_a_bad_profile_is_one_line_listing_the_stages_shipped_profiles(argv, section, tmp_path, monkeypatch,
                                                                       capsys):
    """--profile is a shipped name of configs/<stage>/ or a YAML path wherever a command takes it."""
    import sys

    from dsr.cli import run
    from dsr.config_loader import known_profiles

    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(sys, "argv", ["dsr", *argv])
    assert run() == 2
    err = capsys.readouterr().err
    assert err.startswith("dsr: error: ") and "Traceback" not in err and len(err.strip().splitlines()) == 1
    assert f"{section} config 'gpu9000' not found: not a shipped profile; known profiles: " \
           f"{known_profiles(section)}" in err
    assert not any(tmp_path.iterdir())


@pytest.mark.parametrize("command", ["demo", "reproduce"])
def test_pipeline_commands_take_the_three_profiles(command, capsys):
    from dsr.cli import build_parser

    parser = build_parser()
    for name in ("tiny", "cpu", "paper"):
        assert parser.parse_args([command, "--profile", name]).profile == name
    with pytest.raises(SystemExit):
        parser.parse_args([command, "--profile", "gpu9000"])
    assert "choose from 'tiny', 'cpu', 'paper'" in capsys.readouterr().err
