"""Typed config of a student distillation run (``configs/student/<profile>.yaml``), validated on load.

Every key is optional (a profile may inherit another's with ``base:``, dsr.config_loader); unknown keys, wrong
types and out-of-range values raise ``StudentConfigError`` naming the key. The environment (task, action
representation, references, sim settings) is the teacher's: it comes from the teacher checkpoint's ``dsr_config``,
with this config's ``num_envs``, ``seed``, ``threads`` and ``sim`` overrides on top, so that the student sees the
distribution the teacher was trained on.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path

from dsr.config_loader import build_dataclass, merge_overrides, plain, read_yaml_profile

__all__ = ["StudentConfig", "AdaptationConfig", "DistillConfig", "StudentConfigError", "load_student_config",
           "student_config_from_dict", "student_config_to_dict", "save_student_config", "B_INPUTS"]

#: how b_hat enters the actor: the sigmoid probability, or the 0/1 threshold (straight-through gradient)
B_INPUTS = ("probability", "threshold")


class StudentConfigError(ValueError):
    """A bad student config: the message names the key, what was expected and what was given."""


@dataclass
class AdaptationConfig:
    """Table 7: the GRU contact (phi_con) and dynamics (phi_dyn) modules."""
    hidden_dim: int = 32
    num_layers: int = 2
    contact_threshold: float = 0.5  #: b_hat = sigmoid(logit) > threshold
    b_input: str = "probability"


@dataclass
class DistillConfig:
    """The DAgger loop and the loss L = l_imitate MSE(u_S, u_T) + l_dyna MSE(z_hat, z) + l_b BCE(b_hat, b)
    + l_f MSE(f_hat, f) (element means; the paper gives no lambda values: 1 is the neutral default)."""
    num_learning_epochs: int = 4
    num_mini_batches: int = 4
    learning_rate: float = 1.0e-3
    max_grad_norm: float = 1.0
    lambda_imitate: float = 1.0
    lambda_dyna: float = 1.0
    lambda_b: float = 1.0
    lambda_f: float = 1.0
    #: DAgger beta-mixture: each instance and step executes the teacher's action with probability beta, which
    #: decays linearly from beta_start to 0 over beta_iterations (0: the student always acts)
    beta_start: float = 0.5
    beta_iterations: int = 20
    train_actor: bool = True  #: fine-tune the actor MLP initialized from the teacher (False: keep it frozen)


@dataclass
class StudentConfig:
    profile: str = "cpu"
    teacher: str = ""  #: the teacher checkpoint (a model_<it>.pt of `dsr rl train`), resolved to a file
    #: further teachers of the same task, action and ablation: the imitation label (and the DAgger mixture's
    #: teacher action) is the mean of all teachers' mean actions; z_dyna and the actor's initialization come
    #: from ``teacher`` (dsr.rl.models.MeanActionEnsemble)
    teacher_ensemble: list = field(default_factory=list)
    num_envs: int = 128
    iterations: int = 200
    num_steps_per_env: int = 24
    save_interval: int = 25
    seed: int = 0
    threads: int = 2  #: physics threads (mujoco.rollout)
    torch_threads: int = 1
    device: str = "cpu"
    adaptation: AdaptationConfig = field(default_factory=AdaptationConfig)
    distill: DistillConfig = field(default_factory=DistillConfig)
    #: overrides of the teacher's sim config (dsr.sim.config.SimConfig keys)
    sim: dict = field(default_factory=dict)
    #: a reference bank (``dsr rl bank``) to distill on in place of the one the teacher was trained on (empty:
    #: the teacher's): a shipped teacher records the path of a bank on the machine that trained it
    bank: str = ""


def _check(cfg: StudentConfig, where: str) -> StudentConfig:
    def bad(key, expected, got):
        raise StudentConfigError(f"{where}: {key}: expected {expected}, got {got!r}")

    for key in ("num_envs", "iterations", "num_steps_per_env", "save_interval", "threads", "torch_threads"):
        if getattr(cfg, key) < 1:
            bad(key, "an integer >= 1", getattr(cfg, key))
    if not cfg.device.startswith(("cpu", "cuda")):
        bad("device", "'cpu' or 'cuda[:k]'", cfg.device)
    a = cfg.adaptation
    for key in ("hidden_dim", "num_layers"):
        if getattr(a, key) < 1:
            bad(f"adaptation.{key}", "an integer >= 1", getattr(a, key))
    if not 0 < a.contact_threshold < 1:
        bad("adaptation.contact_threshold", "in (0, 1)", a.contact_threshold)
    if a.b_input not in B_INPUTS:
        bad("adaptation.b_input", f"one of {list(B_INPUTS)}", a.b_input)
    d = cfg.distill
    for key in ("num_learning_epochs", "num_mini_batches"):
        if getattr(d, key) < 1:
            bad(f"distill.{key}", "an integer >= 1", getattr(d, key))
    for key in ("learning_rate", "max_grad_norm"):
        if not getattr(d, key) > 0:
            bad(f"distill.{key}", "> 0", getattr(d, key))
    for key in ("lambda_imitate", "lambda_dyna", "lambda_b", "lambda_f"):
        if not getattr(d, key) >= 0:
            bad(f"distill.{key}", ">= 0", getattr(d, key))
    if not 0 <= d.beta_start <= 1:
        bad("distill.beta_start", "in [0, 1]", d.beta_start)
    if d.beta_iterations < 0:
        bad("distill.beta_iterations", ">= 0", d.beta_iterations)
    if cfg.num_envs * cfg.num_steps_per_env < d.num_mini_batches:
        bad("distill.num_mini_batches", f"<= num_envs * num_steps_per_env ({cfg.num_envs * cfg.num_steps_per_env})",
            d.num_mini_batches)
    if not isinstance(cfg.sim, dict):
        bad("sim", "a mapping of sim config overrides", cfg.sim)
    return cfg


def student_config_from_dict(d: dict, where: str = "student") -> StudentConfig:
    """A validated StudentConfig from a mapping of its keys (every key optional); ``where`` names the source."""
    return _check(build_dataclass(StudentConfig, d or {}, where, error=StudentConfigError), where)


def load_student_config(profile_or_path: str | Path = "cpu", **overrides) -> StudentConfig:
    """A shipped profile (``cpu``, ``paper``, ``tiny``) or a YAML path, then top-level ``overrides`` (None values
    are ignored, nested sections merge: ``distill={"beta_start": 0.0}``)."""
    d, p = read_yaml_profile("student", profile_or_path, StudentConfigError)
    return student_config_from_dict(merge_overrides(d, overrides), str(p))


def student_config_to_dict(cfg: StudentConfig) -> dict:
    return plain(dataclasses.asdict(cfg))


def save_student_config(cfg: StudentConfig, path: str | Path) -> Path:
    """The resolved config as YAML (atomically), loadable with ``load_student_config(path)``."""
    import yaml

    from dsr.io_utils import atomic_write_text

    return atomic_write_text(path, "# resolved dsr.student.config.StudentConfig\n"
                             + yaml.safe_dump(student_config_to_dict(cfg), sort_keys=False))
