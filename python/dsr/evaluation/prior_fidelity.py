"""``dsr prior fidelity``: how faithful a trained prior is to its data, each figure beside a baseline measured in the
same run, per task and overall.

Sections (``run_fidelity``):

- **Reconstruction** (HOI-MMFP's autoencoder; TC-VAE decodes its posterior mean under c) on the held-out
  trajectories, against PCA with ``latent_dim`` components fitted on the checkpoint's own training split, and
  against the held-out data's own projection onto the decoder's B-spline basis (the error no smooth decoder of
  that basis can go below): normalized MSE (the checkpoint's per-feature statistics), wrist position [mm], wrist
  rotation [deg], fingertip [mm], object position [mm] and rotation [deg], means over frames and trajectories.
- **Reconstruction of the signal** (with ``clean_data_dir``, the held-out data's noise-free twin: the
  ``noise_free`` data profile): the same rows, from the noisy held-out input, against the twin; and the
  autoencoder fed the twin itself.
- **Smoothness**: wrist jerk (RMS, ``dsr.prior.metrics.jerk_summary``) of prior samples for exactly the held-out
  trajectories' initial object poses, over the jerk of those trajectories.
- **Table 1 (left)**: the first-frame wrist error against the canonical start on the full x-y-yaw grid of the
  augmentation range, and on an extrapolation shell beyond it (the grid of a wider range, less the trained box).
- **Feasibility**: the success rate of kinematic retargeting, and of fixed trained teachers, on prior references
  against the held-out references for the same initial object poses, randomization off, whole episodes.
- **Task validity**: the share of references whose object trajectory meets the task's success criterion on its
  own (``dsr.references.filters.screen_references``), prior against data.
- **Memorization**: the RMS distance (normalized features) of each prior sample to its nearest training
  trajectory, against the same distance of each held-out trajectory.

Outputs: ``fidelity.json``, ``fidelity.md`` and the Fig. 3 / Fig. 8 analogues (``prior_fig3_trajectories.png``,
``prior_fig8_latent.png``) in the output folder.
"""
from __future__ import annotations

import time
import warnings
from pathlib import Path

import numpy as np

from dsr.data.features import FEATURE_SLICES as FS
from dsr.prior.fingerprint import compare_fingerprints, demo_signatures

__all__ = ["physical_errors", "PCABaseline", "nearest_distances", "extrapolation_offsets", "task_groups",
           "task_validity", "run_fidelity", "format_fidelity", "goals", "check_twin"]


def physical_errors(x_ref: np.ndarray, x: np.ndarray) -> dict:
    """Mean errors of features x against x_ref (both (N, T, 93)): wrist position [mm], wrist rotation [deg],
    fingertip (the four the robot tracks, wrist frame) [mm], object position [mm], object rotation [deg]."""
    from dsr import kernels
    from dsr.data.hand import FINGERTIP_KEYPOINTS

    N, T, _ = x.shape

    def rot_err(sl):
        R = kernels.rot6d_to_matrix(np.ascontiguousarray(x[:, :, sl].reshape(-1, 6)))
        Rr = kernels.rot6d_to_matrix(np.ascontiguousarray(x_ref[:, :, sl].reshape(-1, 6)))
        return float(np.rad2deg(kernels.geodesic_angle(R, Rr)).mean())

    kp = x[:, :, FS["keypoints"]].reshape(N, T, 25, 3)[:, :, FINGERTIP_KEYPOINTS]
    kpr = x_ref[:, :, FS["keypoints"]].reshape(N, T, 25, 3)[:, :, FINGERTIP_KEYPOINTS]
    return {"wrist_pos_mm": float(np.linalg.norm(x[:, :, FS["wrist_pos"]] - x_ref[:, :, FS["wrist_pos"]], axis=-1).mean() * 1e3),
            "wrist_rot_deg": rot_err(FS["wrist_rot6d"]),
            "fingertip_mm": float(np.linalg.norm(kp - kpr, axis=-1).mean() * 1e3),
            "object_pos_mm": float(np.linalg.norm(x[:, :, FS["object_pos"]] - x_ref[:, :, FS["object_pos"]], axis=-1).mean() * 1e3),
            "object_rot_deg": rot_err(FS["object_rot6d"])}


class PCABaseline:
    """PCA of flattened normalized trajectories (N, T, D): ``fit(x, k)``, then ``reconstruct(x)``."""

    def __init__(self, mean: np.ndarray, components: np.ndarray):
        self.mean, self.components = mean, components  # (T D,), (k, T D)

    @classmethod
    def fit(cls, x: np.ndarray, k: int) -> "PCABaseline":
        flat = np.asarray(x, np.float64).reshape(len(x), -1)
        if not 1 <= k <= min(flat.shape):
            raise ValueError(f"k: expected 1..{min(flat.shape)} components, got {k}")
        mean = flat.mean(0)
        _, _, vt = np.linalg.svd(flat - mean, full_matrices=False)
        return cls(mean, vt[:k])

    def reconstruct(self, x: np.ndarray) -> np.ndarray:
        flat = np.asarray(x, np.float64).reshape(len(x), -1) - self.mean
        return (flat @ self.components.T @ self.components + self.mean).reshape(x.shape)


def nearest_distances(query: np.ndarray, reference: np.ndarray, chunk: int = 256) -> np.ndarray:
    """(M,) RMS distance (over frames and features) of each query trajectory (M, T, D) to its nearest reference
    trajectory (N, T, D)."""
    q = np.asarray(query, np.float64).reshape(len(query), -1)
    r = np.asarray(reference, np.float64).reshape(len(reference), -1)
    r2 = (r ** 2).sum(1)
    out = np.empty(len(q))
    for i in range(0, len(q), chunk):
        qc = q[i:i + chunk]
        d2 = (qc ** 2).sum(1)[:, None] + r2[None] - 2.0 * qc @ r.T
        out[i:i + chunk] = np.sqrt(np.maximum(d2.min(1), 0.0) / q.shape[1])
    return out


def extrapolation_offsets(inner_xy_m: float, inner_yaw_deg: float, outer_xy_m: float, outer_yaw_deg: float,
                          xy_step_m: float, yaw_step_deg: float) -> np.ndarray:
    """(M, 3) [dx, dy, yaw rad] of the grid over the outer range that lie outside the inner (trained) box."""
    from dsr.prior.metrics import sweep_offsets

    off, _ = sweep_offsets(outer_xy_m, xy_step_m, outer_yaw_deg, yaw_step_deg, grid=True)
    outside = ((np.abs(off[:, 0]) > inner_xy_m + 1e-9) | (np.abs(off[:, 1]) > inner_xy_m + 1e-9)
               | (np.abs(off[:, 2]) > np.deg2rad(inner_yaw_deg) + 1e-9))
    return off[outside]


def _bspline_projection(xn: np.ndarray, num_control: int) -> np.ndarray:
    from dsr.prior.nn import bspline_basis

    B = bspline_basis(xn.shape[1], num_control).double().numpy()
    C = np.einsum("kt,ntd->nkd", np.linalg.pinv(B), xn)
    return np.einsum("tk,nkd->ntd", B, C)


def _recon(prior, xn: np.ndarray, u: np.ndarray, o0n: np.ndarray) -> np.ndarray | None:
    import torch

    m = prior.model
    with torch.no_grad():
        x = torch.as_tensor(xn, dtype=torch.float32, device=prior.device)
        if prior.method == "mmfp":
            out = torch.cat([m.ae.decode(m.ae.encode(x[i:i + 256])) for i in range(0, len(x), 256)])
        elif prior.method == "tcvae":
            uu = torch.as_tensor(u, dtype=torch.float32, device=prior.device)
            oo = torch.as_tensor(o0n, dtype=torch.float32, device=prior.device)
            out = torch.cat([m.decode(m.encode(x[i:i + 256])[0], uu[i:i + 256], oo[i:i + 256])
                             for i in range(0, len(x), 256)])
        else:
            return None
    return out.float().cpu().numpy().astype(np.float64)


def _scored(r: np.ndarray, target_n: np.ndarray, target: np.ndarray, norm, groups: dict) -> dict:
    """A reconstruction ``r`` (N, T, 93, normalized) against ``target`` (physical; ``target_n`` normalized): nMSE
    and the physical errors, overall and per task."""
    x_phys = norm.denorm_x(r)
    return {"overall": {"nmse": float(((r - target_n) ** 2).mean()), **physical_errors(target, x_phys)},
            "per_task": {t: {"nmse": float(((r[i] - target_n[i]) ** 2).mean()), **physical_errors(target[i], x_phys[i])}
                         for t, i in groups.items()}}


def check_twin(data, clean, where) -> None:
    """Raises ValueError unless ``clean`` is ``data``'s noise-free twin: the same trajectories in the same order
    (tasks, initial poses, wrist and object poses to 1e-9), keypoints free to differ."""
    if len(clean) != len(data) or list(clean.tasks) != list(data.tasks):
        raise ValueError(f"{where}: expected the noise-free twin of the held-out data ({len(data)} trajectories of "
                         f"the same tasks in the same order), got {len(clean)}")
    poses = FS["wrist_pos"].start, FS["object_rot6d"].stop
    gap = float(np.abs(clean.x[..., poses[0]:poses[1]] - data.x[..., poses[0]:poses[1]]).max())
    if gap > 1e-9 or not np.allclose(clean.o0, data.o0, atol=1e-9):
        raise ValueError(f"{where}: not the held-out data's noise-free twin: its wrist and object poses differ by up "
                         f"to {gap:.3g} (expected the same demonstrations and augmentation seed under the "
                         "`noise_free` data profile)")


def _clean_reconstruction(prior, xn, clean, rows: dict, u, groups, where) -> dict:
    """The reconstruction rows (from the noisy held-out input) scored against the noise-free twin, and the
    autoencoder fed the twin itself ("model, noise-free input"); ``xn``: the held-out data, normalized; ``clean``
    passed :func:`check_twin`."""
    norm = prior.norm
    xc = norm.norm_x(clean.x)
    scored = dict(rows)
    r = _recon(prior, xc, u, norm.norm_o0(clean.o0))
    if r is not None:
        scored["model, noise-free input"] = r
    out = {name: _scored(r, xc, clean.x, norm, groups) for name, r in scored.items()}
    noise = float(((xn - xc) ** 2).mean())
    return {"data": str(where), "noise_nmse": noise, "rows": out}


def task_groups(data) -> dict:
    """{task: (n_task,) indices of its trajectories in ``data``}, tasks sorted by name."""
    groups: dict = {}
    for i, t in enumerate(data.tasks):
        groups.setdefault(t, []).append(i)
    return {t: np.asarray(v) for t, v in sorted(groups.items())}


def _sample_for(prior, data, groups, seed: int) -> np.ndarray:
    """Prior samples (N, T, 93) for exactly the initial object poses of ``data`` (its task texts)."""
    x = np.empty_like(data.x)
    for k, (task, idx) in enumerate(groups.items()):
        x[idx] = prior.sample(data.texts[idx[0]], data.o0[idx], seed=seed + k)
    return x


def _first_frame(prior, tasks_text, offsets: np.ndarray, seed: int) -> dict:
    from dsr.prior.metrics import apply_offsets, first_frame_wrist_error, nominal_o0

    from dsr.prior.api import ExtrapolationWarning

    per, pos, ang = {}, [], []
    for k, (text, name) in enumerate(tasks_text):
        with warnings.catch_warnings():  # the sweeps leave the trained range on purpose
            warnings.simplefilter("ignore", ExtrapolationWarning)
            x = prior.sample(text, apply_offsets(nominal_o0(name), offsets), seed=seed + k)
        e_p, e_r = first_frame_wrist_error(x)
        per[name] = {"pos_mean_m": float(e_p.mean()), "pos_median_m": float(np.median(e_p)),
                     "rot_mean_deg": float(e_r.mean()), "rot_median_deg": float(np.median(e_r))}
        pos.append(e_p), ang.append(e_r)
    pos, ang = np.concatenate(pos), np.concatenate(ang)
    return {"per_task": per, "pos_mean_m": float(pos.mean()), "pos_std_m": float(pos.std()),
            "pos_median_m": float(np.median(pos)), "rot_mean_deg": float(ang.mean()), "rot_std_deg": float(ang.std()),
            "rot_median_deg": float(np.median(ang)), "n": int(pos.size)}


def _feasibility(prior, checkpoint, data, data_root: Path, groups, samples, out: Path, teachers: dict,
                 num_envs: int | None, trials: int, seed: int, profile: str, log) -> dict:
    """Kinematic retargeting and teachers on prior references (a bank at the held-out o0) and on the held-out
    references themselves (their shards), randomization off."""
    from dsr.evaluation.harness import evaluate
    from dsr.io_utils import atomic_save_npz
    from dsr.prior.metrics import nominal_o0, offsets_from_o0

    sim = {"randomization": {"enabled": False}}
    res = {}
    for task, idx in groups.items():
        text = data.texts[idx[0]]
        bank = out / "banks" / f"prior_{task}.npz"
        atomic_save_npz(bank, o0=data.o0[idx], offsets=offsets_from_o0(nominal_o0(task), data.o0[idx]),
                        features=samples[idx], fps=np.float64(prior.fps(text)), task_text=np.str_(text),
                        method=np.str_(prior.method), checkpoint=np.str_(str(checkpoint)), seed=np.int64(seed))
        refs = {"prior": {"source": "bank", "bank": str(bank)}, "data": {"source": "data", "data": str(data_root)}}
        n = num_envs or len(idx)
        row = {}
        runs = [("kinematic_retargeting", None)] + ([("teacher", teachers[task])] if task in teachers else [])
        for name, ck in runs:
            cell = {}
            for src, r in refs.items():
                t0 = time.perf_counter()
                if ck is None:
                    e = evaluate(task, "kinematic_retargeting", num_envs=n, trials=trials, seeds=[seed], references=r,
                                 profile=profile, progress=False, sim=sim)
                else:
                    e = evaluate(None, None, checkpoint=ck, num_envs=n, trials=trials, seeds=[seed], references=r,
                                 progress=False, sim=sim)
                cell[src] = {"sr": e.sr, "ote_m": e.ote_m, "ooe_deg": e.ooe_deg, "episodes": e.episodes,
                             "distinct_references": e.distinct_references, "wall_s": time.perf_counter() - t0}
            cell["ratio"] = cell["prior"]["sr"] / cell["data"]["sr"] if cell["data"]["sr"] > 0 else None
            if ck is not None:
                cell["checkpoint"] = str(ck)
            row[name] = cell
            log(f"feasibility {task} {name}: SR prior {cell['prior']['sr']:.3f}, data {cell['data']['sr']:.3f}")
        res[task] = row
    return res


def task_validity(x: np.ndarray, groups: dict, fps_of, policy_dt: float = 0.05) -> dict:
    """The fraction of references (N, T, 93) that meet their task's success criterion on their own.

    ``groups``: :func:`task_groups`; ``fps_of(i)``: the frame rate of reference i [Hz]. Returns {"per_task":
    {task: fraction}, "overall": fraction over all N}."""
    from dsr.references.filters import screen_references
    from dsr.references.samplers import to_policy_rate

    per = {}
    for task, idx in groups.items():
        fps = np.array([fps_of(i) for i in idx])
        ok = np.empty(len(idx), dtype=bool)
        for rate in np.unique(fps):  # one batched screen per frame rate (a demonstration's, or the prior's)
            sel = fps == rate
            ok[sel] = screen_references(to_policy_rate(x[idx[sel]], float(rate), policy_dt), task, policy_dt)["ok"]
        per[task] = float(ok.mean())
    n = sum(len(i) for i in groups.values())
    return {"per_task": per, "overall": float(sum(per[t] * len(i) for t, i in groups.items()) / n)}


def run_fidelity(checkpoint, data_dir, out, train_data_dir=None, baselines=(), teachers: dict | None = None,
                 clean_data_dir=None,
                 num_envs: int | None = None, trials: int = 1, grid_xy_step_cm: float = 5.0,
                 grid_yaw_step_deg: float = 10.0, extrapolation_xy_cm: float = 30.0, extrapolation_yaw_deg: float = 45.0,
                 feasibility: bool = True, profile: str = "cpu", seed: int = 0, device: str = "cpu", log=print) -> dict:
    """Every section of the module docstring for ``checkpoint`` on the held-out augmented data ``data_dir``.

    ``train_data_dir``: the data the checkpoint was trained on (its training split fits the PCA baseline and is the
    memorization reference); without it those two sections are skipped. ``baselines``: further prior checkpoints
    (TC-VAE, DiT-Full) measured on smoothness and Table 1 with the same poses and seeds. ``teachers``: {task:
    policy checkpoint} for the feasibility section. ``clean_data_dir``: the noise-free twin of ``data_dir``
    (:func:`check_twin`) for the reconstruction of the signal. Returns the JSON record (also written to
    ``out``)."""
    from dsr.io_utils import atomic_write_json, atomic_write_text
    from dsr.prior.api import Prior
    from dsr.prior.dataset import load_augmented
    from dsr.prior.metrics import jerk_summary, sweep_offsets

    t_start = time.perf_counter()
    out = Path(out)
    prior = Prior.load(checkpoint, device=device)
    data = load_augmented(data_dir)
    data_root = Path(data_dir) / "augmented" if (Path(data_dir) / "augmented").is_dir() else Path(data_dir)
    known = set(prior.task_names.values())
    unknown = sorted(set(data.tasks) - known)
    if unknown:
        raise ValueError(f"{data_dir}: task(s) {unknown} are not training tasks of {checkpoint} ({sorted(known)})")
    groups = task_groups(data)
    clean = None
    if clean_data_dir is not None:  # checked before any work
        clean = load_augmented(clean_data_dir)
        check_twin(data, clean, clean_data_dir)
    out.mkdir(parents=True, exist_ok=True)  # once the inputs are known to be good
    fp = compare_fingerprints(prior.ckpt.get("demo_fingerprint"), demo_signatures(data.x, data.tasks))
    if not fp["same_demonstrations"]:
        log(f"WARNING: {data_dir} " + ("cannot be matched to the checkpoint's training demonstrations (it records "
                                        "no fingerprint)" if not fp["known"] else
                                        f"comes from other demonstrations than {checkpoint} was trained on: {fp}"))
    rec: dict = {"checkpoint": str(checkpoint), "method": prior.method, "data": str(data_dir),
                 "baselines": [str(b) for b in baselines],
                 "num_trajectories": len(data), "tasks": list(groups), "seed": seed, "fingerprint": fp,
                 "config": prior.ckpt["config"]}
    norm = prior.norm

    # reconstruction
    xn = norm.norm_x(data.x)
    u = np.stack([prior.text_embedding(t) for t in data.texts])
    xr = _recon(prior, xn, u, norm.norm_o0(data.o0))
    train = None
    if train_data_dir is not None:
        full = load_augmented(train_data_dir)
        split = prior.ckpt.get("split", {}).get("train")
        train = full.subset(np.asarray(split)) if split is not None and max(split) < len(full) else full
        fp_train = compare_fingerprints(prior.ckpt.get("demo_fingerprint"), demo_signatures(full.x, full.tasks))
        rec["train_data"] = {"path": str(train_data_dir), "num_trajectories": len(train), "fingerprint": fp_train}
    recon: dict = {}
    mcfg = prior.cfg.model
    rows = {}
    if xr is not None:
        rows["model"] = xr
    if train is not None:
        rows[f"pca{mcfg.latent_dim}"] = PCABaseline.fit(norm.norm_x(train.x), mcfg.latent_dim).reconstruct(xn)
    k_basis = mcfg.control_points if mcfg.decoder == "bspline" else 44
    rows[f"bspline{k_basis}_projection"] = _bspline_projection(xn, k_basis)
    for name, r in rows.items():
        recon[name] = _scored(r, xn, data.x, norm, groups)
    rec["reconstruction"] = recon
    log("reconstruction: " + ", ".join(f"{k} nMSE {v['overall']['nmse']:.4f} wrist {v['overall']['wrist_pos_mm']:.1f} mm"
                                       for k, v in recon.items()))
    if clean is not None:
        rec["reconstruction_clean"] = _clean_reconstruction(prior, xn, clean, rows, u, groups, clean_data_dir)
        log("reconstruction against the noise-free twin: " + ", ".join(
            f"{k} nMSE {v['overall']['nmse']:.4f}" for k, v in rec["reconstruction_clean"]["rows"].items()))

    # smoothness, Table 1, validity, memorization: the checkpoint and its baselines on the same poses and seeds
    priors = {prior.method: prior}
    for b in baselines:
        pb = Prior.load(b, device=device)
        priors[pb.method if pb.method not in priors else f"{pb.method}:{b}"] = pb
    fps_data = lambda i: float(data.fps[i])  # noqa: E731
    jd = {t: jerk_summary(data.x[idx], data.fps[idx]) for t, idx in groups.items()}
    jd_all = jerk_summary(data.x, data.fps)
    tasks_text = [(data.texts[idx[0]], t) for t, idx in groups.items()]
    grid_off, _ = sweep_offsets(0.20, grid_xy_step_cm / 100.0, 30.0, grid_yaw_step_deg, grid=True)
    extra_off = extrapolation_offsets(0.20, 30.0, extrapolation_xy_cm / 100.0, extrapolation_yaw_deg,
                                      grid_xy_step_cm / 100.0, grid_yaw_step_deg)
    rec["smoothness"], rec["table1"], rec["extrapolation"], rec["validity"], rec["memorization"] = {}, {}, {}, {}, {}
    samples_main = None
    if train is not None:  # on the spline projections: the data's sensor noise would otherwise set every distance
        train_s = _bspline_projection(norm.norm_x(train.x), k_basis)
        val_ref = nearest_distances(_bspline_projection(xn, k_basis), train_s)
    rec["validity"]["data"] = task_validity(data.x, groups, fps_data)
    for key, p in priors.items():
        t0 = time.perf_counter()
        s = _sample_for(p, data, groups, seed)
        if p is prior:
            samples_main = s
        js = {t: jerk_summary(s[idx], p.fps(data.texts[idx[0]])) for t, idx in groups.items()}
        js_all = jerk_summary(s, np.array([p.fps(t) for t in data.texts]))
        rec["smoothness"][key] = {
            "overall": {"trans_rms": js_all["trans_rms"], "rot_rms": js_all["rot_rms"],
                        "trans_ratio": js_all["trans_rms"] / jd_all["trans_rms"],
                        "rot_ratio": js_all["rot_rms"] / jd_all["rot_rms"]},
            "per_task": {t: {"trans_rms": js[t]["trans_rms"], "rot_rms": js[t]["rot_rms"],
                             "trans_ratio": js[t]["trans_rms"] / jd[t]["trans_rms"],
                             "rot_ratio": js[t]["rot_rms"] / jd[t]["rot_rms"]} for t in groups}}
        rec["table1"][key] = _first_frame(p, tasks_text, grid_off, seed)
        rec["extrapolation"][key] = _first_frame(p, tasks_text, extra_off, seed)
        fps_p = lambda i, p=p: p.fps(data.texts[i])  # noqa: E731
        rec["validity"][key] = task_validity(s, groups, fps_p)
        if train is not None:
            d = nearest_distances(_bspline_projection(norm.norm_x(s), k_basis), train_s)
            rec["memorization"][key] = {"sample_to_train_median": float(np.median(d)), "sample_to_train_mean": float(d.mean()),
                                        "heldout_to_train_median": float(np.median(val_ref)),
                                        "heldout_to_train_mean": float(val_ref.mean()),
                                        "ratio_median": float(np.median(d) / np.median(val_ref))}
        log(f"{key}: jerk x{rec['smoothness'][key]['overall']['trans_ratio']:.2f} / "
            f"x{rec['smoothness'][key]['overall']['rot_ratio']:.2f} of the data's; first frame (grid) "
            f"{rec['table1'][key]['pos_mean_m']:.4f} m / {rec['table1'][key]['rot_mean_deg']:.2f} deg; extrapolation "
            f"{rec['extrapolation'][key]['pos_mean_m']:.4f} m; validity {rec['validity'][key]['overall']:.3f} "
            f"({time.perf_counter() - t0:.1f} s)")
    rec["smoothness"]["data"] = {"overall": {"trans_rms": jd_all["trans_rms"], "rot_rms": jd_all["rot_rms"]},
                                 "per_task": {t: {"trans_rms": jd[t]["trans_rms"], "rot_rms": jd[t]["rot_rms"]} for t in groups}}
    rec["sweeps"] = {"grid": {"xy_range_cm": 20.0, "yaw_range_deg": 30.0, "xy_step_cm": grid_xy_step_cm,
                              "yaw_step_deg": grid_yaw_step_deg, "poses_per_task": int(len(grid_off))},
                     "extrapolation": {"inside_xy_cm": 20.0, "inside_yaw_deg": 30.0, "xy_range_cm": extrapolation_xy_cm,
                                       "yaw_range_deg": extrapolation_yaw_deg, "poses_per_task": int(len(extra_off))}}

    # feasibility
    if feasibility:
        rec["feasibility"] = _feasibility(prior, checkpoint, data, data_root, groups, samples_main, out, teachers or {},
                                          num_envs, trials,
                                          seed, profile, log)
    rec["wall_s"] = time.perf_counter() - t_start
    _figures(priors, tasks_text, out, seed)
    atomic_write_json(out / "fidelity.json", rec)
    atomic_write_text(out / "fidelity.md", format_fidelity(rec))
    log(f"wrote {out / 'fidelity.json'}, {out / 'fidelity.md'} ({rec['wall_s']:.0f} s)")
    return rec


def _figures(priors: dict, tasks_text, out: Path, seed: int) -> None:
    """The Fig. 3 / Fig. 8 analogues on the one-axis sweeps (``dsr.prior.report``)."""
    from dsr.prior.report import evaluate_prior, plot_fig3, plot_fig8

    res = {}
    for key, p in priors.items():
        if ":" in key:
            continue
        r = evaluate_prior(p, tasks_text, xy_step_cm=4.0, yaw_step_deg=10.0, grid=False, seed=seed, keep_latent=True)
        r["fps"] = {n: p.fps(t) for t, n in tasks_text}
        res[key] = r
    names = [n for _, n in tasks_text]
    plot_fig3(res, "hammer" if "hammer" in names else names[0], out / "prior_fig3_trajectories.png")
    if "mmfp" in res:
        plot_fig8(res["mmfp"], out / "prior_fig8_latent.png")


def _pooled_ratio(feasibility: dict, controller: str):
    """SR on prior references over SR on data references, episodes pooled over the tasks (None without data
    successes)."""
    cells = [row[controller] for row in feasibility.values() if controller in row]
    if not cells:
        return None
    prior = sum(c["prior"]["sr"] * c["prior"]["episodes"] for c in cells)
    data = sum(c["data"]["sr"] * c["data"]["episodes"] for c in cells)
    return prior / data if data > 0 else None


def goals(rec: dict) -> list:
    """[(goal, measured, met)] of the prior-fidelity targets, for the record's own method."""
    m = rec["method"]
    out = []
    r = rec["reconstruction"]
    if "model" in r:
        o = r["model"]["overall"]
        out.append(("autoencoder normalized MSE <= 0.02", f"{o['nmse']:.4f}", o["nmse"] <= 0.02))
        pca = next((v["overall"]["nmse"] for k, v in r.items() if k.startswith("pca")), None)
        if pca is not None:
            out.append(("autoencoder normalized MSE <= 0.25 x PCA's", f"{o['nmse'] / pca:.2f} x", o["nmse"] <= 0.25 * pca))
        out.append(("reconstruction: wrist error <= 5 mm", f"{o['wrist_pos_mm']:.2f} mm", o["wrist_pos_mm"] <= 5.0))
        out.append(("reconstruction: fingertip error <= 5 mm", f"{o['fingertip_mm']:.2f} mm", o["fingertip_mm"] <= 5.0))
    sm = rec["smoothness"][m]["overall"]
    out.append(("sample jerk <= 1.5 x the data's (translational / rotational)",
                f"{sm['trans_ratio']:.2f} / {sm['rot_ratio']:.2f}", sm["trans_ratio"] <= 1.5 and sm["rot_ratio"] <= 1.5))
    t1 = rec["table1"][m]
    out.append(("first-frame wrist error on the grid <= 0.015 m / 2.5 deg (mean)",
                f"{t1['pos_mean_m']:.4f} m / {t1['rot_mean_deg']:.2f} deg",
                t1["pos_mean_m"] <= 0.015 and t1["rot_mean_deg"] <= 2.5))
    for ctrl in ("kinematic_retargeting", "teacher"):
        ratio = _pooled_ratio(rec.get("feasibility") or {}, ctrl)
        if ratio is not None:
            out.append((f"feasibility, {ctrl.replace('_', ' ')}: SR on prior / SR on data >= 0.9 (pooled)",
                        f"{ratio:.2f}", ratio >= 0.9))
    v = rec["validity"][m]["overall"]
    out.append(("task validity >= 95 %", f"{100 * v:.1f} %", v >= 0.95))
    if "tcvae" in rec["extrapolation"] and m != "tcvae":
        a, b = rec["extrapolation"][m]["pos_mean_m"], rec["extrapolation"]["tcvae"]["pos_mean_m"]
        out.append(("extrapolation: first-frame error below TC-VAE's (Table 1's ordering)",
                    f"{a:.4f} m against {b:.4f} m", a < b))
    return out


def _f(v, fmt="{:.3f}"):
    return "-" if v is None else fmt.format(v)


def _reconstruction_table(rows: dict) -> list:
    """The markdown lines of a reconstruction table: one row per {name: scored entry}."""
    L = ["| row | nMSE | wrist pos [mm] | wrist rot [deg] | fingertip [mm] | object pos [mm] | object rot [deg] |",
         "|---|---:|---:|---:|---:|---:|---:|"]
    for name, e in rows.items():
        o = e["overall"]
        L.append(f"| {name} | {o['nmse']:.4f} | {o['wrist_pos_mm']:.2f} | {o['wrist_rot_deg']:.2f} | "
                 f"{o['fingertip_mm']:.2f} | {o['object_pos_mm']:.2f} | {o['object_rot_deg']:.2f} |")
    return L


def format_fidelity(rec: dict) -> str:
    """The markdown report of a ``run_fidelity`` record."""
    L = [f"# Prior fidelity: {rec['method']} ({rec['checkpoint']})", "",
         f"Held-out data: `{rec['data']}` ({rec['num_trajectories']} trajectories; tasks {', '.join(rec['tasks'])}); "
         f"seed {rec['seed']}.", ""]
    fp = rec["fingerprint"]
    if not fp["known"]:
        L += ["**The checkpoint records no fingerprint of its training demonstrations: the held-out data cannot be "
              "checked against them.**", ""]
    elif not fp["same_demonstrations"]:
        L += [f"**The held-out data comes from other demonstrations than the checkpoint's training data** "
              f"(foreign demonstrations per task: {fp['foreign']}; untrained tasks: {fp['untrained_tasks']}).", ""]
    else:
        L += ["The held-out data comes from the checkpoint's training demonstrations (fingerprint match).", ""]
    L += ["## Goals", "", "| goal | measured | met |", "|---|---|---|"]
    L += [f"| {g} | {v} | {'yes' if ok else '**no**'} |" for g, v, ok in goals(rec)]
    L += ["", "## Reconstruction (held-out trajectories)", ""] + _reconstruction_table(rec["reconstruction"])
    L += ["", "`model`: the checkpoint's autoencoder (TC-VAE: its posterior mean decoded under c); `pcaK`: PCA with "
          "the latent's size fitted on the checkpoint's training split; `bsplineK_projection`: the held-out data "
          "projected onto K cubic B-spline control points (its sensor noise is what no smooth decoder reproduces).", ""]
    per = next(iter(rec["reconstruction"].values()))["per_task"]
    L += ["Per task (first row: " + next(iter(rec["reconstruction"])) + "), nMSE / wrist mm / fingertip mm:", "",
          "| task | " + " | ".join(rec["reconstruction"]) + " |", "|---|" + "---:|" * len(rec["reconstruction"])]
    for t in per:
        L.append(f"| {t} | " + " | ".join(f"{e['per_task'][t]['nmse']:.4f} / {e['per_task'][t]['wrist_pos_mm']:.1f} / "
                                          f"{e['per_task'][t]['fingertip_mm']:.1f}" for e in rec["reconstruction"].values()) + " |")
    if "reconstruction_clean" in rec:
        c = rec["reconstruction_clean"]
        L += ["", "## Reconstruction of the signal: against the held-out data's noise-free twin", "",
              f"Twin: `{c['data']}`. The held-out data's own keypoint noise, in the same units: nMSE "
              f"{c['noise_nmse']:.4f}.", ""] + _reconstruction_table(c["rows"])
        L += ["", "Every row but the last reconstructs the noisy held-out input and is scored against its twin; the last "
              "feeds the autoencoder the twin itself."]
    L += ["", "## Smoothness: wrist jerk of samples for the held-out initial poses, over the data's", "",
          "| prior | trans. RMS [m/s^3] | rot. RMS [rad/s^3] | trans. ratio | rot. ratio |", "|---|---:|---:|---:|---:|"]
    for k, s in rec["smoothness"].items():
        o = s["overall"]
        L.append(f"| {k} | {o['trans_rms']:.1f} | {o['rot_rms']:.1f} | {_f(o.get('trans_ratio'), '{:.2f}')} | "
                 f"{_f(o.get('rot_ratio'), '{:.2f}')} |")
    L += ["", "Per task, translational / rotational ratio:", "", "| task | " + " | ".join(k for k in rec["smoothness"] if k != "data") + " |",
          "|---|" + "---:|" * (len(rec["smoothness"]) - 1)]
    for t in rec["tasks"]:
        L.append(f"| {t} | " + " | ".join(f"{s['per_task'][t]['trans_ratio']:.2f} / {s['per_task'][t]['rot_ratio']:.2f}"
                                          for k, s in rec["smoothness"].items() if k != "data") + " |")
    g, e = rec["sweeps"]["grid"], rec["sweeps"]["extrapolation"]
    L += ["", "## Table 1 (left): first-frame wrist error against the canonical start", "",
          f"Grid: x, y over +/-{g['xy_range_cm']:g} cm in {g['xy_step_cm']:g} cm steps, yaw over +/-{g['yaw_range_deg']:g} "
          f"deg in {g['yaw_step_deg']:g} deg steps ({g['poses_per_task']} poses per task). Extrapolation: the grid over "
          f"+/-{e['xy_range_cm']:g} cm, +/-{e['yaw_range_deg']:g} deg less the trained box ({e['poses_per_task']} poses "
          "per task). One sample per pose.", "",
          "| prior | grid: pos [m] | grid: rot [deg] | grid: median pos [m] | extrapolation: pos [m] | extrapolation: rot [deg] |",
          "|---|---:|---:|---:|---:|---:|"]
    for k, r in rec["table1"].items():
        x = rec["extrapolation"][k]
        L.append(f"| {k} | {r['pos_mean_m']:.4f} +/- {r['pos_std_m']:.4f} | {r['rot_mean_deg']:.2f} +/- {r['rot_std_deg']:.2f} | "
                 f"{r['pos_median_m']:.4f} | {x['pos_mean_m']:.4f} +/- {x['pos_std_m']:.4f} | {x['rot_mean_deg']:.2f} +/- "
                 f"{x['rot_std_deg']:.2f} |")
    L += ["", "## Task validity: references whose object meets the task's success criterion on its own", "",
          "| source | overall | " + " | ".join(rec["tasks"]) + " |", "|---|---:|" + "---:|" * len(rec["tasks"])]
    for k, v in rec["validity"].items():
        L.append(f"| {k} | {v['overall']:.3f} | " + " | ".join(f"{v['per_task'][t]:.3f}" for t in rec["tasks"]) + " |")
    if rec.get("memorization"):
        L += ["", "## Memorization: RMS distance (normalized features, spline-projected) to the nearest training trajectory", "",
              "| prior | samples (median) | held-out data (median) | ratio |", "|---|---:|---:|---:|"]
        for k, m in rec["memorization"].items():
            L.append(f"| {k} | {m['sample_to_train_median']:.4f} | {m['heldout_to_train_median']:.4f} | {m['ratio_median']:.2f} |")
    if rec.get("feasibility"):
        L += ["", "## Feasibility: SR on prior references against the held-out references (same initial poses, "
              "randomization off)", "", "| task | controller | SR prior | SR data | ratio | episodes |", "|---|---|---:|---:|---:|---:|"]
        for t, row in rec["feasibility"].items():
            for name, c in row.items():
                L.append(f"| {t} | {name} | {c['prior']['sr']:.3f} | {c['data']['sr']:.3f} | {_f(c['ratio'], '{:.2f}')} | "
                         f"{c['prior']['episodes']} |")
    teachers = {t: row["teacher"]["checkpoint"] for t, row in (rec.get("feasibility") or {}).items()
                if "checkpoint" in row.get("teacher", {})}
    if teachers:
        L += ["", "Teachers: " + "; ".join(f"{t}: `{ck}`" for t, ck in teachers.items()) + "."]
    L += ["", f"Regenerate: `dsr prior fidelity {rec['checkpoint']} --data {rec['data']}"
          + (f" --train-data {rec['train_data']['path']}" if rec.get("train_data") else "")
          + (f" --clean-data {rec['reconstruction_clean']['data']}" if rec.get("reconstruction_clean") else "")
          + (f" --baselines {' '.join(rec['baselines'])}" if rec.get("baselines") else "")
          + (f" --teacher {','.join(f'{t}={ck}' for t, ck in teachers.items())}" if teachers else "")
          + ("" if rec.get("feasibility") else " --no-feasibility") + " --out DIR`.", ""]
    return "\n".join(L)
