"""Randomization-term sensitivity (dsr.evaluation.sensitivity, ``dsr rl sensitivity``): one group of Table 9 terms
randomized at a time, every other term pinned to the nominal model."""
from __future__ import annotations

import json

import numpy as np
import pytest
import torch


def test_randomize_only_samples_its_terms_and_pins_the_rest_to_the_nominal_model(tiny_full_teacher):
    from dsr.evaluation.sensitivity import nominal_parameters, randomize_only
    from dsr.rl.config import rl_config_from_dict
    from dsr.rl.train import make_env
    from dsr.sim.randomization import PARAM_NAMES

    nominal = nominal_parameters(tiny_full_teacher)
    assert nominal["object_scale"] == 1.0 and nominal["object_mass"] > 0
    base = torch.load(tiny_full_teacher, map_location="cpu", weights_only=False)["dsr_config"]
    for terms in ((), ("object_mass", "robot_static_friction")):
        d = {**base, "num_envs": 6, "sim": {**base["sim"], "randomization": randomize_only(terms, nominal)}}
        env, _ = make_env(rl_config_from_dict(d, "test"))
        p = env.randomizer.params
        for name in PARAM_NAMES:
            varies = np.ptp(np.asarray(p[name]).reshape(6, -1), axis=0).max() > 0
            assert varies == (name in terms), name
            if name not in terms:
                np.testing.assert_allclose(p[name], np.broadcast_to(env.randomizer.nominal[name], p[name].shape))
        if not terms:  # every range pinned: the instance models are the nominal model
            m = env.backend.instance_model(3)
            np.testing.assert_array_equal(m.body_mass, env.model.body_mass)
            np.testing.assert_array_equal(m.geom_friction, env.model.geom_friction)
        env.close()
    with pytest.raises(ValueError, match="unknown Table 9 terms.*object_weight"):
        randomize_only(("object_weight",), nominal)


def test_cli_sensitivity_writes_a_row_per_group(tiny_full_teacher, tmp_path, monkeypatch):
    from dsr.cli import main

    out = tmp_path / "sens"
    assert main(["rl", "sensitivity", str(tiny_full_teacher), "--groups", "object_mass,gravity", "--num-envs", "2",
                 "--trials", "1", "--out", str(out), "--no-progress"]) == 0
    rows = json.loads(out.with_suffix(".json").read_text())
    assert [r["label"] for r in rows] == ["nominal", "object_mass", "gravity", "all"]
    assert all(r["episodes"] == 2 for r in rows)
    md = out.with_suffix(".md").read_text()
    assert "| object_mass |" in md and out.with_suffix(".png").stat().st_size > 0
    assert out.with_suffix(".csv").read_text().splitlines()[0] == "label,sr,ote_m,ooe_deg,episodes"
    # the same override in dsr rl eval reaches the instance models' contact sides
    from dsr.evaluation import harness as ev

    seen, real = {}, ev._eval_sim_overrides
    monkeypatch.setattr(ev, "_eval_sim_overrides", lambda base, sim: seen.setdefault("sim", real(base, sim)))
    assert main(["rl", "eval", str(tiny_full_teacher), "--randomization", "on", "--contact-combine", "average",
                 "--num-envs", "2", "--trials", "1", "--seeds", "1", "--no-progress"]) == 0
    assert seen["sim"]["randomization"] == {**seen["sim"]["randomization"], "enabled": True, "contact_combine": "average"}
    with pytest.raises(ValueError, match="--groups: unknown term groups.*masss"):
        main(["rl", "sensitivity", str(tiny_full_teacher), "--groups", "masss", "--no-progress"])


def test_term_sensitivity_pins_every_term_outside_its_row_and_can_sample_table9s_ranges(tiny_full_teacher,
                                                                                      monkeypatch):
    from dsr.evaluation import harness as ev
    from dsr.evaluation.sensitivity import term_sensitivity
    from dsr.sim.config import PARAM_NAMES

    seen = []
    monkeypatch.setattr(ev, "evaluate", lambda *a, label="", sim=None, **k: seen.append((label, sim["randomization"])))
    for table9, extra, expect in ((False, {}, None), (True, {}, [0.1, 1.0]), (True, {"object_mass": [0.3, 0.35]}, [0.3, 0.35])):
        seen.clear()
        term_sensitivity(tiny_full_teacher, groups=["object_mass"], progress=False, table9_ranges=table9,
                         sim={"randomization": {"contact_combine": "average", **extra}})
        rows = dict(seen)
        assert list(rows) == ["nominal", "object_mass", "all"]
        assert all(r["enabled"] and r["contact_combine"] == "average" for r in rows.values())
        # the row's own terms: the run's ranges (left to the run's config), Table 9's, or the caller's explicit ones
        assert rows["object_mass"].get("object_mass") == expect
        for p in set(PARAM_NAMES) - {"object_mass"}:  # every other term pinned: a zero-width range
            assert rows["object_mass"][p][0] == rows["object_mass"][p][1]
        assert rows["nominal"]["object_mass"][0] == rows["nominal"]["object_mass"][1]


def test_sweep_values_spread_a_group_over_its_ranges_at_one_fraction():
    from dsr.evaluation.sensitivity import sweep_values

    ranges = {"object_static_friction": [0.2, 0.6], "object_dynamic_friction": [0.1, 0.5], "object_mass": [0.1, 1.0]}
    rows = sweep_values("object_friction", ranges, 3)
    np.testing.assert_allclose([r["object_static_friction"] for r in rows], [[0.2, 0.2], [0.4, 0.4], [0.6, 0.6]])
    np.testing.assert_allclose([r["object_dynamic_friction"] for r in rows], [[0.1, 0.1], [0.3, 0.3], [0.5, 0.5]])
    assert all(set(r) == {"object_static_friction", "object_dynamic_friction"} for r in rows)
    with pytest.raises(ValueError, match="at least 2 points"):
        sweep_values("object_mass", ranges, 1)
    with pytest.raises(ValueError, match="unknown term group 'mass'"):
        sweep_values("mass", ranges, 3)


def test_term_sweep_pins_one_group_at_each_value_and_adds_kinematic_retargeting(tiny_full_teacher, monkeypatch):
    from dsr.evaluation import harness as ev
    from dsr.evaluation.harness import EvalResult
    from dsr.evaluation.sensitivity import nominal_parameters, term_sweep
    from dsr.sim.config import PARAM_NAMES

    seen = []

    def fake(task, method, checkpoint=None, sim=None, references=None, label="", **k):
        seen.append((label, method, checkpoint, references, sim["randomization"]))
        mass = sim["randomization"]["object_mass"][0]
        return EvalResult(task or "t", method or "task_residual", sr=1.0 - mass, ote_m=0.0, ooe_deg=0.0, episodes=2,
                          num_envs=2, trials=1, seeds=[0], label=label)

    monkeypatch.setattr(ev, "evaluate", fake)
    nominal = nominal_parameters(tiny_full_teacher)
    pts = term_sweep([tiny_full_teacher], groups=["object_mass", "gravity"], points=3, kinematic_retargeting=True,
                     table9_ranges=True, progress=False)
    assert len(pts) == 2 * 2 * 3 and len(seen) == len(pts)
    assert [p.value for p in pts if p.group == "object_mass"][:3] == pytest.approx([0.1, 0.55, 1.0])
    for (label, method, ck, refs, rnd), p in zip(seen, pts):
        assert rnd["enabled"] and p.result.sr == pytest.approx(1.0 - rnd["object_mass"][0])
        for name in PARAM_NAMES:  # a zero-width range everywhere: the swept value or the nominal model's
            assert rnd[name][0] == rnd[name][1]
            if name not in ({"object_mass"} if p.group == "object_mass" else {"gravity_z_offset"}):
                assert rnd[name][0] == pytest.approx(nominal[name])
        if label == "kinematic_retargeting":  # the reference alone, on the checkpoint's own references
            assert ck is None and method == "kinematic_retargeting" and refs is not None
        else:
            assert ck == tiny_full_teacher and refs is None


def test_cli_sensitivity_sweep_writes_a_curve_per_policy(tiny_full_teacher, tmp_path):
    from dsr.cli import main

    out = tmp_path / "sweep"
    assert main(["rl", "sensitivity", str(tiny_full_teacher), "--sweep", "2", "--groups", "object_mass",
                 "--kinematic-retargeting", "--num-envs", "2", "--trials", "1", "--out", str(out),
                 "--no-progress"]) == 0
    rows = json.loads(out.with_suffix(".json").read_text())
    assert [(r["policy"] == "kinematic_retargeting", r["group"]) for r in rows] == \
        [(False, "object_mass")] * 2 + [(True, "object_mass")] * 2
    assert out.with_suffix(".csv").read_text().splitlines()[0].startswith("policy,group,param,value,sr")
    md = out.with_suffix(".md").read_text()
    assert "| object_mass (object_mass) |" in md and "kinematic_retargeting" in md
    assert out.with_suffix(".png").stat().st_size > 0
    with pytest.raises(ValueError, match="--sweep: expected at least 2"):
        main(["rl", "sensitivity", str(tiny_full_teacher), "--sweep", "1", "--no-progress"])
    with pytest.raises(ValueError, match="add --sweep"):
        main(["rl", "sensitivity", str(tiny_full_teacher), "--kinematic-retargeting", "--no-progress"])
    other = tmp_path / "other_task.pt"
    ck = torch.load(tiny_full_teacher, weights_only=False)
    torch.save({**ck, "dsr_config": {**ck["dsr_config"], "task": "hammer"}}, other)
    with pytest.raises(ValueError, match="'hammer' policy.*compare policies of one task"):
        main(["rl", "sensitivity", str(tiny_full_teacher), "--sweep", "2", "--compare", str(other), "--no-progress"])
    with pytest.raises(ValueError, match="choose one"):
        main(["rl", "sensitivity", str(tiny_full_teacher), "--sweep", "2", "--leave-one-out", "--no-progress"])


def test_leave_one_out_rows_randomize_every_term_but_one_group(tiny_full_teacher, monkeypatch, tmp_path):
    from dsr.evaluation import harness as ev
    from dsr.evaluation.harness import EvalResult
    from dsr.evaluation.sensitivity import TERM_GROUPS, term_sensitivity, write_sensitivity
    from dsr.sim.config import PARAM_NAMES

    seen = {}

    def fake(task, method, label="", sim=None, **k):
        seen[label] = sim["randomization"]
        pinned = sum(1 for p in PARAM_NAMES if p in sim["randomization"])
        return EvalResult("bowl", "task_residual", sr=pinned / len(PARAM_NAMES), ote_m=0.0, ooe_deg=0.0, episodes=2,
                          num_envs=2, trials=1, seeds=[0], label=label)

    monkeypatch.setattr(ev, "evaluate", fake)
    results = term_sensitivity(tiny_full_teacher, groups=["object_mass", "robot_friction"], progress=False,
                               leave_one_out=True)
    assert [r.label for r in results] == ["nominal", "all", "all but object_mass", "all but robot_friction"]
    assert set(seen["all"]) & set(PARAM_NAMES) == set()  # every range the run's own
    for g in ("object_mass", "robot_friction"):
        row = seen[f"all but {g}"]
        assert {p for p in PARAM_NAMES if p in row} == set(TERM_GROUPS[g])
        assert all(row[p][0] == row[p][1] for p in TERM_GROUPS[g])
    md = write_sensitivity(results, tmp_path / "loo")
    every = results[1].sr
    assert f"| all but object_mass | {100 * results[2].sr:.1f} | {100 * (results[2].sr - every):+.1f} |" in md
