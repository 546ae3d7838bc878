"""Export (dsr.deploy.export): ONNX and TorchScript of a student-shaped GRU + MLP module (2123 -> 18) match
PyTorch to 1e-5 on inputs recorded from the runtime; the exported policies act like the original; the CLI."""
from __future__ import annotations

import json
import logging

import numpy as np
import pytest
import torch

from dsr.deploy.export import RecordingPolicy, StudentShapedModule, export_policy, parity_check
from dsr.deploy.policy import STUDENT_DIM, TorchPolicy, ZeroResidualPolicy, load_policy
from dsr.deploy.runtime import FixedReference, PolicyRuntime


@pytest.fixture(scope="module")
def recorded_inputs():
    """Student vectors recorded by the runtime: a demo reference, the robot at random configurations."""
    from dsr.data.demos import make_demo
    from dsr.data.features import to_features

    rec = RecordingPolicy(ZeroResidualPolicy())
    rt = PolicyRuntime(rec, FixedReference(to_features(make_demo("bowl", 0.0, seed=1))))
    q = rt.start(np.r_[0.55, 0, 0.03, 1.0, 0, 0, 0])["q"]
    rng = np.random.default_rng(0)
    for _ in range(40):
        qq = q + rng.normal(0, 0.05, 23)
        rt.step(qq[:7], qq[7:], q, np.r_[0.55, 0, 0.03, 1.0, 0, 0, 0])
    x = np.stack(rec.inputs)
    assert x.shape == (40, STUDENT_DIM) and np.all(np.isfinite(x))
    return x


@pytest.fixture(scope="module")
def module():
    torch.manual_seed(0)
    return StudentShapedModule().eval()


def test_student_shaped_module(module, recorded_inputs):
    y = module(torch.as_tensor(recorded_inputs[:4]))
    assert y.shape == (4, 18) and torch.all(y.abs() <= 1)


def test_onnx_and_torchscript_parity(module, recorded_inputs, tmp_path):
    pytest.importorskip("onnxruntime")
    res = export_policy(module, tmp_path, recorded_inputs, atol=1e-5)
    assert res["max_abs_error"]["onnx"] <= 1e-5 and res["max_abs_error"]["torchscript"] <= 1e-5
    # the check can fail: a different module's export does not match this one
    torch.manual_seed(1)
    other = StudentShapedModule().eval()
    err = parity_check(other, recorded_inputs, res["onnx_path"], res["torchscript_path"])
    assert err["onnx"] > 1e-3 and err["torchscript"] > 1e-3
    # the exported policies act like the torch one inside the runtime's interface
    obs = {"p_hand": recorded_inputs[0, :44], "p_arm": recorded_inputs[0, 44:67], "tau_hat": recorded_inputs[0, 67:113],
           "H_full": recorded_inputs[0, 113:].reshape(30, 67), "object_pose": np.r_[0, 0, 0, 1.0, 0, 0, 0]}
    u = TorchPolicy(module).act(obs)
    for path in (res["onnx_path"], res["torchscript_path"]):
        np.testing.assert_allclose(load_policy(path).act(obs), u, atol=1e-5)


def test_torchscript_parity_without_onnxruntime(module, recorded_inputs, tmp_path):
    res = export_policy(module, tmp_path, recorded_inputs, onnx=False)
    assert res["max_abs_error"]["torchscript"] <= 1e-5


def test_load_policy_errors(tmp_path):
    with pytest.raises(FileNotFoundError, match="--policy"):
        load_policy(str(tmp_path / "missing.onnx"))
    (tmp_path / "x.bin").write_bytes(b"")
    with pytest.raises(ValueError, match="format"):
        load_policy(str(tmp_path / "x.bin"))


def test_cli_deploy_sim_short(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    logging.getLogger("dsr.deploy.safety").setLevel(logging.ERROR)
    from dsr.cli import main

    out = tmp_path / "summary.json"
    assert main(["deploy", "sim", "--task", "bowl", "--episodes", "1", "--max-steps", "6", "--out", str(out),
                 "--quiet"]) == 0
    d = json.loads(out.read_text())
    assert d["episodes"] == 1 and d["success_rate"] in (0.0, 1.0) and len(d["success"]) == 1
    assert d["episodes_detail"][0]["steps"] == 6 and d["episodes_detail"][0]["move_to_start_error_rad"] <= 1e-6
    assert d["limit_hits"]["limit_violation"] == 0
    assert "SR" in capsys.readouterr().out
    with pytest.raises(ValueError, match="episodes"):
        main(["deploy", "sim", "--task", "bowl", "--episodes", "0"])
