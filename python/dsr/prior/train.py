"""Training of the three priors with one schedule (App. B.1): AdamW (fused on CUDA), lr, wd, grad clip 1.0, bf16
autocast on GPU, the 95/5 split, and the same seed and batch order for every method (the batch order comes from a
generator seeded with ``train.seed`` and advanced only by the per-epoch permutations; HOI-MMFP's stage 2 restarts
it, so both stages see the order the baselines see).

Run folder ``<out>/<method>/``: ``config.yaml`` (resolved), ``checkpoint.pt`` (latest, atomic; ``complete`` when
done), ``tb/`` (TensorBoard scalars). Rerunning resumes from ``checkpoint.pt`` after an interruption.
"""
from __future__ import annotations

import time
from contextlib import nullcontext
from pathlib import Path

import numpy as np
import torch

from dsr.prior.checkpoint import CheckpointError, load_checkpoint, restore_model, save_checkpoint
from dsr.prior.config import PriorConfig
from dsr.prior.dataset import Normalizer, PriorData, o0_range, split_indices
from dsr.prior.fingerprint import demo_fingerprint
from dsr.prior.models import build_model

__all__ = ["train_method", "prepare_tensors", "load_trained", "stage_lr"]


def prepare_tensors(data: PriorData, norm: Normalizer, text_table: dict, device) -> dict:
    """Normalized float32 tensors: x (N, T, D), o0n (N, 9), u (N, 384)."""
    u = np.stack([text_table[t] for t in data.texts]).astype(np.float32)
    return {"x": torch.as_tensor(norm.norm_x(data.x), dtype=torch.float32, device=device),
            "o0n": torch.as_tensor(norm.norm_o0(data.o0), dtype=torch.float32, device=device),
            "u": torch.as_tensor(u, device=device)}


def _autocast(device, cfg):
    if device.type == "cuda" and cfg.train.bf16:
        return torch.autocast("cuda", dtype=torch.bfloat16)
    return nullcontext()


def _adamw(params, cfg, device):
    kw = {"fused": True} if device.type == "cuda" else {}
    return torch.optim.AdamW(params, lr=cfg.train.lr, weight_decay=cfg.train.weight_decay, **kw)


def _batches(n, bs, gen):
    perm = torch.randperm(n, generator=gen)
    return [perm[i:i + bs] for i in range(0, n, bs)]


def _state(gen: torch.Generator):
    return gen.get_state()


class _Logger:
    def __init__(self, path: Path | None):
        self.w = None
        if path is not None:
            try:
                from torch.utils.tensorboard import SummaryWriter

                self.w = SummaryWriter(str(path))
            except Exception:  # tensorboard missing: scalars still go to the progress bar
                self.w = None

    def scalars(self, prefix, d, step):
        if self.w is not None:
            for k, v in d.items():
                self.w.add_scalar(f"{prefix}/{k}", float(v), step)

    def close(self):
        if self.w is not None:
            self.w.close()


def train_method(method: str, cfg: PriorConfig, data: PriorData, out_dir: str | Path, text_table: dict,
                 device: str | torch.device = "cpu", resume: bool = True, progress: bool = True,
                 tensorboard: bool = True, log=print) -> Path:
    """Train ``method`` on ``data``; returns the path of the complete checkpoint.

    ``text_table`` maps every task text of ``data`` to its (384,) embedding (stored in the checkpoint).
    """
    from tqdm.auto import tqdm

    import yaml

    from dsr.io_utils import atomic_write_text

    device = torch.device(device)
    if cfg.train.num_threads:
        torch.set_num_threads(cfg.train.num_threads)
    run = Path(out_dir) / method
    run.mkdir(parents=True, exist_ok=True)
    ck_path = run / "checkpoint.pt"
    atomic_write_text(run / "config.yaml", yaml.safe_dump(cfg.to_dict(), sort_keys=False))
    tr_idx, va_idx = split_indices(len(data), cfg.train.val_fraction, cfg.train.seed)
    train, val = data.subset(tr_idx), data.subset(va_idx)
    norm = Normalizer.fit(train.x, train.o0, position_std_floor_m=cfg.train.position_std_floor_m)
    torch.manual_seed(cfg.train.seed)
    model = build_model(method, cfg).to(device)
    T = {"train": prepare_tensors(train, norm, text_table, device), "val": prepare_tensors(val, norm, text_table, device)}
    texts = sorted(set(data.texts))
    meta = {"method": method, "config": cfg.to_dict(), "normalizer": norm.to_dict(),
            "texts": {t: np.asarray(text_table[t], np.float64).tolist() for t in texts},
            "task_fps": {t: float(np.median(data.fps[[i for i, s in enumerate(data.texts) if s == t]])) for t in texts},
            "task_names": {t: data.tasks[data.texts.index(t)] for t in texts},
            "split": {"train": tr_idx.tolist(), "val": va_idx.tolist()},
            "demo_fingerprint": demo_fingerprint(data.x, data.tasks),
            "o0_range": o0_range(train)}
    E1 = cfg.train.ae_epochs if (method == "mmfp" and cfg.train.ae_epochs is not None) else cfg.train.epochs
    E2 = cfg.train.flow_epochs if cfg.train.flow_epochs is not None else cfg.train.epochs
    stages = [("ae", E1), ("flow", E2)] if method == "mmfp" else [("main", E1)]

    g_order = torch.Generator().manual_seed(cfg.train.seed)
    g_noise = torch.Generator().manual_seed(cfg.train.seed + 1)
    opts = {}
    st = {"stage": 0, "epoch": 0, "step": 0, "elapsed_s": 0.0, "history": []}

    def make_opts(stage):
        if method == "mmfp":
            return {"main": _adamw((model.ae if stage == "ae" else model.flow).parameters(), cfg, device)}
        if method == "tcvae":
            return {"main": _adamw(model.main_parameters(), cfg, device), "aux": _adamw(model.aux.parameters(), cfg, device)}
        return {"main": _adamw(model.parameters(), cfg, device)}

    if resume and ck_path.is_file():
        ck = load_checkpoint(ck_path, method=method, config=cfg)
        if ck.get("complete"):
            log(f"{method}: {ck_path} is complete; nothing to do")
            return ck_path
        model.load_state_dict(ck["model"])
        ts = ck["train_state"]
        st.update({k: ts[k] for k in st})
        g_order.set_state(ts["g_order"])
        g_noise.set_state(ts["g_noise"])
        if "torch_rng" in ts:
            torch.set_rng_state(ts["torch_rng"])  # dropout draws from the global generator
        opts = make_opts(stages[st["stage"]][0])
        for k, o in opts.items():
            o.load_state_dict(ts["opts"][k])
        log(f"{method}: resumed from {ck_path} at stage {stages[st['stage']][0]} epoch {st['epoch']}")
    else:
        opts = make_opts(stages[0][0])

    def save(complete=False):
        ts = {**st, "g_order": _state(g_order), "g_noise": _state(g_noise), "torch_rng": torch.get_rng_state(),
              "opts": {k: o.state_dict() for k, o in opts.items()}}
        save_checkpoint(ck_path, {**meta, "model": model.state_dict(), "train_state": ts, "complete": complete,
                                  "train_time_s": st["elapsed_s"]})

    logger = _Logger(run / "tb" if tensorboard else None)
    t_start = time.perf_counter() - st["elapsed_s"]
    clip = cfg.train.grad_clip
    try:
        while st["stage"] < len(stages):
            stage, n_epochs = stages[st["stage"]]
            src = T["train"]
            if stage == "flow":  # z* of the frozen encoder (eval mode: no dropout)
                model.ae.eval()
                with torch.no_grad():
                    src = dict(src, z=torch.cat([model.ae.encode(src["x"][i:i + 512]) for i in range(0, len(src["x"]), 512)]))
                    model.set_latent_stats(src["z"])
                    vz = T["val"]["x"]
                    val_z = model.ae.encode(vz)
            n = src["x"].shape[0]
            bar = tqdm(total=n_epochs, initial=st["epoch"], desc=f"{method}:{stage}", disable=not progress,
                       dynamic_ncols=True)
            steps_per_epoch = -(-n // cfg.train.batch_size)
            while st["epoch"] < n_epochs:
                model.train()
                if stage == "flow":
                    model.ae.eval()
                sums = {}
                for i_b, b in enumerate(_batches(n, cfg.train.batch_size, g_order)):
                    b = b.to(device)
                    lr = stage_lr(cfg, stage, st["epoch"] * steps_per_epoch + i_b, n_epochs * steps_per_epoch,
                                  steps_per_epoch)
                    for grp in opts["main"].param_groups:
                        grp["lr"] = lr
                    with _autocast(device, cfg):
                        if stage == "ae":
                            out = model.ae.loss(src["x"][b], generator=g_noise)
                        elif stage == "flow":
                            out = model.flow_loss(src["z"][b], src["u"][b], src["o0n"][b], generator=g_noise)
                        else:
                            out = model.loss(src["x"][b], src["u"][b], src["o0n"][b], generator=g_noise)
                    opts["main"].zero_grad(set_to_none=True)
                    out["loss"].backward()
                    params = [p for g in opts["main"].param_groups for p in g["params"]]
                    torch.nn.utils.clip_grad_norm_(params, clip)
                    opts["main"].step()
                    if method == "tcvae":
                        with _autocast(device, cfg):
                            aux = model.aux_loss(out["mu"].detach(), src["u"][b], src["o0n"][b])
                        opts["aux"].zero_grad(set_to_none=True)
                        aux.backward()
                        torch.nn.utils.clip_grad_norm_(model.aux.parameters(), clip)
                        opts["aux"].step()
                        out["aux_fit"] = aux
                    for k, v in out.items():
                        if k != "mu":
                            sums[k] = sums.get(k, 0.0) + float(v.detach()) * len(b)
                    st["step"] += 1
                st["epoch"] += 1
                tr = {k: v / n for k, v in sums.items()}
                va = _validate(model, method, stage, T["val"], val_z if stage == "flow" else None, cfg, device)
                logger.scalars(f"{stage}/train", tr, st["epoch"])
                logger.scalars(f"{stage}/val", va, st["epoch"])
                st["history"].append({"stage": stage, "epoch": st["epoch"], "train": tr["loss"], "val": va["loss"]})
                st["elapsed_s"] = time.perf_counter() - t_start
                bar.set_postfix(loss=f"{tr['loss']:.4g}", val=f"{va['loss']:.4g}")
                bar.update(1)
                if st["epoch"] % cfg.train.checkpoint_every == 0 or st["epoch"] == n_epochs:
                    save()
            bar.close()
            st["stage"] += 1
            st["epoch"] = 0
            if st["stage"] < len(stages):
                opts = make_opts(stages[st["stage"]][0])
                g_order.manual_seed(cfg.train.seed)  # same batch order in stage 2
                save()
        st["elapsed_s"] = time.perf_counter() - t_start
        save(complete=True)
    finally:
        logger.close()
    log(f"{method}: trained in {st['elapsed_s']:.1f} s -> {ck_path}")
    return ck_path


def stage_lr(cfg: PriorConfig, stage: str, step: int, total_steps: int, steps_per_epoch: int) -> float:
    """Learning rate at ``step`` (0-based) of ``total_steps`` of a training stage ("ae", "flow" or "main").

    HOI-MMFP's stages follow ``train.ae_lr_schedule`` / ``train.flow_lr_schedule``; every other stage is constant
    at ``train.lr``. "cosine": a linear warmup from lr / warmup_steps to lr over ``ae_warmup_epochs`` (stage 1
    only), then a cosine from lr to lr * min_lr_ratio at the last step. A pure function of the step, so resuming
    needs no extra state."""
    import math

    t = cfg.train
    if stage == "ae":
        schedule, warm, min_ratio = t.ae_lr_schedule, t.ae_warmup_epochs * steps_per_epoch, t.ae_min_lr_ratio
    elif stage == "flow":
        schedule, warm, min_ratio = t.flow_lr_schedule, 0, t.flow_min_lr_ratio
    else:
        schedule, warm, min_ratio = "constant", 0, 1.0
    if schedule == "constant":
        return t.lr
    if step < warm:
        return t.lr * (step + 1) / warm
    frac = (step - warm) / max(total_steps - warm - 1, 1)
    return t.lr * (min_ratio + (1.0 - min_ratio) * 0.5 * (1.0 + math.cos(math.pi * min(frac, 1.0))))


@torch.no_grad()
def _validate(model, method, stage, V, val_z, cfg, device) -> dict:
    model.eval()
    g = torch.Generator().manual_seed(cfg.train.seed + 7)
    with _autocast(device, cfg):
        if stage == "ae":
            out = model.ae.loss(V["x"], generator=g)
        elif stage == "flow":
            out = model.flow_loss(val_z, V["u"], V["o0n"], generator=g)
        else:
            out = model.loss(V["x"], V["u"], V["o0n"], generator=g)
    return {k: float(v) for k, v in out.items() if k != "mu"}


def load_trained(path, device="cpu"):
    """(model in eval mode, checkpoint dict) of a complete checkpoint."""
    ck = load_checkpoint(path)
    if not ck.get("complete", False):
        raise CheckpointError(f"{path}: training is not complete (resume it with `dsr prior train`)")
    return restore_model(ck, str(path)).to(device).eval(), ck
