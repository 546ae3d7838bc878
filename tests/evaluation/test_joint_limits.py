"""App. F joint-limit analysis (dsr.evaluation.joint_limits): finite differences, near-limit counting, and
``dsr rl joint-limits`` end to end on a tiny teacher."""
from __future__ import annotations

import json

import numpy as np
import pytest

from dsr.evaluation.joint_limits import (ArmLimits, EpisodeTrace, finite_differences, limit_report, limit_usage,
                                         near_limit_counts)

DT = 1.0 / 120.0


def test_finite_differences_of_a_sinusoid_are_its_derivatives_at_the_midpoints():
    """q = A sin(w t): the n-th difference / dt^n is the n-th derivative at (k + n/2) dt, to O((w dt)^2)."""
    t = np.arange(600) * DT
    A, w = np.array([0.3, 1.0, 0.05]), 2 * np.pi * np.array([0.5, 1.0, 2.0])  # (3,) joints
    q = A * np.sin(w * t[:, None])  # (T, 3)
    v, a, j = finite_differences(q, DT)
    assert (v.shape, a.shape, j.shape) == ((599, 3), (598, 3), (597, 3))
    exact = [lambda s: A * w * np.cos(w * s), lambda s: -A * w ** 2 * np.sin(w * s),
             lambda s: -A * w ** 3 * np.cos(w * s)]
    for n, (x, f) in enumerate(zip((v, a, j), exact), start=1):
        s = (np.arange(x.shape[0])[:, None] + n / 2) * DT
        scale = A * w ** n
        err = np.abs(x - f(s)).max(axis=0) / scale
        assert np.all(err < 0.25 * (w * DT) ** 2), (n, err)
    # a cubic has an exactly constant third difference: 6 c
    c = np.array([[2.0, -5.0]])
    j3 = finite_differences(c * t[:50, None] ** 3, DT)[2]
    np.testing.assert_allclose(j3, np.broadcast_to(6 * c, j3.shape), rtol=1e-6)


def test_near_limit_counts_on_a_synthetic_trace():
    lo, hi = np.array([-1.0, 0.0]), np.array([1.0, 4.0])
    # usage: joint 0 |x| / 1, joint 1 |x - 2| / 2; near at usage >= 0.9, over at > 1
    x = np.array([[0.0, 2.0],    # both at the middle
                  [0.95, 3.7],   # joint 0 near; joint 1 (0.85) not
                  [-0.91, 0.1],  # both near (joint 1: 0.95)
                  [1.2, 4.5],    # both beyond: near and over
                  [0.89, 0.0],   # joint 0 not; joint 1 exactly at its limit: near, not over
                  [-1.0, 2.5]])  # joint 0 at its limit; joint 1 (0.25) not
    u = limit_usage(x, lo, hi)
    np.testing.assert_allclose(u[:, 1], [0.0, 0.85, 0.95, 1.25, 1.0, 0.25])
    c = near_limit_counts(x, lo, hi, near=0.9)
    assert c["frames"] == 6
    np.testing.assert_array_equal(c["near"], [4, 3])
    np.testing.assert_array_equal(c["over"], [1, 1])
    np.testing.assert_allclose(c["max_usage"], [1.2, 1.25])
    empty = near_limit_counts(np.zeros((0, 2)), lo, hi, near=0.9)
    assert empty["frames"] == 0 and np.isnan(empty["max_usage"]).all() and not empty["near"].any()


def test_limit_report_counts_a_known_excursion_against_the_description_limits():
    """Commanded targets at every joint's middle, except joint 4 within 1 % of the range from q_max for frames
    10-19: 10 position frames near; the two steps give 2 velocity, 4 acceleration, 6 jerk frames beyond the
    limits (a step of ~half the range in 1/120 s)."""
    from dsr.robot.description import load_description

    lim = ArmLimits.from_description()
    arm = load_description().arm
    np.testing.assert_array_equal(lim.q_min, arm.q_min)  # the description is the one source of the numbers
    np.testing.assert_array_equal(lim.dddq_max, arm.dddq_max)
    mid = (lim.q_min + lim.q_max) / 2
    q_cmd = np.repeat(mid[None], 50, axis=0)
    q_cmd[10:20, 3] = lim.q_max[3] - 0.01 * (lim.q_max[3] - lim.q_min[3])
    q = np.repeat(mid[None], 8, axis=0)
    q[2, 5] = lim.q_min[5]  # one measured frame at a limit
    dq = np.zeros((8, 7))
    dq[3:6, 0] = 0.95 * lim.dq_max[0]  # three measured velocity frames above 90 %, none over
    tr = EpisodeTrace(q_cmd=q_cmd, q=q, dq=dq, success=False, diverged=False, reference=b"")
    diverged = EpisodeTrace(q_cmd=q_cmd + 9.0, q=q, dq=dq, success=False, diverged=True, reference=b"")
    rep = limit_report([tr, diverged], lim, DT)  # a diverged episode is left out
    cmd, meas = rep["commanded"], rep["measured"]
    near = {k: [cmd[k][n]["near"] for n in lim.names] for k in cmd}
    assert near == {"position": [0, 0, 0, 10, 0, 0, 0], "velocity": [0, 0, 0, 2, 0, 0, 0],
                    "acceleration": [0, 0, 0, 4, 0, 0, 0], "jerk": [0, 0, 0, 6, 0, 0, 0]}
    assert [cmd[k]["joint4"]["over"] for k in cmd] == [0, 2, 4, 6]
    assert [cmd[k]["joint1"]["frames"] for k in cmd] == [50, 49, 48, 47]
    assert cmd["position"]["joint4"]["fraction"] == pytest.approx(0.2)
    assert cmd["position"]["joint4"]["max_usage"] == pytest.approx(0.98)
    assert cmd["position"]["joint1"]["max_usage"] == pytest.approx(0.0)
    assert cmd["velocity"]["joint4"]["max_usage"] == pytest.approx(
        0.49 * (lim.q_max[3] - lim.q_min[3]) / DT / lim.dq_max[3])
    assert [meas["position"][n]["near"] for n in lim.names] == [0, 0, 0, 0, 0, 1, 0]
    assert [meas["velocity"][n]["near"] for n in lim.names] == [3, 0, 0, 0, 0, 0, 0]
    assert meas["velocity"]["joint1"]["over"] == 0 and meas["velocity"]["joint1"]["max_usage"] == pytest.approx(0.95)


@pytest.fixture(scope="module")
def tiny_teacher(tmp_path_factory):
    """A 1-iteration bowl teacher of the tiny profile (2 environments, no randomization)."""
    from dsr.rl.config import load_rl_config
    from dsr.rl.train import train

    cfg = load_rl_config("tiny", task="bowl", num_envs=2, iterations=1, threads=1,
                         sim={"randomization": {"enabled": False}})
    run = tmp_path_factory.mktemp("teacher") / "run"
    train(cfg, run, progress=False)
    return run


def test_cli_writes_the_figure_json_and_table(tiny_teacher, tmp_path, capsys):
    from dsr.cli import main

    out = tmp_path / "jl" / "bowl"
    assert main(["rl", "joint-limits", str(tiny_teacher), "--task", "bowl", "--episodes", "2", "--threads", "1",
                 "--out", str(out)]) == 0
    assert "wrote" in capsys.readouterr().out
    assert out.with_suffix(".png").stat().st_size > 10_000
    res = json.loads(out.with_suffix(".json").read_text())
    assert res["task"] == "bowl" and res["episodes"] == 2 and res["randomization"] == "off"
    assert res["rates_hz"] == {"commanded": pytest.approx(120.0), "measured": pytest.approx(20.0)}
    assert res["plotted_episode"] in (0, 1)
    for m in ("kinematic_retargeting", "policy"):
        r = res["methods"][m]
        steps = [s for s, d in zip(r["policy_steps"], r["diverged"]) if not d]
        # the initial pose, then 6 commanded targets per policy step; the measured state once per policy step
        assert r["commanded"]["position"]["joint1"]["frames"] == sum(1 + 6 * s for s in steps)
        assert r["commanded"]["jerk"]["joint7"]["frames"] == sum(6 * s - 2 for s in steps)
        assert r["measured"]["velocity"]["joint3"]["frames"] == sum(steps)
        for qty in ("position", "velocity", "acceleration", "jerk"):
            for j in r["commanded"][qty].values():
                assert 0 <= j["near"] <= j["frames"] and j["max_usage"] >= 0
    md = out.with_suffix(".md").read_text()
    assert "| joint7 | Kinematic retargeting |" in md and "| joint1 | Policy (Task-space residual (ours)) |" in md
    assert "Commanded joint targets, 120 Hz" in md


def test_cli_refuses_bad_input(tiny_teacher, tmp_path, monkeypatch, capsys):
    from dsr.cli import main, run

    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(ValueError, match="no checkpoint"):
        main(["rl", "joint-limits", str(empty), "--out", str(tmp_path / "x")])
    with pytest.raises(ValueError, match="--task: .* is a 'bowl' policy, not 'hammer'"):
        main(["rl", "joint-limits", str(tiny_teacher), "--task", "hammer", "--out", str(tmp_path / "x")])
    with pytest.raises(ValueError, match="--episodes: expected an integer >= 1, got 0"):
        main(["rl", "joint-limits", str(tiny_teacher), "--episodes", "0", "--out", str(tmp_path / "x")])
    with pytest.raises(ValueError, match=r"--plot-episode: expected an episode in \[0, 2\), got 2"):
        main(["rl", "joint-limits", str(tiny_teacher), "--episodes", "2", "--plot-episode", "2", "--out",
              str(tmp_path / "x")])
    with pytest.raises(ValueError, match="--data: expected a folder"):
        main(["rl", "joint-limits", str(tiny_teacher), "--data", str(tmp_path / "none"), "--out", str(tmp_path / "x")])
    monkeypatch.setattr("sys.argv", ["dsr", "rl", "joint-limits", str(empty)])
    assert run() == 2
    assert "dsr: error: joint-limits: " in capsys.readouterr().err
    assert not list(tmp_path.glob("x.*"))
