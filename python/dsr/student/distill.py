"""On-policy DAgger distillation of the teacher into the deployable student (Sec. 3.4), resumable.

Per iteration: ``num_steps_per_env`` steps of all instances, where each instance executes, per step, the
teacher's mean action with probability beta (decaying linearly to 0, the DAgger mixture) and otherwise the
student's; the teacher labels every visited state (its mean action u_T and z_dyna = mu(norm(e))), the simulator
labels the contacts (b, f). Then ``num_learning_epochs`` passes over shuffled minibatches of the rollout with

    L = l_imitate MSE(u_S, u_T) + l_dyna MSE(z_hat, z_dyna) + l_b BCE(b_hat, b) + l_f MSE(f_hat, f).

Why not rsl-rl's ``DistillationRunner``: its ``Distillation.update`` has the behavior loss only (no auxiliary
z / b / f targets, which are not actions), it acts with the student's *sampled* action and has no beta-mixture,
it updates the student's observation normalizer (ours is the teacher's, frozen), and its recurrent machinery
(hidden states across steps, gradient_length truncation) does not apply to window-GRUs. What is reused: the
teacher model class and its config (dsr.rl.train.ppo_train_cfg), the environment (dsr.rl.train.make_env), the
VecEnv's episode statistics, and the atomic-write/progress conventions of dsr.rl.train.

A run folder holds ``config.yaml`` (the resolved StudentConfig), ``env_config.yaml`` (the RlConfig of the
environment: the teacher's, with this run's num_envs/seed/threads/sim overrides), ``model_<it>.pt`` (atomic; each
self-contained: the student, the optimizer, the teacher's actor and config, ``dsr_kind: "student"``), and
``progress.csv`` (one row per iteration, rewritten atomically).
"""
from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from tensordict import TensorDict

from dsr.io_utils import atomic_torch_save
from dsr.student.config import StudentConfig, load_student_config, save_student_config, student_config_from_dict, \
    student_config_to_dict
from dsr.student.models import GROUP_WIDTHS, STUDENT_DIM, ZONE_GROUPS, StudentPolicy

__all__ = ["load_teacher", "load_student", "env_config", "distillation_loss", "beta_at", "distill", "distill_student",
           "resolve_teacher_checkpoint", "PROGRESS_COLUMNS", "contact_counts", "f1_from_counts"]

PROGRESS_COLUMNS = ("iteration", "env_steps", "wall_s", "beta", "episodes", "success_rate", "mean_return",
                    "diverged", "loss", "l_imitate", "l_dyna", "l_b", "l_f", "b_f1", "z_mse", "collect_s", "learn_s")


def resolve_teacher_checkpoint(teacher) -> Path:
    """A teacher run folder (its last model_<it>.pt) or checkpoint file -> the checkpoint file."""
    from dsr.rl.train import latest_checkpoint

    p = Path(teacher)
    ck = latest_checkpoint(p) if p.is_dir() else p
    if ck is None or not Path(ck).is_file():
        raise FileNotFoundError(f"teacher: {teacher}: no checkpoint (a `dsr rl train` run folder or a model_*.pt)")
    return Path(ck).resolve()


def _load(ck_or_path, device: str) -> dict:
    if isinstance(ck_or_path, dict):
        return ck_or_path
    return torch.load(ck_or_path, map_location=device, weights_only=False)


def load_teacher(checkpoint, device: str = "cpu"):
    """(TeacherModel in eval mode with frozen parameters, its RlConfig, its ablation) from a teacher checkpoint
    (a path or the loaded dict) of ``dsr rl train``."""
    from rsl_rl.utils import resolve_class

    from dsr.rl.config import rl_config_from_dict
    from dsr.rl.train import ablation_groups, ppo_train_cfg

    ck = _load(checkpoint, device)
    state = ck.get("actor_state_dict", ck.get("teacher_actor_state_dict"))
    cfg_dict = ck.get("teacher_dsr_config", ck.get("dsr_config"))
    if state is None or cfg_dict is None:
        raise ValueError(f"{checkpoint if not isinstance(checkpoint, dict) else 'checkpoint'}: not a dsr teacher "
                         "checkpoint (no actor_state_dict / dsr_config)")
    cfg = rl_config_from_dict(cfg_dict, "teacher: dsr_config")
    ablation = ck.get("dsr_ablation", "full")
    groups = list(ablation_groups(ablation)[0])
    cls, kw = resolve_class(ppo_train_cfg(cfg, ablation)["actor"])
    num_actions = int(state["distribution.std_param"].numel()) if "distribution.std_param" in state else \
        int(state[max((k for k in state if k.startswith("mlp.") and k.endswith(".weight")),
                      key=lambda k: int(k.split(".")[1]))].shape[0])
    obs = TensorDict({g: torch.zeros(1, GROUP_WIDTHS[g]) for g in groups}, batch_size=[1])
    teacher = cls(obs, {"teacher": groups}, "teacher", num_actions, **kw)
    teacher.load_state_dict(state)
    teacher.to(device).eval()
    for p in teacher.parameters():
        p.requires_grad_(False)
    return teacher, cfg, ablation


def load_student(checkpoint, device: str = "cpu"):
    """(StudentPolicy in eval mode, info) from a student checkpoint of ``distill`` (a path or the loaded dict);
    info: task, action, ablation, teacher (the TeacherModel), config (StudentConfig), env_config (dict)."""
    ck = _load(checkpoint, device)
    if ck.get("dsr_kind") != "student":
        raise ValueError(f"{checkpoint if not isinstance(checkpoint, dict) else 'checkpoint'}: not a dsr student "
                         "checkpoint (no dsr_kind 'student')")
    cfg = student_config_from_dict(ck["dsr_student_config"], "checkpoint: dsr_student_config")
    teacher, tcfg, ablation = load_teacher(ck, device)
    student = StudentPolicy.from_teacher(teacher, cfg.adaptation)
    student.load_state_dict(ck["student_state_dict"])
    student.to(device).eval()
    return student, {"task": tcfg.task, "action": tcfg.action, "ablation": ablation, "teacher": teacher,
                     "config": cfg, "env_config": ck["dsr_config"], "iter": ck.get("iter", -1)}


def env_config(teacher_cfg, cfg: StudentConfig, teacher_dir: Path | None = None):
    """The environment's RlConfig: the teacher's, with the student run's num_envs, seed, threads, device, sim
    overrides and bank (``cfg.bank``, in place of the teacher's); a bank the teacher generated into its run folder
    is referenced by absolute path.

    Raises:
        FileNotFoundError: ``cfg.bank`` is not a file, or the teacher's bank is not on this machine and no
            ``cfg.bank`` replaces it.
        ValueError: ``cfg.bank`` holds another task's references.
    """
    from dsr.config_loader import deep_merge
    from dsr.references.banks import check_bank_task
    from dsr.rl.config import rl_config_from_dict, rl_config_to_dict

    d = rl_config_to_dict(teacher_cfg)
    d.update(num_envs=cfg.num_envs, seed=cfg.seed, threads=cfg.threads, torch_threads=cfg.torch_threads,
             device=cfg.device)
    r = d["references"]
    if cfg.bank:
        r.update(source="bank", bank=str(check_bank_task(cfg.bank, d["task"]).resolve()))
    elif r["source"] == "bank" and r["bank"] and not Path(r["bank"]).is_file():
        raise FileNotFoundError(f"the teacher's reference bank {r['bank']} is not on this machine: pass --bank "
                                f"with a bank of `dsr rl bank --task {d['task']}`")
    elif r["source"] == "bank" and not r["bank"] and teacher_dir is not None:
        bank = Path(teacher_dir) / f"bank_{d['task']}.npz"
        if bank.is_file():
            r["bank"] = str(bank.resolve())
    if cfg.sim:
        d["sim"] = deep_merge(d.get("sim") or {}, cfg.sim)
    return rl_config_from_dict(d, "student: environment")


def beta_at(cfg: StudentConfig, iteration: int) -> float:
    """The DAgger mixture weight of an iteration: beta_start decaying linearly to 0 over beta_iterations."""
    d = cfg.distill
    if d.beta_iterations == 0:
        return 0.0
    return float(d.beta_start * max(0.0, 1.0 - iteration / d.beta_iterations))


def distillation_loss(student: StudentPolicy, batch: dict, cfg: StudentConfig):
    """(L (scalar tensor), {l_imitate, l_dyna, l_b, l_f} floats) on a batch: student (B, 2123), teacher_action
    (B, A), z (B, latent) (with phi_dyn), b (B, 11), f (B, 33) (with phi_con)."""
    d = cfg.distill
    out = student.forward_all(batch["student"])
    terms = {"l_imitate": F.mse_loss(out["action"], batch["teacher_action"])}
    if student.phi_dyn is not None:
        terms["l_dyna"] = F.mse_loss(out["z_hat"], batch["z"])
    if student.phi_con is not None:
        terms["l_b"] = F.binary_cross_entropy_with_logits(out["b_logit"], batch["b"])
        terms["l_f"] = F.mse_loss(out["f_hat"], batch["f"])
    weights = {"l_imitate": d.lambda_imitate, "l_dyna": d.lambda_dyna, "l_b": d.lambda_b, "l_f": d.lambda_f}
    loss = sum(weights[k] * v for k, v in terms.items())
    return loss, {k: float(v.detach()) for k, v in terms.items()}


def contact_counts(pred: torch.Tensor, target: torch.Tensor) -> np.ndarray:
    """(3, 3) [tp, fp, fn] per zone group (distal, medial, proximal) of 0/1 predictions and targets (B, 11)."""
    pred, target = pred.bool(), target > 0.5
    out = np.zeros((len(ZONE_GROUPS), 3))
    for i, (lo, hi) in enumerate(ZONE_GROUPS.values()):
        p, t = pred[:, lo:hi], target[:, lo:hi]
        out[i] = [int((p & t).sum()), int((p & ~t).sum()), int((~p & t).sum())]
    return out


def f1_from_counts(tp, fp, fn) -> float:
    """Binary F1 = 2 tp / (2 tp + fp + fn); NaN when there is neither a positive prediction nor a positive."""
    den = 2 * tp + fp + fn
    return float(2 * tp / den) if den > 0 else float("nan")


class _Rollout:
    """One iteration's transitions, preallocated (T, N, ...) float32."""

    def __init__(self, T: int, n: int, num_actions: int, latent: int, device: str):
        z = lambda *s: torch.zeros(T, n, *s, device=device)  # noqa: E731
        self.data = {"student": z(STUDENT_DIM), "teacher_action": z(num_actions), "b": z(11), "f": z(33)}
        if latent:
            self.data["z"] = z(latent)

    def put(self, t: int, **rows) -> None:
        for k, v in rows.items():
            self.data[k][t] = v

    def flat(self) -> dict:
        return {k: v.flatten(0, 1) for k, v in self.data.items()}


class StudentRunner:
    """The DAgger loop over one environment, with atomic checkpoints, a progress CSV and a tqdm bar."""

    def __init__(self, cfg: StudentConfig, teacher_checkpoint: Path, run_dir: Path, progress: bool = True):
        from dsr.rl.config import rl_config_to_dict
        from dsr.rl.train import make_env

        self.cfg, self.run_dir, self.progress = cfg, Path(run_dir), progress
        self.teacher_checkpoint = Path(teacher_checkpoint)
        self.teacher_ck = torch.load(self.teacher_checkpoint, map_location=cfg.device, weights_only=False)
        self.teacher, self.teacher_cfg, self.ablation = load_teacher(self.teacher_ck, cfg.device)
        self.labeler = self._labeler(cfg)
        self.env_cfg = env_config(self.teacher_cfg, cfg, self.teacher_checkpoint.parent)
        self.env_cfg_dict = rl_config_to_dict(self.env_cfg)
        groups = tuple(self.teacher.obs_groups) + ("b", "f", "student")
        self.env, self.vec = make_env(self.env_cfg, self.run_dir, device=cfg.device, groups=groups)
        self.student = StudentPolicy.from_teacher(self.teacher, cfg.adaptation).to(cfg.device)
        if not cfg.distill.train_actor:
            for p in self.student.mlp.parameters():
                p.requires_grad_(False)
        self.optimizer = torch.optim.Adam([p for p in self.student.parameters() if p.requires_grad],
                                          lr=cfg.distill.learning_rate)
        self.iteration = 0
        self.rows: list[dict] = []
        self._wall_before = 0.0
        self._gen = torch.Generator(device="cpu").manual_seed(cfg.seed + 104729)

    def _labeler(self, cfg: StudentConfig):
        """The teacher, or the mean-action ensemble of it and ``cfg.teacher_ensemble``."""
        from dsr.rl.models import MeanActionEnsemble, check_ensemble_members

        if not cfg.teacher_ensemble:
            return self.teacher
        members = [(str(self.teacher_checkpoint), self.teacher_ck)] + [
            (path, torch.load(path, map_location=cfg.device, weights_only=False)) for path in cfg.teacher_ensemble]
        check_ensemble_members(members)
        models = [self.teacher] + [load_teacher(ck, cfg.device)[0] for _, ck in members[1:]]
        return MeanActionEnsemble(models)

    # -- persistence -------------------------------------------------------------------------------------------
    def save(self, path: Path) -> None:
        from dsr.rl.config import rl_config_to_dict

        saved = {"dsr_kind": "student", "iter": self.iteration,
                 "student_state_dict": self.student.state_dict(),
                 "optimizer_state_dict": self.optimizer.state_dict(),
                 "dsr_student_config": student_config_to_dict(self.cfg),
                 "dsr_config": self.env_cfg_dict, "dsr_ablation": self.ablation,
                 "teacher_dsr_config": rl_config_to_dict(self.teacher_cfg),
                 "teacher_actor_state_dict": self.teacher_ck["actor_state_dict"],
                 "teacher_checkpoint": str(self.teacher_checkpoint),
                 "teacher_ensemble": list(self.cfg.teacher_ensemble),
                 "rng_state": self._gen.get_state()}
        atomic_torch_save(saved, path)  # a crash mid-write leaves the previous checkpoint intact

    def resume(self, checkpoint: Path) -> int:
        ck = torch.load(checkpoint, map_location=self.cfg.device, weights_only=False)
        self.student.load_state_dict(ck["student_state_dict"])
        self.optimizer.load_state_dict(ck["optimizer_state_dict"])
        if "rng_state" in ck:
            self._gen.set_state(ck["rng_state"])
        self.iteration = int(ck["iter"]) + 1  # the checkpoint's iteration is complete
        path = self.run_dir / "progress.csv"
        if path.is_file():
            lines = path.read_text().strip().splitlines()
            for line in lines[1:]:
                row = dict(zip(PROGRESS_COLUMNS, line.split(",")))
                row = {c: (int(v) if c in ("iteration", "env_steps", "episodes", "diverged") else float(v))
                       for c, v in row.items()}
                if row["iteration"] < self.iteration:
                    self.rows.append(row)
        if self.rows:
            self._wall_before = self.rows[-1]["wall_s"]
        return self.iteration

    def _write_progress(self) -> None:
        from dsr.io_utils import atomic_write_text

        lines = [",".join(PROGRESS_COLUMNS)]
        for r in self.rows:
            lines.append(",".join(f"{r[c]:.6g}" if isinstance(r[c], float) else str(r[c]) for c in PROGRESS_COLUMNS))
        atomic_write_text(self.run_dir / "progress.csv", "\n".join(lines) + "\n")

    # -- the loop ----------------------------------------------------------------------------------------------
    def collect(self, obs, beta: float):
        """One rollout: the student (or, with probability beta, the teacher) acts, the teacher labels."""
        cfg, n, T = self.cfg, self.vec.num_envs, self.cfg.num_steps_per_env
        latent = self.student.latent_dim if self.student.phi_dyn is not None else 0
        buf = _Rollout(T, n, self.vec.num_actions, latent, cfg.device)
        counts, z_sq, z_count = np.zeros((3, 3)), 0.0, 0
        self.student.eval()
        for t in range(T):
            with torch.inference_mode():
                u_teacher = self.labeler(obs)
                out = self.student.forward_all(obs["student"])
                rows = {"student": obs["student"], "teacher_action": u_teacher, "b": obs["b"], "f": obs["f"]}
                if latent:
                    rows["z"] = self.teacher.z_dyna(obs)
                    z_sq += float(((out["z_hat"] - rows["z"]) ** 2).sum())
                    z_count += rows["z"].numel()
                if self.student.phi_con is not None:
                    counts += contact_counts(out["b_prob"] > self.student.contact_threshold, obs["b"])
                action = out["action"]
                if beta > 0:
                    mix = torch.rand(n, generator=self._gen).to(action.device) < beta
                    action = torch.where(mix[:, None], u_teacher, action)
                buf.put(t, **rows)
            obs, _, _, _ = self.vec.step(action)
        tp, fp, fn = counts.sum(axis=0)
        return obs, buf, {"b_f1": f1_from_counts(tp, fp, fn) if self.student.phi_con is not None else float("nan"),
                          "z_mse": z_sq / z_count if z_count else float("nan")}

    def update(self, buf: _Rollout) -> dict:
        d = self.cfg.distill
        data = buf.flat()
        m = data["student"].shape[0]
        self.student.train()
        sums, count = {}, 0
        for _ in range(d.num_learning_epochs):
            perm = torch.randperm(m, generator=self._gen).to(self.cfg.device)
            for idx in perm.chunk(d.num_mini_batches):
                loss, parts = distillation_loss(self.student, {k: v[idx] for k, v in data.items()}, self.cfg)
                self.optimizer.zero_grad()
                loss.backward()
                torch.nn.utils.clip_grad_norm_(self.student.parameters(), d.max_grad_norm)
                self.optimizer.step()
                for k, v in {"loss": float(loss.detach()), **parts}.items():
                    sums[k] = sums.get(k, 0.0) + v
                count += 1
        self.student.eval()
        return {k: v / count for k, v in sums.items()}

    def learn(self, iterations: int) -> None:
        cfg = self.cfg
        bar = None
        if self.progress and iterations > self.iteration:
            from tqdm import tqdm

            bar = tqdm(total=iterations - self.iteration, desc=f"student {self.env_cfg.task}/{self.ablation}",
                       unit="it")
        t0 = time.perf_counter()
        obs = self.vec.get_observations()
        self.vec.drain_stats()
        try:
            while self.iteration < iterations:
                beta = beta_at(cfg, self.iteration)
                tc = time.perf_counter()
                obs, buf, metrics = self.collect(obs, beta)
                tl = time.perf_counter()
                losses = self.update(buf)
                te = time.perf_counter()
                st = self.vec.drain_stats()
                prev = self.rows[-1]["env_steps"] if self.rows else 0
                row = {"iteration": self.iteration, "env_steps": prev + st["steps"],
                       "wall_s": self._wall_before + te - t0, "beta": beta, "episodes": st["episodes"],
                       "success_rate": st["successes"] / st["episodes"] if st["episodes"] else float("nan"),
                       "mean_return": st["return_sum"] / st["episodes"] if st["episodes"] else float("nan"),
                       "diverged": st["diverged"], **{k: float("nan") for k in ("l_dyna", "l_b", "l_f")},
                       **losses, **metrics, "collect_s": tl - tc, "learn_s": te - tl}
                self.rows.append(row)
                self._write_progress()
                last = self.iteration == iterations - 1
                if (self.iteration + 1) % cfg.save_interval == 0 or last:
                    self.save(self.run_dir / f"model_{self.iteration}.pt")
                self.iteration += 1
                if bar is not None:
                    bar.update(1)
                    bar.set_postfix(sr=f"{row['success_rate']:.2f}", imit=f"{row['l_imitate']:.3g}",
                                    beta=f"{beta:.2f}")
        finally:
            if bar is not None:
                bar.close()


def distill(cfg: StudentConfig, run_dir, teacher=None, progress: bool = True) -> Path:
    """Distills (or resumes) a student in ``run_dir`` up to ``cfg.iterations``; returns the last checkpoint.

    ``teacher``: a teacher run folder or checkpoint (default: ``cfg.teacher``); it is resolved to a checkpoint
    file and recorded in the config. A run folder that holds checkpoints is resumed with its saved config (only
    the iteration budget may differ; another config is refused, naming the keys that differ)."""
    from dsr.config_loader import config_diff
    from dsr.rl.train import latest_checkpoint
    from dsr.sim.config import save_sim_config

    import dataclasses

    src = teacher if teacher is not None else cfg.teacher
    if not src:
        raise ValueError("teacher: give the teacher run folder or checkpoint (--teacher)")
    cfg = dataclasses.replace(cfg, teacher=str(resolve_teacher_checkpoint(src)),
                              teacher_ensemble=[str(resolve_teacher_checkpoint(p)) for p in cfg.teacher_ensemble])
    # a bank that is missing or another task's is refused before the run folder is made
    env_config(load_teacher(cfg.teacher)[1], cfg, Path(cfg.teacher).parent)
    run_dir = Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    last = latest_checkpoint(run_dir)
    if last is not None:
        saved = load_student_config(run_dir / "config.yaml")
        diff = [d for d in config_diff(student_config_to_dict(saved), student_config_to_dict(cfg))
                if not d.startswith("iterations")]
        if diff:
            raise ValueError(f"resume: {run_dir} was distilled with a different config ({'; '.join(diff[:5])}); "
                             "use a new run folder or the same config")
    save_student_config(cfg, run_dir / "config.yaml")
    torch.manual_seed(cfg.seed)
    np.random.seed(cfg.seed)
    torch.set_num_threads(cfg.torch_threads)
    runner = StudentRunner(cfg, Path(cfg.teacher), run_dir, progress=progress)
    try:
        from dsr.rl.config import save_rl_config

        save_rl_config(runner.env_cfg, run_dir / "env_config.yaml")
        save_sim_config(runner.env.cfg, run_dir / "sim_config.yaml")
        if last is not None:
            runner.resume(last)
        runner.learn(cfg.iterations)
    finally:
        runner.env.close()
    out = latest_checkpoint(run_dir)
    if out is None:
        raise RuntimeError(f"distill: no checkpoint was written in {run_dir}")
    return out


def distill_student(teacher, profile="cpu", out=None, iterations: int | None = None, num_envs: int | None = None,
                    seed: int | None = None, threads: int | None = None, device: str | None = None,
                    ablation: str | None = None, bank=None, resume: bool = False, progress: bool = True,
                    log=print) -> Path:
    """``dsr rl distill``: a student run from the options (each None: the profile's value), distilled by
    ``distill``; returns the last checkpoint.

    ``teacher``: a teacher run folder or checkpoint, or several (the student imitates their mean action; the
    first initializes it). ``ablation``, when given, must be the teacher's (a check). ``bank``: a reference
    bank in place of the teacher's (a shipped teacher's was on the machine that trained it). ``out`` defaults to
    ``runs/student/<task>_<ablation>_<profile>_s<seed>``. With ``resume``, a run folder holding a config and
    checkpoints continues with its saved config; without it, a folder that holds checkpoints is refused
    (ValueError).
    """
    from dsr.rl.train import latest_checkpoint

    teachers = [teacher] if isinstance(teacher, (str, Path)) else list(teacher)
    if not teachers:
        raise ValueError("teacher: give the teacher run folder or checkpoint (--teacher)")
    first = resolve_teacher_checkpoint(teachers[0])
    _, tcfg, tablation = load_teacher(first)
    if ablation is not None and ablation != tablation:
        raise ValueError(f"--ablation: the student of a {tablation!r} teacher is {tablation!r}, not "
                         f"{ablation!r}; give the teacher trained with --ablation {ablation}")
    out = Path(out or f"runs/student/{tcfg.task}_{tablation}_{profile}_s{seed or 0}")
    if resume and (out / "config.yaml").is_file() and latest_checkpoint(out) is not None:
        cfg = load_student_config(out / "config.yaml", iterations=iterations)
        log(f"resuming {out} from {latest_checkpoint(out).name}")
    else:
        if latest_checkpoint(out) is not None:
            raise ValueError(f"--out: {out} already holds checkpoints; pass --resume to continue it or choose "
                             "another folder")
        cfg = load_student_config(profile, seed=seed, num_envs=num_envs, iterations=iterations, threads=threads,
                                  device=device, teacher_ensemble=[str(t) for t in teachers[1:]] or None,
                                  bank=str(bank) if bank is not None else None)
    t0 = time.perf_counter()
    ckpt = distill(cfg, out, teacher=first, progress=progress)
    log(f"distilled {tcfg.task} ({tablation}, {cfg.profile}, seed {cfg.seed}) in {time.perf_counter() - t0:.1f} s: "
        f"{ckpt}")
    return ckpt
