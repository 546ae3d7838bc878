"""Export a student policy's module to ONNX and TorchScript, with a parity check on recorded inputs.

The module maps the student vector (B, 2123) float32 (dsr.deploy.policy.student_vector) to the action (B, 18).
``parity_check`` runs the exported models (onnxruntime, torch.jit) and the original on the same inputs and
reports the largest absolute difference; ``export_policy`` does all three and raises if it exceeds ``atol``
(1e-5). ``StudentShapedModule`` is a stand-in with the student's shape (GRU encoders of H_full and H_hand, an MLP
actor) until the trained student exists.
"""
from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import torch
from torch import nn

from dsr.io_utils import atomic_path
from dsr.deploy.policy import STUDENT_DIM, DeployablePolicy, student_vector

__all__ = ["StudentShapedModule", "export_onnx", "export_torchscript", "parity_check", "export_policy",
           "RecordingPolicy"]


class StudentShapedModule(nn.Module):
    """(B, 2123) -> (B, num_actions) in [-1, 1]: GRU(H_full (30, 67)) and GRU(H_hand (30, 44)) final states,
    concatenated with p_hand, p_arm, tau_hat (113), through an MLP actor with a tanh head."""

    def __init__(self, hidden_full: int = 128, hidden_hand: int = 64, actor=(512, 256, 128), num_actions: int = 18):
        super().__init__()
        self.gru_full = nn.GRU(67, hidden_full, batch_first=True)
        self.gru_hand = nn.GRU(44, hidden_hand, batch_first=True)
        layers, d = [], 113 + hidden_full + hidden_hand
        for w in actor:
            layers += [nn.Linear(d, w), nn.ELU()]
            d = w
        layers.append(nn.Linear(d, num_actions))
        self.actor = nn.Sequential(*layers)

    def encode(self, x: torch.Tensor) -> torch.Tensor:
        """(B, 2123) -> the actor's input (B, 113 + hidden_full + hidden_hand)."""
        H = x[:, 113:].reshape(-1, 30, 67)
        _, h_full = self.gru_full(H)
        _, h_hand = self.gru_hand(H[:, :, 23:])
        return torch.cat([x[:, :113], h_full[0], h_hand[0]], dim=1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return torch.tanh(self.actor(self.encode(x)))


def export_onnx(module: nn.Module, path, opset: int = 17) -> Path:
    """ONNX with a dynamic batch axis; input ``student`` (B, 2123) float32, output ``action``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    module = module.eval()
    x = torch.zeros(1, STUDENT_DIM)
    with atomic_path(path) as tmp, torch.no_grad(), warnings.catch_warnings():
        # the GRUs' initial states are zeros created inside the graph, so any batch size runs (parity_check
        # runs batch M and batch 1); the exporter's generic warning about batch sizes does not apply
        warnings.filterwarnings("ignore", message="Exporting a model to ONNX with a batch_size")
        torch.onnx.export(module, (x,), str(tmp), input_names=["student"], output_names=["action"],
                          dynamic_axes={"student": {0: "batch"}, "action": {0: "batch"}}, opset_version=opset,
                          dynamo=False)  # atomic: a reader never sees a half-written model
    return path


def export_torchscript(module: nn.Module, path) -> Path:
    """TorchScript by tracing (the module's control flow does not depend on the input's values)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with torch.no_grad():
        ts = torch.jit.trace(module.eval(), torch.zeros(1, STUDENT_DIM))
    with atomic_path(path) as tmp:
        ts.save(str(tmp))
    return path


def parity_check(module: nn.Module, inputs: np.ndarray, onnx_path=None, torchscript_path=None) -> dict:
    """inputs (M, 2123) -> {"onnx": max |onnx - torch|, "torchscript": max |ts - torch|} over all outputs
    (each model run on the whole batch and row by row, as the runtime calls it); absent paths are skipped."""
    x = torch.as_tensor(np.asarray(inputs, dtype=np.float32))
    if x.ndim != 2 or x.shape[1] != STUDENT_DIM:
        raise ValueError(f"inputs: expected (M, {STUDENT_DIM}), got {tuple(x.shape)}")
    with torch.no_grad():
        ref = module.eval()(x).numpy().astype(np.float64)
    out = {}
    if onnx_path is not None:
        import onnxruntime as ort

        sess = ort.InferenceSession(str(onnx_path), providers=["CPUExecutionProvider"])
        name = sess.get_inputs()[0].name
        batch = sess.run(None, {name: x.numpy()})[0]
        rows = np.concatenate([sess.run(None, {name: x[i:i + 1].numpy()})[0] for i in range(x.shape[0])])
        out["onnx"] = float(max(np.abs(batch - ref).max(), np.abs(rows - ref).max()))
    if torchscript_path is not None:
        ts = torch.jit.load(str(torchscript_path))
        with torch.no_grad():
            batch = ts(x).numpy()
            rows = np.concatenate([ts(x[i:i + 1]).numpy() for i in range(x.shape[0])])
        out["torchscript"] = float(max(np.abs(batch - ref).max(), np.abs(rows - ref).max()))
    return out


def export_policy(module: nn.Module, out_dir, inputs: np.ndarray, atol: float = 1e-5, onnx: bool = True) -> dict:
    """Exports ``student.onnx`` (if ``onnx``) and ``student.pt`` (TorchScript) into out_dir and checks parity on
    the recorded inputs (M, 2123); raises ValueError when a difference exceeds atol. Returns paths and errors."""
    out_dir = Path(out_dir)
    res = {"torchscript_path": str(export_torchscript(module, out_dir / "student.pt"))}
    if onnx:
        res["onnx_path"] = str(export_onnx(module, out_dir / "student.onnx"))
    err = parity_check(module, inputs, res.get("onnx_path"), res["torchscript_path"])
    res["max_abs_error"] = err
    bad = {k: v for k, v in err.items() if not v <= atol}
    if bad:
        raise ValueError(f"export parity: {bad} exceeds atol {atol}")
    return res


class RecordingPolicy(DeployablePolicy):
    """Wraps a policy and records the student vectors it is given (the recorded inputs of a parity check)."""

    def __init__(self, policy: DeployablePolicy):
        self.policy, self.num_actions = policy, policy.num_actions
        self.inputs: list[np.ndarray] = []

    def act(self, obs):
        self.inputs.append(student_vector(obs))
        return self.policy.act(obs)

    def reset(self):
        self.policy.reset()
