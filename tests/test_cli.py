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
