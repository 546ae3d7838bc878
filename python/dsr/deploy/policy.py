"""Deployable policies: what runs on the robot at 20 Hz.

A deployable policy sees ONLY what a real robot has: proprioception, the reference and the object pose from an
external estimator (e.g. FoundationPose). Its observation (``DEPLOY_INPUTS``; float64 arrays, one robot):

- ``p_arm`` (23), ``p_hand`` (44), ``tau_hat`` (46): dsr.sim.observations.proprioception_blocks (the same
  function the training environment uses);
- ``H_full`` (30, 67): the last 30 [p_arm, p_hand], oldest first;
- ``object_pose`` (7): the estimated object pose [position (3) m world, quaternion wxyz (4)].

No privileged block (``PRIVILEGED``: priv, e, b, f) is ever part of it. The network input is the ``student``
group of dsr.sim.rslrl (``student_vector``): p_hand, p_arm, tau_hat, H_full flattened -> (2123,).

An exported student (``dsr deploy export``, dsr.deploy.export) is a folder: ``student.onnx`` and/or
``student.ts`` (TorchScript) beside ``export.json`` (``EXPORT_MANIFEST``), which says what the runtime needs to
run it (task, action representation and its config, policy period, input/output shapes, each file's sha256; the
observation normalizer is inside the model). ``read_export_manifest`` checks a model file against it and
``load_deployable`` turns a ``--policy`` argument into a policy and that information.
"""
from __future__ import annotations

import abc
import json
from pathlib import Path

import numpy as np

__all__ = ["DEPLOY_INPUTS", "PRIVILEGED", "STUDENT_DIM", "DeployablePolicy", "ZeroResidualPolicy", "TorchPolicy",
           "OnnxPolicy", "student_vector", "validate_observation", "load_policy", "EXPORT_MANIFEST", "EXPORT_FORMAT",
           "EXPORT_VERSION", "EXPORT_FILES", "read_export_manifest", "load_deployable", "is_torchscript_archive",
           "DEPLOY_EXTRA"]

DEPLOY_INPUTS = {"p_arm": (23,), "p_hand": (44,), "tau_hat": (46,), "H_full": (30, 67), "object_pose": (7,)}
PRIVILEGED = ("priv", "e", "b", "f")
STUDENT_DIM = 44 + 23 + 46 + 30 * 67  # = dsr.sim.rslrl.GROUP_DIMS["student"] (2123)

#: the exported folder's manifest (written by dsr.deploy.export.export_student) and the model files it lists
EXPORT_MANIFEST = "export.json"
EXPORT_FORMAT = "dsr-deploy-export"
EXPORT_VERSION = 1
EXPORT_FILES = {"onnx": "student.onnx", "torchscript": "student.ts"}
#: how to install the optional ONNX dependencies (pyproject.toml's ``deploy`` extra)
DEPLOY_EXTRA = "pip install \".[deploy]\" (from the checkout; or pip install \"dexsynrefine[deploy]\")"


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
            raise ImportError(f"OnnxPolicy needs onnxruntime: {DEPLOY_EXTRA}") from e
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


def is_torchscript_archive(path) -> bool:
    """Whether ``path`` is a TorchScript archive (torch.jit.save: a zip with ``code/``) rather than a torch.save
    file (a checkpoint) or anything else."""
    import zipfile

    try:
        with zipfile.ZipFile(path) as z:
            return any("/code/" in n or n.endswith("/constants.pkl") for n in z.namelist())
    except (OSError, zipfile.BadZipFile):
        return False


def _sha256(path) -> str:
    from dsr.assets import sha256_file

    return sha256_file(path)


def read_export_manifest(model_path) -> dict:
    """The ``export.json`` beside an exported model file, checked: its format, that it lists this file (by name
    and sha256: a model replaced after the export is refused), the student input (2123) and an output width.
    Raises FileNotFoundError (no manifest) or ValueError naming what does not match."""
    model_path = Path(model_path)
    man = model_path.parent / EXPORT_MANIFEST
    if not man.is_file():
        raise FileNotFoundError(f"--policy: {model_path}: no {EXPORT_MANIFEST} beside it ({man}); the runtime reads "
                                f"the task, action representation and shapes from it: export the student with "
                                f"`dsr deploy export RUN_OR_CHECKPOINT --out {model_path.parent}`")
    try:
        meta = json.loads(man.read_text())
    except (OSError, json.JSONDecodeError) as e:
        raise ValueError(f"{man}: unreadable ({e})") from None
    if not isinstance(meta, dict) or meta.get("format") != EXPORT_FORMAT or meta.get("version") != EXPORT_VERSION:
        raise ValueError(f"{man}: not a {EXPORT_FORMAT} v{EXPORT_VERSION} manifest")
    files = meta.get("files") or {}
    fmt = next((k for k, f in files.items() if f.get("file") == model_path.name), None)
    if fmt is None:
        raise ValueError(f"{man}: does not list {model_path.name} (it lists "
                         f"{sorted(f.get('file') for f in files.values())}); export again into this folder")
    if _sha256(model_path) != files[fmt].get("sha256"):
        raise ValueError(f"{model_path}: its sha256 differs from the one in {man}: the model was replaced after the "
                         "export; export again")
    shape_in, shape_out = meta.get("input", {}).get("shape"), meta.get("output", {}).get("shape")
    if not (isinstance(shape_in, list) and len(shape_in) == 2 and shape_in[1] == STUDENT_DIM):
        raise ValueError(f"{man}: input shape {shape_in}, expected [batch, {STUDENT_DIM}] (the student vector)")
    if not (isinstance(shape_out, list) and len(shape_out) == 2 and isinstance(shape_out[1], int) and shape_out[1] > 0):
        raise ValueError(f"{man}: output shape {shape_out}, expected [batch, num_actions]")
    for k in ("task", "action"):
        if not meta.get(k):
            raise ValueError(f"{man}: no {k!r}")
    meta["format_of_file"] = fmt
    return meta


def _student_checkpoint_policy(path: Path):
    """(TorchPolicy of the DeployableStudent, info) of a student checkpoint (torch needed)."""
    from dsr.deploy.export import load_student_checkpoint

    module, info = load_student_checkpoint(path)
    return TorchPolicy(module, module.num_actions), info


def load_deployable(spec: str) -> tuple[DeployablePolicy, dict | None]:
    """A ``--policy`` argument -> (policy, info); info None for ``zero``, else a dict with ``task``, ``action``
    (the action config's fields, or None: the runtime's default), ``policy_dt``, ``num_actions`` and ``source``.

    - ``zero``: ZeroResidualPolicy;
    - ``*.onnx`` / ``*.ts``: an exported student, read with the ``export.json`` beside it (read_export_manifest);
      the model's own input and output widths are checked against it;
    - ``*.pt``: a student checkpoint of ``dsr rl distill`` (model_<it>.pt, or the shipped student): its
      DeployableStudent in torch; a TorchScript ``.pt`` is read as an exported model (it needs export.json).
    """
    if spec == "zero":
        return ZeroResidualPolicy(), None
    path = Path(spec)
    if path.suffix not in (".onnx", ".ts", ".pt"):
        raise ValueError(f"--policy: {spec}: unknown format {path.suffix!r} (expected 'zero', an exported "
                         f"student.onnx or student.ts with its {EXPORT_MANIFEST}, or a student checkpoint .pt)")
    if not path.is_file():
        raise FileNotFoundError(f"--policy: {spec}: no such file (expected 'zero', an exported student.onnx or "
                                f"student.ts with its {EXPORT_MANIFEST}, or a student checkpoint .pt)")
    if path.suffix == ".pt" and not is_torchscript_archive(path):
        pol, info = _student_checkpoint_policy(path)
        return pol, {"task": info["task"], "action": info.get("action_config"), "policy_dt": info.get("policy_dt"),
                     "num_actions": pol.num_actions, "source": str(path.resolve()), "kind": "checkpoint"}
    meta = read_export_manifest(path)
    n_out = int(meta["output"]["shape"][1])
    if path.suffix == ".onnx":
        pol = OnnxPolicy(path, n_out)
        shape = pol.session.get_outputs()[0].shape
        if isinstance(shape[-1], int) and shape[-1] != n_out:
            raise ValueError(f"--policy: {spec}: the model outputs {shape[-1]} actions, "
                             f"{path.parent / EXPORT_MANIFEST} says {n_out}")
    else:
        import torch

        try:
            module = torch.jit.load(str(path), map_location="cpu")
        except RuntimeError as e:
            raise ValueError(f"--policy: {spec}: not a TorchScript model ({str(e).splitlines()[0]})") from None
        with torch.inference_mode():
            try:
                y = module(torch.zeros(1, STUDENT_DIM))
            except RuntimeError as e:
                raise ValueError(f"--policy: {spec}: does not take the student vector (1, {STUDENT_DIM}): "
                                 f"{str(e).splitlines()[0]}") from None
        if tuple(y.shape) != (1, n_out):
            raise ValueError(f"--policy: {spec}: the model outputs shape {tuple(y.shape)} for one student vector, "
                             f"{path.parent / EXPORT_MANIFEST} says (1, {n_out})")
        pol = TorchPolicy(module, n_out)
    return pol, {"task": meta["task"], "action": meta.get("action_config"), "policy_dt": meta.get("policy_dt"),
                 "num_actions": n_out, "source": meta.get("source", {}).get("checkpoint"),
                 "kind": meta["format_of_file"], "manifest": str(path.parent / EXPORT_MANIFEST)}
