"""``dsr deploy export`` -> ``dsr deploy sim --policy DIR/student.onnx``: the chain on the shipped bowl student
(dsr.assets), export.json, parity of the exported models with the torch student on fresh runtime inputs, the
runtime running them, and the bad-input errors of both commands."""
from __future__ import annotations

import contextlib
import io
import json
import logging
import shutil
import sys

import numpy as np
import pytest
import torch

from dsr.assets import find, sha256_file
from dsr.cli import main
from dsr.deploy.policy import EXPORT_FILES, EXPORT_MANIFEST, STUDENT_DIM, load_deployable


@pytest.fixture(scope="module")
def student():
    return find("student", "bowl")


@pytest.fixture(scope="module")
def exported(student, tmp_path_factory):
    """The shipped student in a run folder (as model_12.pt beside an older model_3.pt), exported with the CLI."""
    pytest.importorskip("onnxruntime")
    pytest.importorskip("onnx")
    root = tmp_path_factory.mktemp("export")
    run = root / "run"
    run.mkdir()
    (run / "model_3.pt").write_bytes(b"not the last checkpoint")
    shutil.copy(student, run / "model_12.pt")
    out = root / "out"
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        assert main(["deploy", "export", str(run), "--out", str(out)]) == 0
    return run, out, buf.getvalue()


def _obs(x):
    return {"p_hand": x[:44], "p_arm": x[44:67], "tau_hat": x[67:113], "H_full": x[113:].reshape(30, 67),
            "object_pose": np.r_[0.5, 0.0, 0.05, 1.0, 0.0, 0.0, 0.0]}


def test_export_writes_both_models_and_export_json(exported, student):
    run, out, printed = exported
    assert sorted(p.name for p in out.iterdir()) == sorted([EXPORT_MANIFEST, *EXPORT_FILES.values()])  # no temp file
    meta = json.loads((out / EXPORT_MANIFEST).read_text())
    assert meta["format"] == "dsr-deploy-export" and meta["version"] == 1 and meta["kind"] == "student"
    assert meta["source"]["checkpoint"] == str((run / "model_12.pt").resolve())  # the run's last checkpoint
    shipped_iteration = int(torch.load(student, map_location="cpu", weights_only=False)["iter"])
    assert meta["source"]["sha256"] == sha256_file(student) and meta["source"]["iteration"] == shipped_iteration
    assert (meta["task"], meta["action"], meta["ablation"]) == ("bowl", "task_residual", "full")
    assert meta["action_config"]["representation"] == "task_residual" and meta["policy_dt"] == 0.05
    assert meta["input"]["shape"] == ["batch", STUDENT_DIM] and meta["output"]["shape"] == ["batch", 18]
    assert meta["opset"] == 17 and meta["parity"]["inputs"] == 64 and meta["parity"]["atol"] == 1e-5
    for fmt, name in EXPORT_FILES.items():
        assert meta["files"][fmt]["file"] == name and meta["files"][fmt]["sha256"] == sha256_file(out / name)
        assert 0 <= meta["parity"]["max_abs_error"][fmt] <= 1e-5
    for step in ("[1/4]", "[2/4]", "[3/4]", "[4/4] parity onnx", "[4/4] parity torchscript", "wrote"):
        assert step in printed


def test_exported_models_match_the_torch_student_on_new_inputs(exported, student):
    from dsr.deploy.export import load_student_checkpoint, record_runtime_inputs
    from dsr.deploy.policy import TorchPolicy

    _, out, _ = exported
    module, info = load_student_checkpoint(student)
    x = record_runtime_inputs("bowl", 12, seed=5)  # other inputs than the export's parity check (seed 0)
    with torch.no_grad():
        ref = module(torch.as_tensor(x)).numpy()
    assert np.abs(ref).max() > 0.1  # a real policy, not a constant
    for name in EXPORT_FILES.values():
        pol, pinfo = load_deployable(str(out / name))
        assert pinfo["task"] == "bowl" and pinfo["num_actions"] == 18
        got = np.stack([pol.act(_obs(row)) for row in x])
        np.testing.assert_allclose(got, ref, atol=1e-5, rtol=0)
    torch_pol = TorchPolicy(module)
    np.testing.assert_allclose(torch_pol.act(_obs(x[0])), ref[0], atol=1e-6, rtol=0)


@pytest.mark.parametrize("name", list(EXPORT_FILES.values()))
def test_deploy_sim_runs_the_exported_student(exported, name, tmp_path, capsys):
    _, out, _ = exported
    logging.getLogger("dsr.deploy").setLevel(logging.ERROR)
    summary = tmp_path / "sim.json"
    # no --task: the exported student brings its own
    assert main(["deploy", "sim", "--policy", str(out / name), "--episodes", "1", "--max-steps", "4", "--out",
                 str(summary), "--quiet"]) == 0
    d = json.loads(summary.read_text())
    assert d["task"] == "bowl" and d["episodes"] == 1 and 0.0 <= d["success_rate"] <= 1.0
    ep = d["episodes_detail"][0]
    assert ep["steps"] == 4 and ep["rejected"] == 0 and d["limit_hits"]["limit_violation"] == 0
    assert d["policy_info"]["task"] == "bowl" and d["policy_info"]["manifest"] == str(out / EXPORT_MANIFEST)
    assert "SR" in capsys.readouterr().out


def test_a_failed_parity_check_leaves_the_folder_as_it_was(student, tmp_path, monkeypatch):
    from dsr.deploy import export

    real = export.parity_check
    monkeypatch.setattr(export, "parity_check", lambda *a: {k: v + 1e-3 for k, v in real(*a).items()})
    out = tmp_path / "out"
    out.mkdir()
    (out / EXPORT_MANIFEST).write_text("previous")
    lines = []
    with pytest.raises(ValueError, match=r"torchscript 0.001.* exceeds --atol 1e-05; nothing was written"):
        export.export_student(student, out, formats=("torchscript",), num_inputs=4, log=lines.append)
    assert [p.name for p in out.iterdir()] == [EXPORT_MANIFEST] and (out / EXPORT_MANIFEST).read_text() == "previous"
    assert any("FAILED" in line for line in lines)


def test_export_refuses_what_is_not_a_student(student, tmp_path):
    from dsr.deploy.export import export_student

    def export(src, **kw):
        return export_student(src, tmp_path / "out", formats=("torchscript",), log=lambda s: None, **kw)

    with pytest.raises(ValueError, match=r"teacher checkpoint .* privileged observations \['e', 'b', 'f'\].*"
                                         r"expected a student checkpoint"):
        export(find("teacher", "bowl"))
    torch.save({"format": "dsr-prior-checkpoint", "version": 1}, tmp_path / "prior.pt")
    with pytest.raises(ValueError, match="a prior checkpoint.*expected a student checkpoint"):
        export(tmp_path / "prior.pt")
    torch.save({"weights": 1}, tmp_path / "other.pt")
    with pytest.raises(ValueError, match=r"keys \['weights'\].*expected a student checkpoint"):
        export(tmp_path / "other.pt")
    (tmp_path / "junk.pt").write_bytes(b"junk")
    with pytest.raises(ValueError, match="not a torch checkpoint"):
        export(tmp_path / "junk.pt")
    torch.jit.save(torch.jit.script(torch.nn.Linear(2, 2)), str(tmp_path / "model.ts"))
    with pytest.raises(ValueError, match="exported TorchScript model, not a checkpoint"):
        export(tmp_path / "model.ts")
    (tmp_path / "empty_run").mkdir()
    with pytest.raises(FileNotFoundError, match="without model_"):
        export(tmp_path / "empty_run")
    with pytest.raises(FileNotFoundError, match="no such file"):
        export(tmp_path / "missing.pt")
    with pytest.raises(ValueError, match="RUN_OR_CHECKPOINT"):
        export(None)
    with pytest.raises(ValueError, match="student of task 'bowl'"):
        export(student, task="hammer")
    with pytest.raises(ValueError, match="--format"):
        export_student(student, tmp_path / "out", formats=("tflite",))
    with pytest.raises(ValueError, match="--atol"):
        export_student(student, tmp_path / "out", atol=0.0)
    assert not (tmp_path / "out").exists()


def test_without_onnx_the_error_names_the_extra_and_torchscript_still_exports(student, tmp_path, monkeypatch, capsys):
    from dsr.deploy.export import export_student

    monkeypatch.setitem(sys.modules, "onnxruntime", None)  # import onnxruntime -> ImportError
    with pytest.raises(ImportError, match=r'pip install "\.\[deploy\]"'):
        export_student(student, tmp_path / "a", log=lambda s: None)
    monkeypatch.setattr(sys, "argv", ["dsr", "deploy", "export", "--task", "bowl", "--out", str(tmp_path / "a")])
    from dsr.cli import run

    assert run() == 2
    err = capsys.readouterr().err
    assert err.startswith("dsr: error: ONNX export needs onnxruntime") and "--format torchscript" in err
    assert not (tmp_path / "a").exists()
    meta = export_student(None, tmp_path / "b", task="bowl", formats=("torchscript",), num_inputs=8,
                          log=lambda s: None)
    assert list(meta["files"]) == ["torchscript"] and meta["opset"] is None
    assert sorted(p.name for p in (tmp_path / "b").iterdir()) == [EXPORT_MANIFEST, EXPORT_FILES["torchscript"]]
    pol, info = load_deployable(str(tmp_path / "b" / EXPORT_FILES["torchscript"]))
    assert info["task"] == "bowl" and pol.num_actions == 18


def test_deploy_sim_bad_policy_inputs(exported, tmp_path, monkeypatch, capsys):
    from dsr.deploy.commands import deploy_sim

    _, out, _ = exported
    (tmp_path / "policy.bin").write_bytes(b"")
    with pytest.raises(ValueError, match="unknown format '.bin'"):
        load_deployable(str(tmp_path / "policy.bin"))
    with pytest.raises(FileNotFoundError, match="no such file"):
        load_deployable(str(tmp_path / "student.onnx"))
    lone = tmp_path / "lone"
    lone.mkdir()
    shutil.copy(out / "student.onnx", lone / "student.onnx")
    with pytest.raises(FileNotFoundError, match=r"no export\.json beside it.*dsr deploy export"):
        load_deployable(str(lone / "student.onnx"))
    # a manifest that does not match the model beside it
    bad = tmp_path / "bad"
    shutil.copytree(out, bad)
    meta = json.loads((bad / EXPORT_MANIFEST).read_text())
    (bad / EXPORT_MANIFEST).write_text(json.dumps({**meta, "output": {**meta["output"], "shape": ["batch", 17]}}))
    with pytest.raises(ValueError, match="outputs 18 actions.*says 17"):
        load_deployable(str(bad / "student.onnx"))
    with pytest.raises(ValueError, match=r"outputs shape \(1, 18\).*says \(1, 17\)"):
        load_deployable(str(bad / "student.ts"))
    (bad / EXPORT_MANIFEST).write_text(json.dumps({**meta, "input": {**meta["input"], "shape": ["batch", 2000]}}))
    with pytest.raises(ValueError, match="input shape.*2123"):
        load_deployable(str(bad / "student.onnx"))
    shutil.copy(out / EXPORT_MANIFEST, bad / EXPORT_MANIFEST)
    shutil.copy(out / "student.ts", bad / "student.onnx")  # a model replaced after the export
    with pytest.raises(ValueError, match="sha256 differs"):
        load_deployable(str(bad / "student.onnx"))
    with pytest.raises(ValueError, match="--task hammer: the policy .* is a bowl student"):
        deploy_sim("hammer", str(out / "student.onnx"), episodes=1)
    with pytest.raises(ValueError, match="--task: required with --policy zero"):
        deploy_sim(None, "zero", episodes=1)
    # the console entry: one line, no traceback
    monkeypatch.setattr(sys, "argv", ["dsr", "deploy", "sim", "--policy", str(lone / "student.onnx")])
    from dsr.cli import run

    assert run() == 2
    err = capsys.readouterr().err
    assert err.startswith("dsr: error: --policy") and "export.json" in err and "Traceback" not in err
