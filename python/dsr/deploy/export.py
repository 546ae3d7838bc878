"""Export a student policy's module to ONNX and TorchScript, with a parity check on recorded inputs.

The module maps the student vector (B, 2123) float32 (dsr.deploy.policy.student_vector) to the action (B, 18).
``parity_check`` runs the exported models (onnxruntime, torch.jit) and the original on the same inputs and
reports the largest absolute difference; ``export_policy`` does all three and raises if it exceeds ``atol``
(1e-5). ``StudentShapedModule`` is a module with the student's shape (GRU encoders of H_full and H_hand, an MLP
actor) for tests and benchmarks.

``export_student`` is ``dsr deploy export``: a student checkpoint of ``dsr rl distill`` (a run folder's last
``model_<it>.pt``, a checkpoint file, or the shipped student of a task) -> ``student.onnx`` and ``student.ts``
(dsr.deploy.policy.EXPORT_FILES) and ``export.json`` (EXPORT_MANIFEST: what the runtime needs to run them), after
the parity check on student vectors recorded from the runtime on the task's demonstration. Every file is staged
beside its target and renamed only when all of them are written and the check passed, ``export.json`` last.
Teachers are refused: their actor reads the privileged observations (e, b, f), which the runtime does not have.
"""
from __future__ import annotations

import contextlib
import dataclasses
import time
import warnings
from pathlib import Path

import numpy as np
import torch
from torch import nn

from dsr.assets import sha256_file
from dsr.io_utils import atomic_path, atomic_write_json
from dsr.deploy.policy import (DEPLOY_EXTRA, EXPORT_FILES, EXPORT_FORMAT, EXPORT_MANIFEST, EXPORT_VERSION, STUDENT_DIM,
                               DeployablePolicy, is_torchscript_archive, student_vector)

__all__ = ["StudentShapedModule", "export_onnx", "export_torchscript", "parity_check", "export_policy",
           "RecordingPolicy", "FORMATS", "resolve_student_checkpoint", "load_student_checkpoint",
           "record_runtime_inputs", "export_student", "check_onnx_available"]

FORMATS = tuple(EXPORT_FILES)  #: ("onnx", "torchscript")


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


def _ignore_shape_check_warnings() -> None:
    """The student's input check (dsr.student.models.split_student_obs: ``x.shape[1] != 2123``) reads the traced
    input's shape; the tracer warns that it becomes a constant, which is what it is (the width is fixed, the batch
    axis stays dynamic: parity_check runs batch M and batch 1)."""
    warnings.filterwarnings("ignore", category=torch.jit.TracerWarning,
                            message="Converting a tensor to a Python boolean")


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
        _ignore_shape_check_warnings()
        torch.onnx.export(module, (x,), str(tmp), input_names=["student"], output_names=["action"],
                          dynamic_axes={"student": {0: "batch"}, "action": {0: "batch"}}, opset_version=opset,
                          dynamo=False)  # atomic: a reader never sees a half-written model
    return path


def export_torchscript(module: nn.Module, path) -> Path:
    """TorchScript by tracing (the module's control flow does not depend on the input's values)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with torch.no_grad(), warnings.catch_warnings():
        _ignore_shape_check_warnings()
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
    """Exports ``student.onnx`` (if ``onnx``) and ``student.ts`` (TorchScript) into out_dir and checks parity on
    the recorded inputs (M, 2123); raises ValueError when a difference exceeds atol. Returns paths and errors."""
    out_dir = Path(out_dir)
    res = {"torchscript_path": str(export_torchscript(module, out_dir / EXPORT_FILES["torchscript"]))}
    if onnx:
        res["onnx_path"] = str(export_onnx(module, out_dir / EXPORT_FILES["onnx"]))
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


# -- dsr deploy export ------------------------------------------------------------------------------------------
def check_onnx_available() -> None:
    """ImportError naming the install command when onnx or onnxruntime (the ``deploy`` extra) is missing."""
    missing = []
    for name in ("onnx", "onnxruntime"):
        try:
            __import__(name)
        except ImportError:
            missing.append(name)
    if missing:
        raise ImportError(f"ONNX export needs {' and '.join(missing)} (the optional 'deploy' extra): {DEPLOY_EXTRA}; "
                          "or export TorchScript only with --format torchscript")


def resolve_student_checkpoint(source=None, task: str | None = None) -> tuple[Path, str]:
    """(checkpoint file, how it was found) of a ``dsr deploy export`` source: a student run folder (its last
    ``model_<it>.pt``), a checkpoint file, or, with ``source`` None, the shipped student of ``task``
    (dsr.assets)."""
    if source is None:
        if not task:
            raise ValueError("deploy export: give RUN_OR_CHECKPOINT (a `dsr rl distill` run folder or a student "
                             "checkpoint) or --task TASK for the shipped student of that task")
        from dsr.assets import find

        return find("student", task), f"the shipped {task} student"
    p = Path(source)
    if p.is_dir():
        from dsr.rl.train import latest_checkpoint

        ck = latest_checkpoint(p)
        if ck is None:
            raise FileNotFoundError(f"deploy export: {source}: a folder without model_*.pt (expected a `dsr rl "
                                    "distill` run folder or a student checkpoint file)")
        return ck, f"the last checkpoint of {p}"
    if not p.is_file():
        raise FileNotFoundError(f"deploy export: {source}: no such file or folder (expected a `dsr rl distill` run "
                                "folder or a student checkpoint file)")
    return p, "a checkpoint file"


_EXPECTED = ("expected a student checkpoint of `dsr rl distill` (a run folder's model_<it>.pt, dsr_kind 'student', "
             "or the shipped one: --task TASK)")


def _what_checkpoint(ck) -> str:
    """What a loaded torch file that is not a student checkpoint is, in words."""
    if not isinstance(ck, dict):
        return f"a torch file holding a {type(ck).__name__}"
    if "actor_state_dict" in ck and "dsr_config" in ck:
        from dsr.rl.train import ablation_groups

        ablation = ck.get("dsr_ablation", "full")
        try:
            groups = [g for g in ablation_groups(ablation)[0] if g in ("e", "b", "f", "priv")]
        except ValueError:
            groups = ["e", "b", "f"]
        return (f"a teacher checkpoint of `dsr rl train` (ablation {ablation}): its actor reads the privileged "
                f"observations {groups}, which a robot does not have and the runtime does not feed; distill it "
                "(`dsr rl distill --teacher RUN`) and export the student")
    from dsr.prior.checkpoint import FORMAT as PRIOR_FORMAT

    if ck.get("format") == PRIOR_FORMAT:
        return "a prior checkpoint (dsr prior train)"
    keys = sorted(map(str, ck))
    return f"a torch file with keys {keys[:8]}{' ...' if len(keys) > 8 else ''}"


def load_student_checkpoint(path):
    """(DeployableStudent, info) of a student checkpoint; info: task, action (representation), ablation, iter,
    action_config (the training environment's ActionConfig fields), policy_dt. ValueError naming what the file
    is when it is not a student checkpoint."""
    from dsr.student.models import DeployableStudent

    path = Path(path)
    if is_torchscript_archive(path):
        raise ValueError(f"{path}: an exported TorchScript model, not a checkpoint; {_EXPECTED}")
    try:
        ck = torch.load(path, map_location="cpu", weights_only=False)
    except Exception as e:  # noqa: BLE001 - anything torch cannot read is "not a checkpoint"
        raise ValueError(f"{path}: not a torch checkpoint ({type(e).__name__}: {str(e).splitlines()[0][:200]}); "
                         f"{_EXPECTED}") from None
    if not (isinstance(ck, dict) and ck.get("dsr_kind") == "student"):
        raise ValueError(f"{path}: {_what_checkpoint(ck)}; {_EXPECTED}")
    module = DeployableStudent.from_checkpoint(ck)
    info = {"task": module.task, "action": module.action_representation, "ablation": module.ablation,
            "iter": int(ck.get("iter", -1))}
    from dsr.config_loader import plain
    from dsr.rl.config import make_sim_config, rl_config_from_dict

    # the training environment's action config (scales, EMA, limits) and policy period, for the runtime;
    # init_checkpoint (where a fine-tune started) plays no part in it and may not exist here
    sim = make_sim_config(rl_config_from_dict({**ck["dsr_config"], "init_checkpoint": ""}, f"{path}: dsr_config"))
    info["action_config"] = plain(dataclasses.asdict(sim.action))
    info["policy_dt"] = float(sim.physics.policy_dt)
    return module, info


def record_runtime_inputs(task: str, num: int = 64, seed: int = 0) -> np.ndarray:
    """(M, 2123) student vectors recorded from the runtime (PolicyRuntime, the task's first demonstration at the
    policy rate, the object at its first pose): the robot at the start configuration with N(0, 0.05 rad) noise
    per joint, the reference advancing one frame per step; M = min(num, the episode's steps)."""
    from dsr.deploy.commands import episode_references
    from dsr.deploy.policy import ZeroResidualPolicy
    from dsr.deploy.runtime import FixedReference, PolicyRuntime
    from dsr.data.features import FEATURE_SLICES
    from dsr import kernels

    ref = episode_references(task, 1, seed)[0]
    rot6d = np.ascontiguousarray(ref[0, FEATURE_SLICES["object_rot6d"]])
    pose = np.r_[ref[0, FEATURE_SLICES["object_pos"]], kernels.matrix_to_quat(kernels.rot6d_to_matrix(rot6d))]
    rec = RecordingPolicy(ZeroResidualPolicy())
    from dsr.tasks import load_task_config

    rt = PolicyRuntime(rec, FixedReference(ref), start_near=load_task_config(task).arm_start_near)
    q = rt.start(pose)["q"]
    rng = np.random.default_rng(seed)
    while len(rec.inputs) < num and not rt.done:
        qq = q + rng.normal(0.0, 0.05, 23)
        rt.step(qq[:7], qq[7:], q, pose)
    return np.stack(rec.inputs)




def export_student(source=None, out_dir=None, task: str | None = None, formats=FORMATS, atol: float = 1e-5,
                   opset: int = 17, num_inputs: int = 64, seed: int = 0, log=print) -> dict:
    """``dsr deploy export``: the student of ``source`` (resolve_student_checkpoint; None with ``task``: the shipped
    one) -> ``out_dir``/student.onnx, student.ts (``formats``) and export.json; returns the manifest.

    Raises ImportError (ONNX asked for without onnx/onnxruntime), FileNotFoundError (no such source), ValueError
    (not a student checkpoint; ``task`` given and the checkpoint's differs; a parity error above ``atol``). On
    any error the files in ``out_dir`` are left as they were."""
    formats = tuple(dict.fromkeys(formats))
    bad = [f for f in formats if f not in FORMATS]
    if bad or not formats:
        raise ValueError(f"--format: expected one or more of {list(FORMATS)}, got {list(formats)}")
    if not (np.isfinite(atol) and atol > 0):
        raise ValueError(f"--atol: expected a finite tolerance > 0, got {atol}")
    if out_dir is None:
        raise ValueError("--out: the folder to write the exported student into")
    if int(num_inputs) < 1:
        raise ValueError(f"--inputs: expected >= 1, got {num_inputs}")
    if "onnx" in formats:
        check_onnx_available()
    out_dir = Path(out_dir)
    if out_dir.exists() and not out_dir.is_dir():
        raise NotADirectoryError(f"--out: {out_dir} exists and is not a folder")
    t0 = time.perf_counter()
    ck_path, how = resolve_student_checkpoint(source, task)
    log(f"[1/4] checkpoint: {ck_path} ({how})")
    module, info = load_student_checkpoint(ck_path)
    if task and info["task"] != task:
        raise ValueError(f"--task {task}: {ck_path} is a student of task {info['task']!r}")
    log(f"      a student: task {info['task']}, action {info['action']}, ablation {info['ablation']}, "
        f"iteration {info['iter']}, {module.num_actions} actions")
    inputs = record_runtime_inputs(info["task"], num_inputs, seed)
    log(f"[2/4] recorded {inputs.shape[0]} student vectors ({inputs.shape[1]}) from the runtime on the {info['task']} "
        "demonstration")
    files, errors = {}, {}
    with contextlib.ExitStack() as staged:
        # staged beside the targets, renamed when the block ends without an error (export.json, entered first,
        # last): a failed parity check or a crash leaves out_dir as it was
        man_tmp = staged.enter_context(atomic_path(out_dir / EXPORT_MANIFEST))
        tmp = {f: staged.enter_context(atomic_path(out_dir / EXPORT_FILES[f])) for f in formats}
        log(f"[3/4] exporting {' and '.join(EXPORT_FILES[f] for f in formats)} -> {out_dir}"
            + (f" (ONNX opset {opset})" if "onnx" in formats else ""))
        if "onnx" in formats:
            export_onnx(module, tmp["onnx"], opset=opset)
        if "torchscript" in formats:
            export_torchscript(module, tmp["torchscript"])
        errors = parity_check(module, inputs, tmp.get("onnx"), tmp.get("torchscript"))
        for f in formats:
            ok = errors[f] <= atol
            log(f"[4/4] parity {f}: max |exported - torch| = {errors[f]:.3g} {'<=' if ok else '>'} atol {atol:g}"
                + ("" if ok else "  FAILED"))
        over = {f: e for f, e in errors.items() if not e <= atol}
        if over:
            raise ValueError(f"export parity: {', '.join(f'{f} {e:.3g}' for f, e in over.items())} exceeds --atol "
                             f"{atol:g}; nothing was written to {out_dir}")
        files = {f: {"file": EXPORT_FILES[f], "sha256": sha256_file(tmp[f]), "bytes": tmp[f].stat().st_size}
                 for f in formats}
        import platform

        versions = {"torch": torch.__version__, "python": platform.python_version()}
        if "onnx" in formats:
            import onnx
            import onnxruntime

            versions.update(onnx=onnx.__version__, onnxruntime=onnxruntime.__version__)
        meta = {"format": EXPORT_FORMAT, "version": EXPORT_VERSION, "kind": "student",
                "source": {"checkpoint": str(ck_path.resolve()), "sha256": sha256_file(ck_path), "found_as": how,
                           "iteration": info["iter"]},
                "task": info["task"], "action": info["action"], "ablation": info["ablation"],
                "action_config": info["action_config"], "policy_dt": info["policy_dt"],
                "input": {"name": "student", "shape": ["batch", STUDENT_DIM], "dtype": "float32",
                          "layout": "p_hand 44 | p_arm 23 | tau_hat 46 | H_full 30 x 67 (oldest row first; "
                                    "row = [p_arm, p_hand])"},
                "output": {"name": "action", "shape": ["batch", module.num_actions], "dtype": "float32",
                           "meaning": "the raw mean action; the runtime saturates it to [-1, 1]"},
                "normalizer": "inside the model (the teacher's frozen observation statistics)",
                "opset": opset if "onnx" in formats else None, "files": files,
                "parity": {"atol": atol, "max_abs_error": errors, "inputs": int(inputs.shape[0]), "seed": seed,
                           "recorded_from": f"PolicyRuntime on the {info['task']} demonstration (seed {seed})",
                           "batched_and_row_by_row": True},
                "versions": versions}
        atomic_write_json(man_tmp, meta)  # into the staged name; renamed with the models
    log(f"wrote {', '.join(str(out_dir / f['file']) for f in files.values())} and {out_dir / EXPORT_MANIFEST} "
        f"({time.perf_counter() - t0:.1f} s)")
    return meta
