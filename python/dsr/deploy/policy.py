"""Deployable policies: what runs on the robot at 20 Hz.

A deployable policy sees ONLY what a real robot has: proprioception, the reference and the object pose from an
external estimator (e.g. FoundationPose). Its observation (``DEPLOY_INPUTS``; float64 arrays, one robot):

- ``p_arm`` (23), ``p_hand`` (44), ``tau_hat`` (46): dsr.sim.observations.proprioception_blocks (the same
  function the training environment uses);
- ``H_full`` (30, 67): the last 30 [p_arm, p_hand], oldest first;
- ``object_pose`` (7): the estimated object pose [position (3) m world, quaternion wxyz (4)].

No privileged block (``PRIVILEGED``: priv, e, b, f) is ever part of it. The network input is the ``student``
group of dsr.sim.rslrl (``student_vector``): p_hand, p_arm, tau_hat, H_full flattened -> (2123,).
"""
from __future__ import annotations

import abc
from pathlib import Path

import numpy as np

__all__ = ["DEPLOY_INPUTS", "PRIVILEGED", "STUDENT_DIM", "DeployablePolicy", "ZeroResidualPolicy", "TorchPolicy",
           "OnnxPolicy", "student_vector", "validate_observation", "load_policy"]

DEPLOY_INPUTS = {"p_arm": (23,), "p_hand": (44,), "tau_hat": (46,), "H_full": (30, 67), "object_pose": (7,)}
PRIVILEGED = ("priv", "e", "b", "f")
STUDENT_DIM = 44 + 23 + 46 + 30 * 67  # = dsr.sim.rslrl.GROUP_DIMS["student"] (2123)


def validate_observation(obs: dict) -> None:
    """ValueError if a key of DEPLOY_INPUTS is missing or misshaped, or any other key (a privileged one) is given."""
    extra = sorted(set(obs) - set(DEPLOY_INPUTS))
    if extra:
        raise ValueError(f"obs: keys {extra} are not deployable inputs (allowed: {sorted(DEPLOY_INPUTS)})")
    for k, shape in DEPLOY_INPUTS.items():
        if k not in obs:
            raise ValueError(f"obs: missing {k!r}")
        if np.shape(obs[k]) != shape:
            raise ValueError(f"obs[{k!r}]: expected shape {shape}, got {np.shape(obs[k])}")


def student_vector(obs: dict) -> np.ndarray:
    """(2123,) float32: p_hand, p_arm, tau_hat, H_full flattened (the ``student`` group layout of dsr.sim.rslrl)."""
    return np.concatenate([obs["p_hand"], obs["p_arm"], obs["tau_hat"], np.reshape(obs["H_full"], -1)]).astype(np.float32)


class DeployablePolicy(abc.ABC):
    """act(obs) -> u (num_actions,) in [-1, 1] (the action representation's normalized action); reset() at the
    start of an episode. ``obs``: exactly the keys of DEPLOY_INPUTS."""

    num_actions: int = 18

    @abc.abstractmethod
    def act(self, obs: dict) -> np.ndarray:
        """obs (DEPLOY_INPUTS) -> (num_actions,) float64."""

    def reset(self) -> None:  # noqa: B027 - stateless policies need nothing
        """Start of an episode (recurrent policies clear their state)."""


class ZeroResidualPolicy(DeployablePolicy):
    """The zero task-space residual: with task_residual actions the targets are the reference itself (kinematic
    retargeting), the baseline until a trained student exists."""

    def __init__(self, num_actions: int = 18):
        self.num_actions = int(num_actions)

    def act(self, obs: dict) -> np.ndarray:
        validate_observation(obs)
        return np.zeros(self.num_actions)


class TorchPolicy(DeployablePolicy):
    """Any torch ``nn.Module`` mapping the student vector (B, 2123) float32 -> (B, num_actions); run on CPU under
    ``torch.inference_mode``. A module with a ``reset()`` method has it called at reset()."""

    def __init__(self, module, num_actions: int = 18):
        import torch

        self.torch = torch
        self.module = module.eval()
        self.num_actions = int(num_actions)

    def act(self, obs: dict) -> np.ndarray:
        validate_observation(obs)
        x = self.torch.from_numpy(student_vector(obs)[None])
        with self.torch.inference_mode():
            y = self.module(x)
        return np.asarray(y.reshape(-1).numpy(), dtype=np.float64)

    def reset(self) -> None:
        if hasattr(self.module, "reset"):
            self.module.reset()


class OnnxPolicy(DeployablePolicy):
    """An exported student (dsr.deploy.export) run with onnxruntime on CPU; torch is not needed."""

    def __init__(self, path: str | Path, num_actions: int | None = None, threads: int = 1):
        try:
            import onnxruntime as ort
        except ImportError as e:  # the optional extra
            raise ImportError("OnnxPolicy needs onnxruntime: pip install 'dexsynrefine[deploy]'") from e
        opts = ort.SessionOptions()
        opts.intra_op_num_threads = int(threads)
        opts.inter_op_num_threads = 1
        self.session = ort.InferenceSession(str(path), opts, providers=["CPUExecutionProvider"])
        inp = self.session.get_inputs()[0]
        if inp.shape[-1] != STUDENT_DIM:
            raise ValueError(f"{path}: input {inp.name!r} has shape {inp.shape}, expected (B, {STUDENT_DIM})")
        self.input_name = inp.name
        out_dim = self.session.get_outputs()[0].shape[-1]
        self.num_actions = int(num_actions if num_actions is not None else out_dim)

    def act(self, obs: dict) -> np.ndarray:
        validate_observation(obs)
        (y,) = self.session.run(None, {self.input_name: student_vector(obs)[None]})
        return np.asarray(y, dtype=np.float64).reshape(-1)


def load_policy(spec: str, num_actions: int = 18) -> DeployablePolicy:
    """``zero`` -> ZeroResidualPolicy; ``*.onnx`` -> OnnxPolicy; ``*.pt``/``*.ts`` (TorchScript) -> TorchPolicy."""
    if spec == "zero":
        return ZeroResidualPolicy(num_actions)
    path = Path(spec)
    if not path.is_file():
        raise FileNotFoundError(f"--policy: {spec}: no such file (expected 'zero', an .onnx or a TorchScript .pt)")
    if path.suffix == ".onnx":
        return OnnxPolicy(path, num_actions)
    if path.suffix in (".pt", ".ts"):
        import torch

        return TorchPolicy(torch.jit.load(str(path), map_location="cpu"), num_actions)
    raise ValueError(f"--policy: {spec}: unknown format {path.suffix!r} (expected .onnx, .pt or .ts)")
