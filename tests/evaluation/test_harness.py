"""The evaluation harness (dsr.evaluation.harness): trials and distinct references counted, the Table 2 and
Table 3 writers, whole-episode scoring, and checkpoint selection (``dsr rl select``)."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from dsr.rl.train import train
from tests.conftest import tiny_rl_config as _tiny


def test_eval_harness_counts_trials_and_writes_table(tmp_path):
    from dsr.evaluation.harness import evaluate, load_results, write_tables

    r = evaluate("bowl", "kinematic_retargeting", num_envs=3, trials=2, seeds=[0, 1], profile="tiny",
                 progress=False, sim={"randomization": {"enabled": False}})
    assert r.episodes == 3 * 2 * 2 and 0.0 <= r.sr <= 1.0 and len(r.sr_per_seed) == 2
    assert np.isfinite(r.ote_m) and r.ote_m > 0 and np.isfinite(r.ooe_deg)
    assert list(r.conditions) == ["pos", "angle", "upright", "region", "rest"]  # the bowl's criterion
    assert all(0.0 <= v <= 1.0 for v in r.conditions.values()) and r.sr <= min(r.conditions.values())
    (tmp_path / "r.json").write_text(json.dumps([r.to_json()]))
    md = write_tables(load_results([tmp_path / "r.json"]), tmp_path / "t.md", tmp_path / "t.csv")
    assert "Kinematic retargeting" in md and "bowl SR (%)" in md
    assert "| method | pos | angle | upright | region | rest |" in md
    assert (tmp_path / "t.csv").read_text().splitlines()[1].startswith("bowl,kinematic_retargeting")


def test_the_harness_counts_the_distinct_references_it_scored(tmp_path):
    from dsr.data.demos import make_task_demos
    from dsr.data.io import save_trajectory
    from dsr.evaluation.harness import evaluate, write_tables

    demos = make_task_demos("bowl")
    for k in (1, 2):
        folder = tmp_path / f"d{k}"
        for i in range(k):
            save_trajectory(folder / f"bowl_{i}.npz", demos[i])
        r = evaluate("bowl", "kinematic_retargeting", num_envs=3, trials=2, seeds=[0, 1], profile="tiny",
                     progress=False, references={"source": "data", "data": str(folder)},
                     sim={"randomization": {"enabled": False}})
        assert r.episodes == 12 and r.distinct_references == k  # 12 episodes, but only k different ones
    assert "12 episodes on 2 distinct references" in write_tables([r], tmp_path / "t.md")


def test_tables_refuse_two_results_for_one_cell_and_the_cli_keeps_them_apart(tmp_path):
    """Two teachers of one representation on one task: the writers raise instead of keeping the last one
    silently; distinct_labels (what `dsr rl eval` applies) gives each its own row."""
    from dsr.evaluation.harness import EvalResult, distinct_labels, write_table3, write_tables

    def result(run, sr):
        return EvalResult(task="bowl", method="task_residual", label="task_residual", stage="teacher",
                          ablation="full", sr=sr, ote_m=0.1, ooe_deg=1.0, episodes=400, num_envs=100, trials=2,
                          seeds=[0, 1], checkpoint=f"runs/{run}/model_599.pt")

    a, b = result("bowl_s0", 0.088), result("bowl_std05", 0.448)
    with pytest.raises(ValueError, match="two results.*bowl_s0.*bowl_std05"):
        write_tables([a, b], tmp_path / "t.md")
    with pytest.raises(ValueError, match="stage, adaptation and task"):
        write_table3([a, b], tmp_path / "t3.md")
    md = write_tables(distinct_labels([a, b]), tmp_path / "t.md")
    assert "task_residual (bowl_s0/model_599) | 8.8 |" in md and "task_residual (bowl_std05/model_599) | 44.8 |" in md
    one = distinct_labels([result("bowl_s0", 0.5)])
    assert one[0].label == "task_residual"  # a label nobody else has is left as it is


def test_evaluation_scores_whole_episodes_and_merges_sim_sections():
    from dsr.evaluation.harness import _eval_sim_overrides

    base = {"physics": {"object_deviation_limit": 0.1, "substeps": 6}, "randomization": {"enabled": True}}
    out = _eval_sim_overrides(base, {"randomization": {"enabled": False}, "max_episode_steps": 7})
    assert out["physics"] == {"object_deviation_limit": 0.0, "substeps": 6}
    assert out["randomization"] == {"enabled": False} and out["max_episode_steps"] == 7
    assert base["physics"]["object_deviation_limit"] == 0.1  # the run's own config is left alone


def test_select_checkpoint_picks_the_best_validation_score(tmp_path, monkeypatch):
    """select_checkpoint: the highest SR wins, then the lower OTE, then the earlier iteration; every checkpoint
    is scored on the given references, in iteration order."""
    import dsr.evaluation.harness as ev

    run = tmp_path / "run"
    run.mkdir()
    for i in (0, 50, 100, 150):
        (run / f"model_{i}.pt").write_bytes(b"")
    score = {0: (0.5, 0.02), 50: (0.8, 0.03), 100: (0.8, 0.01), 150: (0.8, 0.01)}
    seen = []

    def fake_evaluate(task, method, checkpoint=None, references=None, **kw):
        i = int(Path(checkpoint).stem.split("_")[1])
        seen.append((i, references))
        sr, ote = score[i]
        return ev.EvalResult(task="bowl", method="task_residual", sr=sr, ote_m=ote, ooe_deg=1.0, episodes=10,
                             num_envs=10, trials=1, seeds=[0], sr_per_seed=[sr], checkpoint=str(checkpoint))

    monkeypatch.setattr(ev, "evaluate", fake_evaluate)
    refs = {"source": "data", "data": "VAL"}
    best, scores = ev.select_checkpoint(run, refs, progress=False)
    assert best == run / "model_100.pt"
    assert [i for i, _ in seen] == [0, 50, 100, 150] and all(r == refs for _, r in seen)
    assert [s.sr for s in scores] == [0.5, 0.8, 0.8, 0.8]
    with pytest.raises(FileNotFoundError, match="no model_"):
        ev.select_checkpoint(tmp_path, refs)


def test_cli_select_scores_every_checkpoint_and_writes_selection(tmp_path):
    from dsr.cli import main

    run = tmp_path / "r"
    train(_tiny(iterations=2, save_interval=1), run, progress=False)
    assert main(["data", "demos", "--out", str(tmp_path / "d"), "--task", "bowl"]) == 0
    val = str(tmp_path / "d" / "demos")
    assert main(["rl", "select", str(run), "--data", val, "--num-envs", "2", "--no-progress"]) == 0
    sel = json.loads((run / "selection.json").read_text())
    assert [Path(s["checkpoint"]).name for s in sel["scores"]] == ["model_0.pt", "model_1.pt"]
    assert Path(sel["best"]).name in ("model_0.pt", "model_1.pt") and sel["references"]["data"] == val
    assert max(s["sr"] for s in sel["scores"]) == next(s["sr"] for s in sel["scores"] if s["checkpoint"] == sel["best"])
    with pytest.raises(ValueError, match="give the validation references"):
        main(["rl", "select", str(run), "--no-progress"])
    with pytest.raises(ValueError, match="expected a teacher run folder"):
        main(["rl", "select", str(tmp_path / "nope"), "--data", val, "--no-progress"])
    with pytest.raises(ValueError, match="--trials: expected an integer >= 1, got 0"):
        main(["rl", "select", str(run), "--data", val, "--trials", "0", "--no-progress"])
