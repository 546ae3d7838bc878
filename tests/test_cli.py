import pytest

from dsr.cli import main


def test_demo_runs_and_reports_every_stage(capsys):
    assert main(["demo", "--num-envs", "64", "--seed", "3"]) == 0
    out = capsys.readouterr().out
    for stage in ("residual step", "quintic", "arm DLS IK", "hand analytic IK", "converged"):
        assert stage in out
    assert "flagged in 1 env" in out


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
