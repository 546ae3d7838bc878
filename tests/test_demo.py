"""The main job: the shipped-checkpoint manifest, `dsr demo` on tiny shipped assets (made here by
`dsr demo --retrain --profile tiny`), and `dsr reproduce` on the same tiny runs (its markdown shows the json's
numbers)."""
import json
import re
from pathlib import Path

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from dsr.assets import AssetEntry, AssetError, find, load_manifest, sha256_file, write_manifest  # noqa: E402
from dsr.cli import main  # noqa: E402


def _manifest_with(tmp_path, content=b"weights"):
    (tmp_path / "prior_mmfp.pt").write_bytes(content)
    e = AssetEntry(file="prior_mmfp.pt", kind="prior", method="mmfp", profile="tiny", command="dsr prior train",
                   sha256=sha256_file(tmp_path / "prior_mmfp.pt"), size=len(content))
    write_manifest(tmp_path, [e])
    return tmp_path / "prior_mmfp.pt"


def test_manifest_finds_verified_files_and_names_missing_or_corrupt_ones(tmp_path):
    path = _manifest_with(tmp_path)
    assert find("prior", root=tmp_path) == path
    assert find("teacher", "bowl", root=tmp_path, required=False) is None
    with pytest.raises(AssetError, match=r"no shipped teacher checkpoint for task 'bowl'.*dsr demo --retrain"):
        find("teacher", "bowl", root=tmp_path)
    path.write_bytes(b"weightz")  # same size, other bytes: only the sha256 tells
    with pytest.raises(AssetError, match=r"prior_mmfp\.pt is corrupt"):
        find("prior", root=tmp_path)
    path.unlink()
    with pytest.raises(AssetError, match=r"prior_mmfp\.pt is missing.*dsr demo --retrain"):
        find("prior", root=tmp_path)
    (tmp_path / "manifest.json").unlink()
    with pytest.raises(AssetError, match=r"manifest\.json does not exist.*dsr demo --retrain"):
        load_manifest(tmp_path)


def test_manifest_rejects_unknown_keys_and_kinds(tmp_path):
    _manifest_with(tmp_path)
    d = json.loads((tmp_path / "manifest.json").read_text())
    d["files"][0]["colour"] = "red"
    (tmp_path / "manifest.json").write_text(json.dumps(d))
    with pytest.raises(AssetError, match=r"files\[0\]: unknown keys \['colour'\]"):
        load_manifest(tmp_path)
    del d["files"][0]["colour"]
    d["files"][0]["kind"] = "critic"
    (tmp_path / "manifest.json").write_text(json.dumps(d))
    with pytest.raises(AssetError, match=r"kind: expected one of"):
        load_manifest(tmp_path)
    d["files"][0].update(kind="baseline", task="bowl", method="")
    (tmp_path / "manifest.json").write_text(json.dumps(d))
    with pytest.raises(AssetError, match=r"a baseline entry needs its action representation"):
        load_manifest(tmp_path)


def test_demo_without_assets_says_what_is_missing(tmp_path, capsys):
    assert main(["demo", "--assets", str(tmp_path / "none"), "--out", str(tmp_path / "demo")]) == 2
    err = capsys.readouterr().err
    assert "manifest.json does not exist" in err and "dsr demo --retrain" in err and "Traceback" not in err


def test_retrain_steps_fill_the_student_command_from_the_manifest_template(tmp_path):
    from dsr.cli import build_parser
    from dsr.retrain import retrain_steps

    steps = retrain_steps(tmp_path, ["bowl"], "tiny", seed=3,
                          students={"bowl": "dsr student train --teacher {teacher} --out {out} --seed {seed}"})
    stages = [s.stage for s in steps]
    assert stages == ["data", "data", "prior", "bank", "teacher", "student"]
    assert steps[-1].argv == ["student", "train", "--teacher", str(tmp_path / "rl" / "bowl"), "--out",
                              str(tmp_path / "student" / "bowl"), "--seed", "3"]
    parser = build_parser()
    for s in steps[:-1]:  # the project's own commands parse as written (the student's is not part of this tree)
        parser.parse_args(s.argv)


def test_retrain_takes_a_task_s_own_teacher_profile_where_the_pipeline_profile_names_one(tmp_path):
    from dsr.retrain import PROFILES, retrain_steps

    steps = retrain_steps(tmp_path, ["watering_can", "hammer"], "cpu", students={})
    profiles = {s.task: s.argv[s.argv.index("--profile") + 1] for s in steps if s.stage == "teacher"}
    assert profiles == {"watering_can": PROFILES["cpu"]["teacher_per_task"]["watering_can"],
                        "hammer": PROFILES["cpu"]["teacher"]}
    assert profiles["watering_can"] != profiles["hammer"]


def test_reproduce_training_plan_parses():
    from dsr.cli import build_parser
    from dsr.reproduce import ReproduceConfig, training_plan

    plan = training_plan(ReproduceConfig(profile="tiny", runs="R"), ["hammer"])
    parser = build_parser()
    for step, _ in plan:
        parser.parse_args(step.argv)
    names = [str(p) for _, p in plan]
    for n in ("R/rl/hammer_task_residual_ditfull", "R/rl/hammer_task_residual_no_contact", "R/rl/hammer_joint_absolute"):
        assert n in names


def _stage_call_recorder(monkeypatch, targets) -> list:
    """Replaces each stage function ``module:name`` by one recording (target, its bound arguments without log)."""
    import importlib
    import inspect

    calls = []
    for target in targets:
        module, _, name = target.partition(":")
        mod = importlib.import_module(module)
        sig = inspect.signature(getattr(mod, name))

        def record(*args, _target=target, _sig=sig, **kwargs):
            bound = _sig.bind(*args, **kwargs)
            bound.apply_defaults()
            calls.append((_target, {k: v for k, v in bound.arguments.items() if k != "log"}))

        monkeypatch.setattr(mod, name, record)
    return calls


def test_pipeline_steps_call_what_their_recorded_command_lines_call(tmp_path, monkeypatch):
    """Each step of `dsr demo --retrain` and `dsr reproduce --train` calls the stage function that the CLI
    handler of its recorded command calls, with the same arguments: the manifest's command lines reproduce the
    runs."""
    from dsr.reproduce import ReproduceConfig, training_plan
    from dsr.retrain import retrain_steps

    student = "dsr rl distill --teacher {teacher} --profile {profile} --threads 1 --iterations 100 --out {out}"
    steps = retrain_steps(tmp_path / "R", ["bowl"], "tiny", seed=3, progress=False, students={"bowl": student})
    steps += [s for s, _ in training_plan(ReproduceConfig(profile="tiny", runs=str(tmp_path / "P"), progress=False),
                                          ["hammer"])]
    assert {s.stage for s in steps} == {"data", "prior", "bank", "teacher", "student"}
    calls = _stage_call_recorder(monkeypatch, {s.target for s in steps if s.stage != "student"}
                                 | {"dsr.student.distill:distill_student"})
    for s in steps:
        assert main(s.argv) == 0, s.command
        (cli_target, cli_args), = calls
        calls.clear()
        s.run(log=lambda *_: None)
        (target, args), = calls
        calls.clear()
        assert target == cli_target and args == cli_args, s.command


def test_a_student_command_may_fine_tune_the_teacher_before_it_distills(tmp_path, monkeypatch):
    """A student template may chain `dsr rl train` runs (a randomized fine-tune of the new teacher) before its
    `dsr rl distill`: each part calls what its command line calls, and every part is parsed before any runs."""
    import shlex

    from dsr.retrain import retrain_steps

    R = tmp_path / "R"
    chain = ("dsr rl train --task bowl --profile tiny --init-from {teacher} --bank {bank} --seed {seed} "
             "--out {root}/rl/bowl_ft && dsr rl distill --teacher {root}/rl/bowl_ft --profile {profile} --out {out}")
    step = retrain_steps(R, ["bowl"], "tiny", seed=3, progress=False, students={"bowl": chain})[-1]
    assert step.stage == "student" and step.produces["path"] == str(R / "student" / "bowl")
    assert step.command == chain.format(teacher=R / "rl" / "bowl", bank=R / "banks" / "bowl.npz", seed=3, root=R,
                                        profile="tiny", out=R / "student" / "bowl")
    calls = _stage_call_recorder(monkeypatch, {"dsr.rl.train:train_teacher", "dsr.student.distill:distill_student"})
    step.run(log=lambda *_: None)
    ran = list(calls)
    assert [t for t, _ in ran] == ["dsr.rl.train:train_teacher", "dsr.student.distill:distill_student"]
    assert ran[0][1]["init_from"] == str(R / "rl" / "bowl") and ran[1][1]["teacher"] == [str(R / "rl" / "bowl_ft")]
    for part, recorded in zip(step.command.split(" && "), ran):
        calls.clear()
        assert main(shlex.split(part)[1:]) == 0
        assert calls == [recorded], part
    calls.clear()
    bad = retrain_steps(R, ["bowl"], "tiny", students={"bowl": chain.replace("--seed {seed}", "--colour red")})[-1]
    with pytest.raises(ValueError, match="dsr rl train: unrecognized arguments: --colour red"):
        bad.run(log=lambda *_: None)
    bad = retrain_steps(R, ["bowl"], "tiny", students={"bowl": chain + " && dsr rl eval {out}"})[-1]
    with pytest.raises(ValueError, match="not a `dsr rl distill` command, or a chain of `dsr rl train` commands"):
        bad.run(log=lambda *_: None)
    assert calls == []  # nothing ran: every part is checked first


def test_the_shipped_student_commands_parse_as_retrain_runs_them(tmp_path):
    from dsr.data.demos import TASK_NAMES
    from dsr.retrain import retrain_steps, split_chain
    from dsr.rl.commands import train_options
    from dsr.student.commands import distill_options

    steps = [s for s in retrain_steps(tmp_path, list(TASK_NAMES), "cpu") if s.stage == "student"]
    assert sorted(s.task for s in steps) == sorted(TASK_NAMES)
    for step in steps:
        *fine_tunes, distill = split_chain(step.argv)
        assert distill[:2] == ["rl", "distill"] and distill_options(distill[2:])["teacher"]
        for part in fine_tunes:
            assert part[:2] == ["rl", "train"] and train_options(part[2:]).init_from == str(tmp_path / "rl" / step.task)


def test_retrain_student_step_runs_only_distill_commands(tmp_path):
    from dsr.retrain import retrain_steps

    steps = retrain_steps(tmp_path, ["bowl"], "tiny", students={"bowl": "dsr student train --teacher {teacher}"})
    with pytest.raises(ValueError, match=r"`dsr student train --teacher .*` is not a `dsr rl distill` command"):
        steps[-1].run(log=lambda *_: None)
    steps = retrain_steps(tmp_path, ["bowl"], "tiny",
                          students={"bowl": "dsr rl distill --teacher {teacher} --colour red"})
    with pytest.raises(ValueError, match="dsr rl distill: unrecognized arguments: --colour red"):
        steps[-1].run(log=lambda *_: None)


@pytest.fixture(scope="module")
def tiny_shipped(tmp_path_factory):
    """`dsr demo --retrain --profile tiny` for bowl: data, prior, bank, teacher, shipped into a temporary assets
    folder (a text encoder whose cache holds random unit vectors: no model load)."""
    from dsr.tasks import TASKS
    from dsr.prior import text

    root = tmp_path_factory.mktemp("tiny")
    enc = text.TextEncoder(cache_dir=root / "textcache")
    rng = np.random.default_rng(0)
    for spec in TASKS.values():
        e = rng.normal(size=384).astype(np.float32)
        p = enc._disk_path(spec.text)
        p.parent.mkdir(parents=True, exist_ok=True)
        np.save(p, e / np.linalg.norm(e))
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(text, "_DEFAULT", enc)
        rc = main(["demo", "--retrain", "--retrain-only", "--profile", "tiny", "--tasks", "bowl", "--retrain-out",
                   str(root / "runs"), "--assets", str(root / "assets"), "--no-progress"])
    assert rc == 0
    return root


def test_retrain_ships_stripped_checkpoints_with_their_commands(tiny_shipped):
    m = load_manifest(tiny_shipped / "assets")
    kinds = sorted((e.kind, e.task) for e in m.files)
    assert kinds == [("prior", None), ("teacher", "bowl")]
    teacher = m.entries("teacher", "bowl")[0]
    assert teacher.command.startswith("dsr rl train --task bowl") and teacher.profile == "tiny"
    assert m.entries("prior")[0].command.startswith("dsr prior train")
    ck = torch.load(tiny_shipped / "assets" / teacher.file, map_location="cpu", weights_only=False)
    assert "optimizer_state_dict" not in ck and "critic_state_dict" not in ck and "actor_state_dict" in ck
    src = torch.load(teacher.source, map_location="cpu", weights_only=False)
    assert "optimizer_state_dict" in src
    assert m.total_bytes == sum((tiny_shipped / "assets" / e.file).stat().st_size for e in m.files) < 50 * 2**20
    assert (tiny_shipped / "assets" / teacher.file).stat().st_size < Path(teacher.source).stat().st_size
    # the size limit refuses and leaves the manifest as it was
    from dsr.assets import ship_checkpoints

    before = (tiny_shipped / "assets" / "manifest.json").read_text()
    files_before = sorted(p.name for p in (tiny_shipped / "assets").iterdir())
    with pytest.raises(ValueError, match="over the"):
        ship_checkpoints([{"kind": "teacher", "source": teacher.source, "task": "book"}], tiny_shipped / "assets",
                         max_total_bytes=1000, log=lambda *_: None)
    assert (tiny_shipped / "assets" / "manifest.json").read_text() == before
    # a bad second spec: the first one's staged file is removed too, nothing is shipped
    with pytest.raises(FileNotFoundError, match="no such checkpoint"):
        ship_checkpoints([{"kind": "teacher", "source": teacher.source, "task": "book"},
                          {"kind": "teacher", "source": str(tiny_shipped / "missing.pt"), "task": "hammer"}],
                         tiny_shipped / "assets", log=lambda *_: None)
    assert (tiny_shipped / "assets" / "manifest.json").read_text() == before
    assert sorted(p.name for p in (tiny_shipped / "assets").iterdir()) == files_before


def test_shipping_drops_the_paths_of_the_training_machine(tmp_path):
    """A fine-tune's init_checkpoint and its references folder exist only where it was trained: the shipped
    checkpoint loads without them and records them in dsr_shipped_from."""
    from dsr.assets import strip_checkpoint
    from dsr.rl.config import load_rl_config, rl_config_from_dict, rl_config_to_dict
    from dsr.rl.train import train

    data = tmp_path / "data"
    assert main(["data", "demos", "--out", str(data), "--task", "bowl"]) == 0
    first = train(load_rl_config("tiny", task="bowl", num_envs=2, iterations=1), tmp_path / "a", progress=False)
    cfg = load_rl_config("tiny", task="bowl", num_envs=2, iterations=1, init_checkpoint=str(first),
                         references={"source": "data", "data": str(data / "demos")})
    tuned = train(cfg, tmp_path / "b", progress=False)
    first.unlink()
    src = torch.load(tuned, map_location="cpu", weights_only=False)
    with pytest.raises(ValueError, match="init_checkpoint"):
        rl_config_from_dict(src["dsr_config"])
    ck = torch.load(strip_checkpoint(tuned, tmp_path / "shipped.pt", "teacher"), map_location="cpu",
                    weights_only=False)
    shipped = rl_config_from_dict(ck["dsr_config"])
    assert shipped.init_checkpoint == "" and shipped.references.data == "" and shipped.references.source == "data"
    assert ck["dsr_shipped_from"] == {"dsr_config.init_checkpoint": str(first),
                                      "dsr_config.references.data": str(data / "demos")}
    want = rl_config_to_dict(rl_config_from_dict({**src["dsr_config"], "init_checkpoint": "",
                                                  "references": {**src["dsr_config"]["references"], "data": ""}}))
    assert rl_config_to_dict(shipped) == want  # nothing else changed


def test_demo_on_tiny_assets_writes_table_plots_config_and_video_or_reason(tiny_shipped, tmp_path, capsys):
    out = tmp_path / "demo"
    rc = main(["demo", "--assets", str(tiny_shipped / "assets"), "--out", str(out), "--tasks", "bowl", "hammer",
               "--num-envs", "2", "--max-episode-steps", "6", "--no-progress"])
    assert rc == 0
    text = capsys.readouterr().out
    assert re.search(r"bowl\s+kinematic retargeting\s+\d+\.\d%", text)
    assert re.search(r"bowl\s+DexSynRefine teacher \(task_residual\)\s+\d+\.\d%", text)
    assert re.search(r"hammer\s+DexSynRefine .*no shipped policy for this task: kinematic retargeting only", text)
    for stage in ("[assets]", "[references]", "[plots]", "[kinematic retargeting]", "[policy]", "[videos]"):
        assert stage in text
    res = json.loads((out / "results.json").read_text())
    methods = sorted((r["task"], r["method"]) for r in res["results"])
    assert methods == [("bowl", "kinematic_retargeting"), ("bowl", "task_residual"),
                       ("hammer", "kinematic_retargeting")]
    assert all(r["episodes"] == 2 for r in res["results"])
    assert res["tasks_without_policy"] == ["hammer"]
    for p in ("plots/references_bowl.png", "plots/references_hammer.png", "plots/reference_jerk.png", "config.yaml",
              "timings.json", "results.md", "references/bowl.npz"):
        assert (out / p).is_file(), p
    assert (out / "plots" / "reference_jerk.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    timings = json.loads((out / "timings.json").read_text())
    assert set(timings["stages_s"]) >= {"assets", "references", "plots", "kinematic retargeting", "policy", "videos"}
    import yaml

    cfg = yaml.safe_load((out / "config.yaml").read_text())
    assert cfg["demo"]["num_envs"] == 2 and cfg["assets"]["policies"]["bowl"]["kind"] == "teacher"
    assert cfg["evaluated_rl_configs"]["bowl"]["teacher"]["references"]["bank"] == str(out / "references" / "bowl.npz")
    for method in ("teacher", "kinematic_retargeting"):  # randomization off by default, for both methods
        assert cfg["evaluated_rl_configs"]["bowl"][method]["sim"]["randomization"]["enabled"] is False
    if res["videos"]:
        import av

        for task in ("bowl", "hammer"):
            v = out / "videos" / f"{task}.mp4"
            assert v.is_file()
            with av.open(str(v)) as c:
                frames = [f.to_ndarray(format="rgb24") for f in c.decode(video=0)]
            assert len(frames) == 5  # 6-step episodes, the resetting last step not shown
            h, w = frames[0].shape[:2]
            assert w == 2 * 320 - (2 * 320) % 2 and h == 240
            left, right = frames[-1][:, : w // 2].astype(float), frames[-1][:, w // 2:].astype(float)
            assert left.std() > 5 and right.std() > 5  # both halves show a scene, not a blank frame
        assert "MUJOCO_GL=" in res["video_note"]
    else:
        assert res["video_note"].startswith("no video: no offscreen OpenGL context works")
        pytest.skip(f"rendering unavailable: {res['video_note']}")


def test_demo_randomization_on_applies_to_both_methods(tiny_shipped, tmp_path):
    import yaml

    out = tmp_path / "demo_rand"
    assert main(["demo", "--assets", str(tiny_shipped / "assets"), "--out", str(out), "--tasks", "bowl",
                 "--num-envs", "2", "--max-episode-steps", "4", "--no-video", "--no-progress",
                 "--randomization", "on"]) == 0
    cfg = yaml.safe_load((out / "config.yaml").read_text())
    assert cfg["demo"]["randomization"] == "on"
    for method in ("teacher", "kinematic_retargeting"):
        assert cfg["evaluated_rl_configs"]["bowl"][method]["sim"]["randomization"]["enabled"] is True
    with pytest.raises(ValueError, match="randomization: expected off or on"):
        from dsr.demo import run_demo

        run_demo(out=str(tmp_path / "x"), randomization="sometimes")


def _md_row(md: str, section: str, first_cell: str) -> list:
    body = md.split(f"## {section}", 1)[1].split("\n## ", 1)[0]
    for line in body.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if cells and cells[0] == first_cell:
            return cells
    raise AssertionError(f"no row {first_cell!r} in section {section!r}")


def test_reproduce_on_tiny_runs_writes_the_json_numbers(tiny_shipped, tmp_path, capsys):
    out = tmp_path / "docs" / "results.md"
    assert main(["reproduce", "--profile", "tiny", "--runs", str(tiny_shipped / "runs"), "--tasks", "bowl",
                 "--out", str(out), "--no-progress"]) == 0
    md, res = out.read_text(), json.loads(out.with_suffix(".json").read_text())
    assert "do not edit by hand" in md and res["meta"]["command"] in md
    # Table 1 (left): only HOI-MMFP was trained
    r = res["table1_left"]["mmfp"]
    row = _md_row(md, "Table 1 (left)", "HOI-MMFP")
    assert row[1] == f"{r['pos_mean']:.4f} +/- {r['pos_std']:.4f}" and row[2] == f"{r['rot_mean']:.2f} +/- {r['rot_std']:.2f}"
    assert row[3] == "0.0150 +/- 0.0100"  # the paper's, from configs/paper/results.yaml
    assert _md_row(md, "Table 1 (left)", "TC-VAE")[1] == "-"
    j = res["jerk"]["mmfp"]
    assert _md_row(md, "Wrist jerk", "HOI-MMFP")[1] == f"{j['trans_rms']:.1f} +/- {j['trans_rms_std']:.1f}"
    # Table 2: kinematic retargeting and the task-space residual teacher on bowl, on the same bank
    t2 = {r["method"]: r for r in res["table2"]}
    assert set(t2) == {"kinematic_retargeting", "task_residual"}
    for method, name, paper_sr in (("kinematic_retargeting", "Kinematic retargeting", "2.2"),
                                   ("task_residual", "Task-space residual (ours)", "94.8")):
        cells, e = _md_row(md, "Table 2", name), t2[method]
        assert cells[1] == f"{100 * e['sr']:.1f} / {paper_sr}"
        assert cells[2].split(" / ")[0] == f"{e['ote_m']:.3f}" and cells[3].split(" / ")[0] == f"{e['ooe_deg']:.1f}"
    assert _md_row(md, "Table 2", "Joint-space absolute")[1] == "- / 89.0"
    # Table 3: no student runs is said, not hidden; the hammer cells are empty
    assert any("no student runs" in n for n in res["notes"]) and "no student runs" in md
    assert _md_row(md, "Table 3", "student")[2].startswith("- / ")
    assert any(p.endswith("prior_fig3_trajectories.png") for p in res["plots"])
    assert "dsr rl eval" in md and "dsr prior eval" in md
    # the summary of the runs: kinematic retargeting and the task-space residual teacher; no student run
    assert res["summary"]["source"] == "runs"
    assert _md_row(md, "Summary", "bowl")[1:4] == [f"{100 * t2['kinematic_retargeting']['sr']:.1f}",
                                                   f"{100 * t2['task_residual']['sr']:.1f}", "-"]
    assert any(p.endswith("time_to_success_bowl.png") for p in res["plots"])


def test_a_profile_whose_teacher_needs_cuda_is_refused_before_any_stage_runs(tmp_path, monkeypatch):
    import torch

    from dsr.retrain import check_teacher_device, retrain

    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    check_teacher_device("cpu_nodr", "cpu")
    check_teacher_device("tiny", "tiny")
    with pytest.raises(ValueError, match=r"--profile paper: its teacher profile .*paper\.yaml trains on cuda "
                                         r"\(8192 environments\) and this machine has no CUDA device"):
        retrain(tmp_path / "R", ["bowl"], "paper", assets_root=tmp_path / "assets", students={}, ship=False)
    assert not (tmp_path / "R").exists()


README_WITH_BLOCK = ("# x\n\n## Results\n\nProse the block leaves alone.\n\n<!-- results:begin -->\n(run the command "
                     "above)\n<!-- results:end -->\n\n## Limitations\n")


@pytest.fixture(scope="module")
def tiny_assets_with_student(tiny_shipped, tmp_path_factory):
    """The tiny assets (prior, bowl teacher) with a bowl student distilled from that teacher and shipped too."""
    import shutil

    from dsr.assets import ship_checkpoints
    from dsr.student.distill import distill_student

    root = tmp_path_factory.mktemp("assets_student")
    shutil.copytree(tiny_shipped / "assets", root / "assets")
    ck = distill_student(tiny_shipped / "runs" / "rl" / "bowl", profile="tiny", out=root / "student", iterations=1,
                         num_envs=2, progress=False, log=lambda *_: None)
    ship_checkpoints([{"kind": "student", "source": str(ck), "task": "bowl", "method": "task_residual",
                       "profile": "tiny"}], root / "assets", log=lambda *_: None)
    # a baseline of Table 2: another action representation on the same bank, shipped by the script
    import importlib.util

    bank, run = tiny_shipped / "runs" / "banks" / "bowl.npz", root / "joint_absolute"
    train = ["rl", "train", "--task", "bowl", "--action", "joint_absolute", "--profile", "tiny", "--bank", str(bank),
             "--iterations", "1", "--out", str(run), "--no-progress"]
    assert main(train) == 0
    spec = importlib.util.spec_from_file_location("ship_checkpoints", Path(__file__).parents[1] / "scripts" /
                                                  "ship_checkpoints.py")
    script = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(script)
    assert script.main(["--baseline", f"bowl={run}", "--baseline-command", "bowl=dsr " + " ".join(train),
                        "--profile", "tiny", "--assets", str(root / "assets")]) == 0
    return root / "assets"


def test_reproduce_assets_evaluates_the_shipped_checkpoints_on_fresh_references(tiny_assets_with_student, tmp_path,
                                                                                monkeypatch):
    import yaml

    from dsr.evaluation import harness
    from dsr.paths import config_dir
    from dsr.reproduce import read_readme_block, readme_block

    calls = []
    real = harness.evaluate

    def spy(*args, **kwargs):
        calls.append(kwargs)
        return real(*args, **kwargs)

    monkeypatch.setattr(harness, "evaluate", spy)
    out, work, readme = tmp_path / "docs" / "results.md", tmp_path / "work", tmp_path / "README.md"
    readme.write_text(README_WITH_BLOCK)
    argv = ["reproduce", "--assets", str(tiny_assets_with_student), "--profile", "tiny", "--tasks", "bowl", "hammer",
            "--runs", str(work), "--out", str(out), "--readme", str(readme), "--no-progress"]
    assert main(argv) == 0
    md, res = out.read_text(), json.loads(out.with_suffix(".json").read_text())
    assert res["meta"]["mode"] == "assets" and res["meta"]["command"].startswith("dsr reproduce")
    assert "--assets " + str(tiny_assets_with_student) in res["meta"]["command"]
    # a fresh bank per task from the shipped prior: seed --seed + 1, one reference per episode, under --runs
    a = res["meta"]["assets"]
    assert a["bank_seed"] == 1 and a["bank_size"] == 2 and a["shipped"] == {
        "bowl": {"teacher": "teacher_bowl.pt", "student": "student_bowl.pt",
                 "baselines": ["baseline_bowl_joint_absolute.pt"]},
        "hammer": {}}
    banks = {t: Path(b) for t, b in a["banks"].items()}
    assert all(b.is_file() and b.parent == work / "reproduce" / "banks" for b in banks.values())
    with np.load(banks["bowl"]) as z:
        assert int(z["seed"]) == 1 and z["o0"].shape == (2, 9)
    # kinematic retargeting, the shipped teacher and the shipped student on the same references, randomization off
    bowl = [c for c in calls if c["references"]["bank"] == str(banks["bowl"])]
    assert len(bowl) == 4 and all(c["sim"]["randomization"]["enabled"] is False for c in calls)
    assert sorted(Path(c["checkpoint"]).name for c in bowl if c.get("checkpoint")) == [
        "baseline_bowl_joint_absolute.pt", "student_bowl.pt", "teacher_bowl.pt"]
    s = res["summary"]["tasks"]
    assert res["summary"]["source"] == "assets"
    assert s["hammer"]["teacher"] is None and s["hammer"]["student"] is None and s["hammer"]["kinematic_retargeting"]
    for kind in ("kinematic_retargeting", "teacher", "student"):
        assert s["bowl"][kind]["episodes"] == 2
    row = _md_row(md, "Summary", "bowl")
    assert row[1:4] == [f"{100 * s['bowl'][k]['sr']:.1f}" for k in ("kinematic_retargeting", "teacher", "student")]
    assert row[4:] == ["94.8", "2.2", "2"]  # the paper's task-space residual and kinematic retargeting SR
    assert _md_row(md, "Summary", "hammer")[2:4] == ["-", "-"] and _md_row(md, "Summary", "book")[1] == "-"
    assert any("no shipped teacher for hammer" in n for n in res["notes"]) and "no shipped teacher for hammer" in md
    # the other tables keep their layouts: the shipped teacher in Table 2 and Table 3, the student in Table 3
    assert {(r["task"], r["method"]) for r in res["table2"]} == {("bowl", "kinematic_retargeting"),
                                                                 ("bowl", "task_residual"),
                                                                 ("bowl", "joint_absolute"),
                                                                 ("hammer", "kinematic_retargeting")}
    assert set(res["table3"]["student"]["full"]) == {"bowl"} and set(res["table1_left"]) == {"mmfp"}
    baseline = next(r for r in res["table2"] if r["method"] == "joint_absolute")
    assert _md_row(md, "Table 2", "Joint-space absolute")[1] == f"{100 * baseline['sr']:.1f} / 89.0"  # bowl SR
    assert _md_row(md, "Table 2", "Joint-space residual")[1] == "- / 7.1"
    missing = next(n for n in res["notes"] if n.startswith("Table 2: no shipped policy for"))
    assert "joint_residual on bowl" in missing and "joint_absolute on bowl" not in missing
    assert "task_residual on hammer" in missing
    assert any(p.endswith("time_to_success_bowl.png") for p in res["plots"])  # the teacher's run folder is here
    # the README block: the summary table from the json, the text around it untouched
    paper = yaml.safe_load(config_dir("paper", "results.yaml").read_text())
    text = readme.read_text()
    assert read_readme_block(readme) == readme_block(res, paper).strip("\n")
    assert text.startswith("# x\n\n## Results\n\nProse the block leaves alone.\n\n<!-- results:begin -->\n")
    assert text.endswith("<!-- results:end -->\n\n## Limitations\n") and "(run the command above)" not in text
    assert res["meta"]["command"] in text and "| bowl | " in text
    # a second run takes the cached references
    mtime = banks["bowl"].stat().st_mtime_ns
    assert main(argv) == 0 and banks["bowl"].stat().st_mtime_ns == mtime


def test_reproduce_assets_refuses_run_folders_and_a_readme_without_markers(tiny_assets_with_student, tmp_path):
    out = tmp_path / "results.md"
    base = ["reproduce", "--assets", str(tiny_assets_with_student), "--profile", "tiny", "--out", str(out),
            "--no-progress"]
    with pytest.raises(ValueError, match="--assets evaluates the shipped checkpoints; --train, --rl-runs name run"):
        main(base + ["--train", "--rl-runs", str(tmp_path)])
    readme = tmp_path / "README.md"
    readme.write_text("# x\n\n## Results\n\nno block here\n")
    with pytest.raises(ValueError, match=r"README\.md: no results block: expected the marker lines "
                                         r"<!-- results:begin --> and <!-- results:end -->"):
        main(base + ["--readme", str(readme)])
    assert not out.exists() and not out.with_suffix(".json").exists()  # refused before any evaluation
    with pytest.raises(FileNotFoundError, match="manifest.json does not exist"):
        main(["reproduce", "--assets", str(tmp_path / "none"), "--profile", "tiny", "--out", str(out)])
    # `dsr prior eval` of one checkpoint file (what --assets runs for Table 1): its own method, an --out given
    from dsr.prior.report import run_evaluation

    prior = tiny_assets_with_student / "prior_mmfp.pt"
    with pytest.raises(ValueError, match="out: give the output folder"):
        run_evaluation(prior)
    with pytest.raises(ValueError, match="a mmfp checkpoint, not one of the methods"):
        run_evaluation(prior, tmp_path / "ev", methods=["tcvae"])


def test_ship_script_pairs_each_baseline_with_its_own_command(tmp_path, capsys):
    import importlib.util

    spec = importlib.util.spec_from_file_location("ship_checkpoints", Path(__file__).parents[1] / "scripts" /
                                                  "ship_checkpoints.py")
    script = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(script)
    base = ["--assets", str(tmp_path / "assets")]
    with pytest.raises(SystemExit):
        script.main(base + ["--baseline", "bowl=a", "--baseline", "hammer=b", "--baseline-command", "bowl=dsr x"])
    assert "expected one per --baseline (2), got 1" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        script.main(base + ["--baseline", "bowl=a", "--baseline-command", "hammer=dsr x"])
    assert "its task 'hammer' is not its --baseline's 'bowl'" in capsys.readouterr().err
    with pytest.raises(SystemExit, match="--baseline: expected TASK=VALUE"):
        script.main(base + ["--baseline", "bowl"])
    assert not (tmp_path / "assets").exists()
