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


def test_a_blinded_full_teacher_acts_for_every_e_as_at_its_mean_e_and_only_a_full_teacher_is_blinded(
        tiny_full_teacher, tmp_path):
    import torch

    from dsr.evaluation.harness import evaluate, load_policy
    from dsr.rl.train import make_env

    env, vec = make_env(_tiny(sim={"randomization": {"enabled": True}}))
    obs = vec.get_observations()
    moved, at_mean = obs.clone(), obs.clone()
    moved["e"] = obs["e"] + torch.randn_like(obs["e"])
    e_mean = torch.load(tiny_full_teacher, weights_only=False)["actor_state_dict"]["obs_normalizer._mean"][0, :8]
    at_mean["e"] = e_mean.expand_as(obs["e"]).clone()
    seeing, blind = load_policy(tiny_full_teacher, vec), load_policy(tiny_full_teacher, vec, blind_intrinsics=True)
    with torch.inference_mode():
        assert torch.allclose(blind(moved), seeing(at_mean), atol=1e-6)
        assert torch.allclose(blind(obs), seeing(at_mean), atol=1e-6)
    env.close()
    r = evaluate(None, None, checkpoint=tiny_full_teacher, num_envs=2, trials=1, seeds=[0], progress=False,
                 sim={"randomization": {"enabled": True}}, blind_intrinsics=True)
    assert r.blind_intrinsics and r.label.endswith("(e at its mean)") and r.episodes == 2
    no_dynamics = train(_tiny(iterations=1), tmp_path / "nd", ablation="no_dynamics", progress=False)
    with pytest.raises(ValueError, match="'no_dynamics' teacher; expected a 'full' teacher"):
        evaluate(None, None, checkpoint=no_dynamics, num_envs=2, trials=1, seeds=[0], progress=False,
                 blind_intrinsics=True)
    with pytest.raises(ValueError, match="blind_intrinsics needs a Full teacher checkpoint"):
        evaluate("bowl", "kinematic_retargeting", num_envs=2, trials=1, seeds=[0], profile="tiny",
                 progress=False, blind_intrinsics=True)


def test_a_teacher_trained_on_one_e_is_held_at_it_under_randomization_and_one_trained_on_many_reads_e(
        tiny_full_teacher, tmp_path):
    """A teacher whose training never varied e divides any other e by its normalizer's eps: under randomization
    it is evaluated at its training e. A teacher trained under randomization keeps reading e."""
    import torch

    from dsr.evaluation.harness import evaluate, load_policy
    from dsr.rl.models import intrinsics_never_varied
    from dsr.rl.train import intrinsics_columns, make_env

    cols = intrinsics_columns()
    one_e = torch.load(tiny_full_teacher, weights_only=False)["actor_state_dict"]
    assert intrinsics_never_varied(one_e, cols)
    on, off = {"randomization": {"enabled": True}}, {"randomization": {"enabled": False}}
    held = evaluate(None, None, checkpoint=tiny_full_teacher, num_envs=2, trials=1, seeds=[0], progress=False, sim=on)
    assert held.blind_intrinsics and held.label.endswith("(e at its mean)")
    nominal = evaluate(None, None, checkpoint=tiny_full_teacher, num_envs=2, trials=1, seeds=[0], progress=False,
                       sim=off)
    assert not nominal.blind_intrinsics and not nominal.label.endswith("(e at its mean)")

    many_e = train(_tiny(iterations=1, sim=on), tmp_path / "dr", progress=False)
    assert not intrinsics_never_varied(torch.load(many_e, weights_only=False)["actor_state_dict"], cols)
    env, vec = make_env(_tiny(sim=on))
    obs = vec.get_observations()
    moved = obs.clone()
    moved["e"] = obs["e"] + 0.5
    with torch.inference_mode():
        reads = load_policy(many_e, vec)
        assert not torch.allclose(reads(moved), reads(obs), atol=1e-4)
        fixed = load_policy(tiny_full_teacher, vec)
        assert torch.allclose(fixed(moved), fixed(obs), atol=1e-6)
    env.close()
    seeing = evaluate(None, None, checkpoint=many_e, num_envs=2, trials=1, seeds=[0], progress=False, sim=on)
    assert not seeing.blind_intrinsics


def test_table3_pools_the_seeds_of_a_cell_with_their_spread_and_keeps_blinded_teachers_in_their_own_row(tmp_path):
    from dsr.evaluation.harness import EvalResult, write_table3

    def result(run, sr, ablation="full", stage="teacher", blind=False, z_rel=None):
        return EvalResult(task="bowl", method="task_residual", label=run, stage=stage, ablation=ablation, sr=sr,
                          ote_m=0.02 + sr / 10, ooe_deg=5.0, episodes=200, num_envs=100, trials=2, seeds=[0],
                          checkpoint=f"runs/{run}/model_399.pt", blind_intrinsics=blind,
                          adaptation={} if z_rel is None else {"f1_all": 0.8, "z_rel": z_rel})

    runs = [result("s0", 0.6), result("s1", 0.7), result("s2", 0.8), result("nd0", 0.5, "no_dynamics"),
            result("b0", 0.55, blind=True), result("b1", 0.65, blind=True),
            result("st0", 0.6, stage="student", z_rel=0.4), result("st1", 0.7, stage="student", z_rel=0.8)]
    md = write_table3(runs, tmp_path / "t3.md", tmp_path / "t3.csv", pool_runs=True)
    assert "| Teacher | Full (Ours) | 70.0 (60.0 / 70.0 / 80.0; spread 20.0) | 0.090 | 5.0 |" in md
    assert "| Teacher | Full (Ours), e at its mean | 60.0 (55.0 / 65.0; spread 10.0) |" in md
    assert "| Teacher | w/o Dynamics | 50.0 | 0.070 | 5.0 |" in md  # one run: no spread
    assert "| bowl | Full (Ours) | - | - | - | 0.800 | - | - | 0.600 |" in md  # the students' mean z_rel
    assert "Up to 3 runs per cell" in md and "seeds per run" in md
    assert len((tmp_path / "t3.csv").read_text().splitlines()) == 1 + len(runs)  # the CSV keeps every run
    with pytest.raises(ValueError, match="two results"):
        write_table3(runs, tmp_path / "t3.md")
    from dsr.cli import main

    (tmp_path / "r.json").write_text(json.dumps([r.to_json() for r in runs]))
    assert main(["rl", "table", str(tmp_path / "r.json"), "--out", str(tmp_path / "cli"), "--style", "table3",
                 "--pool-runs"]) == 0
    assert (tmp_path / "cli.md").read_text() == md


def test_table2_pools_the_seeds_of_a_cell_with_their_spread_and_the_mean_of_their_conditions(tmp_path):
    from dsr.evaluation.harness import EvalResult, write_tables

    def result(task, sr, method="task_residual", seed=0):
        return EvalResult(task=task, method=method, label=method, sr=sr, ote_m=0.02 + sr / 10, ooe_deg=5.0,
                          episodes=200, num_envs=100, trials=2, seeds=[0], checkpoint=f"runs/{task}_s{seed}/m.pt",
                          conditions={"pos": sr, "angle": 1.0})

    runs = [result("hammer", 0.6, seed=0), result("hammer", 0.7, seed=1), result("hammer", 0.8, seed=2),
            result("bowl", 0.9), result("hammer", 0.2, method="kinematic_retargeting")]
    md = write_tables(runs, tmp_path / "t2.md", tmp_path / "t2.csv", pool_runs=True)
    assert "| Task-space residual (ours) | 70.0 (60.0 / 70.0 / 80.0; spread 20.0) | 0.090 | 5.0 | 90.0 |" in md
    assert "| Kinematic retargeting | 20.0 | 0.040 | 5.0 | - | - | - |" in md  # one run: no spread
    assert "| Task-space residual (ours) | 70.0 | 100.0 |" in md  # the hammer's conditions: the seeds' mean
    assert "Up to 3 runs per cell" in md and "seeds per run" in md
    assert len((tmp_path / "t2.csv").read_text().splitlines()) == 1 + len(runs)  # the CSV keeps every run
    with pytest.raises(ValueError, match="two results"):
        write_tables(runs, tmp_path / "t2.md")
    assert "seeds per cell" in write_tables(runs[2:], tmp_path / "one.md")
    from dsr.cli import main

    (tmp_path / "r.json").write_text(json.dumps([r.to_json() for r in runs]))
    assert main(["rl", "table", str(tmp_path / "r.json"), "--out", str(tmp_path / "cli"), "--pool-runs"]) == 0
    assert (tmp_path / "cli.md").read_text() == md


@pytest.mark.parametrize("which, title", [
    ("on", "Table 3 under Table 9 randomization: bowl, held-out prior references, cpu_dr_prior (400 iterations), "
           "last checkpoints"),
    ("off", "The same runs without randomization")])
def test_the_shipped_randomization_table3_is_what_its_results_give(tmp_path, which, title):
    """docs/table3_randomization/: the tables are write_table3's output on the shipped results."""
    from dsr.evaluation.harness import load_results, write_table3

    folder = Path(__file__).resolve().parents[2] / "docs" / "table3_randomization"
    results = load_results(sorted(folder.glob(f"*_{which}.json")))
    assert len(results) == (15 if which == "on" else 12)  # 3 seeds x (4 or 5 rows)
    md = write_table3(results, tmp_path / "t.md", title=title, pool_runs=True)
    name = "table3_bowl.md" if which == "on" else "table3_bowl_nominal.md"
    assert (folder / name).read_text() == md


SEEDS_TITLE = "The teachers' recipes over three seeds: held-out prior references, randomization off, last checkpoints"


def test_the_shipped_teacher_seeds_table_is_what_its_results_give(tmp_path):
    """docs/teacher_seeds/: three seeds of every task's teacher recipe and kinematic retargeting, pooled per cell."""
    from dsr.evaluation.harness import load_results, write_tables

    folder = Path(__file__).resolve().parents[2] / "docs" / "teacher_seeds"
    results = load_results(sorted(folder.glob("*_off.json")))
    tasks = ("bottle", "hammer", "watering_can", "book", "bowl")
    for t in tasks:
        seeds = [r for r in results if r.task == t and r.method == "task_residual"]
        assert len(seeds) == 3 and len({r.checkpoint for r in seeds}) == 3, t
        assert sum(r.task == t and r.method == "kinematic_retargeting" for r in results) == 1, t
    md = write_tables(results, tmp_path / "t.md", title=SEEDS_TITLE, pool_runs=True)
    assert (folder / "teacher_seeds.md").read_text() == md


NOMINAL_TITLE = "The same runs without randomization"
#: docs/table3_randomization/ folders: (their results' glob, {randomization: (the table's title, its file)},
#: the teacher ablations each of whose rows holds three seeds)
SHIPPED_TABLE3 = {
    "finetune": ("*/*_{which}.json", {
        "on": ("Table 3 under Table 9 randomization: randomized fine-tunes of the shipped teachers (cpu_dr_finetune, "
               "200 iterations), held-out prior references, last checkpoints", "table3_finetune.md"),
        "off": (NOMINAL_TITLE, "table3_finetune_nominal.md")}, ("full", "no_dynamics")),
    "hammer_800": ("*_{which}.json", {
        "on": ("Table 3 under Table 9 randomization: hammer, held-out prior references, cpu_dr_prior_bowl (800 "
               "iterations), last checkpoints", "table3_hammer.md"),
        "off": (NOMINAL_TITLE, "table3_hammer_nominal.md")}, ("full", "no_dynamics")),
    "book_800": ("*_{which}.json", {
        "on": ("Table 3 under Table 9 randomization: book, held-out prior references, cpu_dr_prior_bowl (800 "
               "iterations), last checkpoints", "table3_book.md"),
        "off": (NOMINAL_TITLE, "table3_book_nominal.md")}, ("full",)),
}


@pytest.mark.parametrize("which", ["on", "off"])
@pytest.mark.parametrize("name", list(SHIPPED_TABLE3))
def test_a_shipped_table3_folder_is_what_its_results_give(tmp_path, name, which):
    """docs/table3_randomization/{finetune,hammer_800,book_800}/: each of the folder's teacher rows on three seeds
    per task, each run once, and the table write_table3 makes of them."""
    from dsr.evaluation.harness import load_results, write_table3

    pattern, tables, ablations = SHIPPED_TABLE3[name]
    folder = Path(__file__).resolve().parents[2] / "docs" / "table3_randomization" / name
    results = load_results(sorted(folder.glob(pattern.format(which=which))))
    assert results, folder
    for t in sorted({r.task for r in results}):
        for ablation in ablations:
            runs = [r.checkpoint for r in results if (r.task, r.stage, r.ablation, r.blind_intrinsics)
                    == (t, "teacher", ablation, False)]
            assert len(runs) == len(set(runs)) == 3, (t, ablation, runs)
    title, table = tables[which]
    md = write_table3(results, tmp_path / "t.md", title=title, pool_runs=True)
    assert (folder / table).read_text() == md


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
