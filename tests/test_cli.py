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
