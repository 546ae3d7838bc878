"""``dsr prior eval``: Table 1 (left)-style first-frame wrist errors under the object-pose sweep, jerk, and the
Figure 3 / Figure 8-style plots.

Per method and task: the sweep poses of ``metrics.sweep_o0`` (one sample each, seed fixed), the first-frame wrist
error against the canonical start pose (mean +/- std over all samples of all five tasks), the wrist jerk of the
same samples; the augmented training data is reported as a reference row.
"""
from __future__ import annotations

import time
import warnings
from pathlib import Path

import numpy as np

from dsr.prior import METHODS
from dsr.prior.api import ExtrapolationWarning
from dsr.prior.metrics import first_frame_wrist_error, jerk_summary, sweep_o0

__all__ = ["evaluate_prior", "run_evaluation", "format_table", "PAPER"]

NAMES = {"mmfp": "HOI-MMFP", "tcvae": "TC-VAE", "ditfull": "DiT-Full", "data": "augmented data (reference)"}
PAPER = {"mmfp": (0.015, 2.50, 29.8, 101.1), "ditfull": (0.018, 2.65, 41.0, 189.5), "tcvae": (0.121, 12.88, 37.0, 139.1)}


def evaluate_prior(prior, tasks, xy_step_cm=1.0, yaw_step_deg=5.0, grid=False, seed=0, keep_latent=False) -> dict:
    """Sweep every task; returns per-task arrays and pooled summaries."""
    per_task, pos, ang, x_all, fps_all = {}, [], [], [], []
    for k, (text, name) in enumerate(tasks):
        o0, off, labels = sweep_o0(name, xy_step_m=xy_step_cm / 100.0, yaw_step_deg=yaw_step_deg, grid=grid)
        t0 = time.perf_counter()
        with warnings.catch_warnings():  # the sweep may leave the trained range on purpose
            warnings.simplefilter("ignore", ExtrapolationWarning)
            if keep_latent and prior.method == "mmfp":
                x, z = prior.sample(text, o0, seed=seed + k, return_latent=True)
            else:
                x, z = prior.sample(text, o0, seed=seed + k), None
        dt = time.perf_counter() - t0
        e_p, e_r = first_frame_wrist_error(x)
        per_task[name] = {"x": x, "z": z, "offsets": off, "labels": labels, "pos_err": e_p, "rot_err": e_r,
                          "jerk": jerk_summary(x, prior.fps(text)), "sample_s": dt}
        pos.append(e_p), ang.append(e_r), x_all.append(x), fps_all.append(np.full(len(x), prior.fps(text)))
    pos, ang = np.concatenate(pos), np.concatenate(ang)
    j = jerk_summary(np.concatenate(x_all), np.concatenate(fps_all))
    return {"per_task": per_task, "pos_mean": float(pos.mean()), "pos_std": float(pos.std()),
            "rot_mean": float(ang.mean()), "rot_std": float(ang.std()), "jerk": j, "n": int(len(pos))}


def _data_reference(data) -> dict:
    e_p, e_r = first_frame_wrist_error(data.x)
    return {"pos_mean": float(e_p.mean()), "pos_std": float(e_p.std()), "rot_mean": float(e_r.mean()),
            "rot_std": float(e_r.std()), "jerk": jerk_summary(data.x, data.fps), "n": len(data)}


def format_table(results: dict, note: str = "") -> str:
    lines = ["| method | first-frame wrist error [m] | [deg] | jerk RMS trans. [m/s^3] | rot. [rad/s^3] | "
             "paper: error m / deg | paper: jerk trans. / rot. |", "|---|---|---|---|---|---|---|"]
    for key, r in results.items():
        p = PAPER.get(key)
        paper = (f"{p[0]:.3f} / {p[1]:.2f}", f"{p[2]:.1f} / {p[3]:.1f}") if p else ("", "")
        lines.append(f"| {NAMES.get(key, key)} | {r['pos_mean']:.4f} +/- {r['pos_std']:.4f} | {r['rot_mean']:.2f} +/- "
                     f"{r['rot_std']:.2f} | {r['jerk']['trans_rms']:.1f} | {r['jerk']['rot_rms']:.1f} | {paper[0]} | "
                     f"{paper[1]} |")
    return "\n".join(lines) + ("\n\n" + note if note else "") + "\n"


def plot_fig3(results_by_method: dict, task: str, path, num: int = 6) -> None:
    """Figure 3-style: per method, the top view of generated wrist and object paths at several object poses of the
    x sweep, the wrist height over time, and the translational jerk over time."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from dsr.prior.metrics import wrist_jerk

    methods = [m for m in results_by_method if task in results_by_method[m]["per_task"]]
    fig, axs = plt.subplots(len(methods), 3, figsize=(14, 3.6 * len(methods)), squeeze=False)
    for row, m in zip(axs, methods):
        r = results_by_method[m]["per_task"][task]
        # the x sweep (y = yaw = 0); on a grid, its points with y = yaw = 0
        sel = np.where((r["offsets"][:, 1] == 0) & (r["offsets"][:, 2] == 0))[0]
        if len(sel) == 0:
            sel = np.arange(len(r["offsets"]))
        sel = np.unique(sel[np.linspace(0, len(sel) - 1, num).astype(int)])
        cmap = plt.get_cmap("viridis")
        T = r["x"].shape[1]
        for i, s in enumerate(sel):
            xi = r["x"][s]
            c = cmap(i / max(len(sel) - 1, 1))
            row[0].plot(xi[:, 0], xi[:, 1], color=c, lw=1.5)
            row[0].plot(xi[:, 9], xi[:, 10], color=c, lw=1.0, ls="--")
            row[0].plot(xi[0, 9], xi[0, 10], "s", color=c, ms=5)
            row[1].plot(np.arange(T), xi[:, 2], color=c, lw=1.2)
        from dsr.data.demos import canonical_start_pose

        p_start = canonical_start_pose()[0]
        row[0].plot(p_start[0], p_start[1], "r*", ms=12, label="canonical wrist start")
        row[0].set_aspect("equal", adjustable="datalim")
        row[0].set_title(f"{NAMES[m]}: top view (wrist solid, object dashed)")
        row[0].set_xlabel("x [m]"), row[0].set_ylabel("y [m]")
        row[0].legend(loc="best", fontsize=8)
        row[1].set_title("wrist height"), row[1].set_xlabel("frame"), row[1].set_ylabel("z [m]")
        jt, jr = wrist_jerk(r["x"][sel], 1.0)  # per-frame units; scaled below
        fps = results_by_method[m].get("fps", {}).get(task, 1.0)
        row[2].plot(np.arange(jt.shape[1]), (jt * fps ** 3).mean(0), color="k", lw=1.2, label="translational [m/s^3]")
        ax2 = row[2].twinx()
        ax2.plot(np.arange(jr.shape[1]), (jr * fps ** 3).mean(0), color="tab:orange", lw=1.0, label="rotational [rad/s^3]")
        row[2].set_title("wrist jerk (mean over shown samples)")
        row[2].set_xlabel("frame"), row[2].set_ylabel("m/s^3"), ax2.set_ylabel("rad/s^3", color="tab:orange")
        row[2].set_yscale("log"), ax2.set_yscale("log")
    fig.suptitle(f"Generated trajectories, task '{task}', object x swept over +/-20 cm (colour)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_fig8(result_mmfp: dict, path) -> str:
    """Latents of the sweep of every task projected to 2-D (UMAP if umap-learn is installed, else PCA)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    tasks = [t for t, r in result_mmfp["per_task"].items() if r["z"] is not None]
    Z = np.concatenate([result_mmfp["per_task"][t]["z"] for t in tasks])
    try:
        import umap  # noqa: F401

        Y = umap.UMAP(n_components=2, random_state=0).fit_transform(Z)
        how = "UMAP"
    except ImportError:
        Zc = Z - Z.mean(0)
        _, _, Vt = np.linalg.svd(Zc, full_matrices=False)
        Y = Zc @ Vt[:2].T
        how = "PCA"
    fig, ax = plt.subplots(figsize=(7.5, 6.5))
    markers = {"x": "o", "y": "^", "yaw": "s", "grid": "."}
    colors = plt.get_cmap("tab10")
    i0 = 0
    for k, t in enumerate(tasks):
        r = result_mmfp["per_task"][t]
        n = len(r["z"])
        Yt = Y[i0:i0 + n]
        i0 += n
        for lab, mk in markers.items():
            sel = r["labels"] == lab
            if not sel.any():
                continue
            v = r["offsets"][sel, 2 if lab == "yaw" else (0 if lab == "x" else 1)]
            size = 10 + 50 * (v - v.min()) / max(np.ptp(v), 1e-9)
            ax.scatter(Yt[sel, 0], Yt[sel, 1], s=size, marker=mk, color=colors(k), alpha=0.7,
                       label=f"{t}" if lab == "x" else None)
    for lab, mk in markers.items():
        if lab != "grid":
            ax.scatter([], [], marker=mk, color="gray", label=f"sweep {lab} (size = value)")
    ax.legend(fontsize=8, loc="best")
    ax.set_title(f"HOI-MMFP sampled latents under the object-pose sweep ({how})")
    ax.set_xlabel(f"{how} 1"), ax.set_ylabel(f"{how} 2")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return how


def run_evaluation(runs, out=None, methods=METHODS, xy_step_cm=1.0, yaw_step_deg=5.0, grid=False, seed=0,
                   device="cpu", images=None, data_dir=None, log=print) -> dict:
    from dsr.io_utils import atomic_write_json, atomic_write_text
    from dsr.prior.api import Prior

    runs = Path(runs)
    paths = {m: runs / m / "checkpoint.pt" for m in methods}
    if runs.is_file():  # one checkpoint (e.g. the shipped prior): its own method, whatever its folder
        if out is None:
            raise ValueError(f"out: give the output folder when evaluating the checkpoint file {runs}")
        method = Prior.load(runs, device=device).method
        if method not in methods:
            raise ValueError(f"{runs}: a {method} checkpoint, not one of the methods {list(methods)}")
        paths = {method: runs}
    out = Path(out) if out else runs / "eval"
    images = Path(images) if images else out
    out.mkdir(parents=True, exist_ok=True)
    images.mkdir(parents=True, exist_ok=True)
    results, timing = {}, {}
    for m, path in paths.items():
        prior = Prior.load(path, device=device)
        tasks = sorted(prior.task_names.items(), key=lambda kv: kv[1])
        t0 = time.perf_counter()
        results[m] = evaluate_prior(prior, tasks, xy_step_cm, yaw_step_deg, grid, seed, keep_latent=True)
        results[m]["fps"] = {n: prior.fps(t) for t, n in tasks}
        timing[m] = time.perf_counter() - t0
        r = results[m]
        log(f"{NAMES[m]}: {r['n']} samples in {timing[m]:.1f} s; first-frame error {r['pos_mean']:.4f} +/- "
            f"{r['pos_std']:.4f} m, {r['rot_mean']:.2f} +/- {r['rot_std']:.2f} deg; jerk RMS "
            f"{r['jerk']['trans_rms']:.1f} m/s^3, {r['jerk']['rot_rms']:.1f} rad/s^3")
    table_rows = dict(results)
    if data_dir is not None:
        from dsr.prior.dataset import load_augmented

        table_rows["data"] = _data_reference(load_augmented(data_dir))
    sweep = "full x-y-yaw grid" if grid else "one-axis sweeps (x, y, yaw; the others at 0)"
    note = (f"Sweep: {sweep}, x, y over +/-20 cm in {xy_step_cm:g} cm steps, yaw over +/-30 deg in {yaw_step_deg:g} "
            f"deg steps, one sample per pose, five tasks pooled ({next(iter(results.values()))['n']} samples per "
            f"method). Jerk: RMS over frames per trajectory, averaged.")
    table = format_table(table_rows, note)
    atomic_write_text(out / "table1_left.md", table)
    per_task = {m: {t: {"pos_mean": float(r["pos_err"].mean()), "rot_mean": float(r["rot_err"].mean()),
                        "jerk": r["jerk"], "sample_s": r["sample_s"]} for t, r in res["per_task"].items()}
                for m, res in results.items()}
    atomic_write_json(out / "metrics.json", {"summary": {m: {k: v for k, v in r.items() if k not in ("per_task", "fps")}
                                                         for m, r in table_rows.items()},
                                             "per_task": per_task, "eval_time_s": timing, "sweep": sweep})
    evaluated = list(next(iter(results.values()))["per_task"])
    task = "hammer" if "hammer" in evaluated else evaluated[0]
    plot_fig3(results, task, images / "prior_fig3_trajectories.png")
    how = plot_fig8(results["mmfp"], images / "prior_fig8_latent.png") if "mmfp" in results else None
    log(table)
    log(f"wrote {out / 'table1_left.md'}, {out / 'metrics.json'}, {images}/prior_fig3_trajectories.png"
        + (f", prior_fig8_latent.png ({how})" if how else ""))
    return {"results": results, "table": table, "timing": timing}
