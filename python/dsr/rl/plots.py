"""Training curves of teacher runs (Figure 4 style): reward per step and success rate against env steps,
iterations or wall-clock time (the paper's time-to-success figure: ``x="wall_s"``, in minutes). A run is a run
folder holding ``progress.csv`` or the path of a ``progress.csv`` file itself."""
from __future__ import annotations

from pathlib import Path

import numpy as np

__all__ = ["read_progress", "progress_path", "plot_training_curves", "plot_training_diagnostics",
           "DIAGNOSTIC_PANELS", "X_AXES"]

#: the x axes of the training plots: progress.csv column -> (axis label, scale applied to the column)
X_AXES = {"env_steps": ("env steps", 1.0), "iteration": ("iteration", 1.0),
          "wall_s": ("wall-clock time [min]", 1.0 / 60.0)}


def progress_path(run) -> Path:
    """The progress.csv of a run: ``run`` itself when it is a file, else ``<run>/progress.csv``."""
    run = Path(run)
    return run if run.is_file() else run / "progress.csv"


def _run_label(run) -> str:
    """A run's default label: its folder's name (a ``progress.csv`` file: its folder's; another csv: its stem)."""
    run = Path(run)
    if run.is_file():
        return run.parent.name if run.name == "progress.csv" else run.stem
    return run.name


def _x(p: dict, x: str, run) -> tuple[np.ndarray, str]:
    if x not in X_AXES:
        raise ValueError(f"x: expected one of {list(X_AXES)}, got {x!r}")
    if x not in p:
        raise ValueError(f"{progress_path(run)}: no {x!r} column to plot against (columns: {list(p)})")
    label, scale = X_AXES[x]
    return p[x] * scale, label


def read_progress(run_dir) -> dict[str, np.ndarray]:
    """A run's progress.csv (a run folder's, or the csv file itself) as column name -> (iterations,) array."""
    path = progress_path(run_dir)
    if not path.is_file():
        raise FileNotFoundError(f"{run_dir}: no progress.csv (not a dsr rl run folder or a progress.csv file?)")
    lines = path.read_text().strip().splitlines()
    cols = lines[0].split(",")
    data = np.array([[float(v) for v in line.split(",")] for line in lines[1:]]).reshape(-1, len(cols))
    return {c: data[:, i] for i, c in enumerate(cols)}


def _smooth(y: np.ndarray, k: int = 10) -> np.ndarray:
    y = np.asarray(y, dtype=np.float64)
    out = np.empty_like(y)
    for i in range(len(y)):  # a trailing mean that skips NaN (iterations in which no episode ended)
        w = y[max(0, i - k + 1):i + 1]
        w = w[np.isfinite(w)]
        out[i] = w.mean() if w.size else np.nan
    return out


def plot_training_curves(runs, out, labels=None, smooth: int = 10, x: str = "env_steps", title: str = "") -> Path:
    """One PNG: reward per step (left) and success rate of the episodes ended (right) against ``x``, a key of
    :data:`X_AXES` (env steps, iterations, or wall-clock minutes: the time-to-success figure)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from dsr.io_utils import atomic_write_bytes

    labels = labels or [_run_label(r) for r in runs]
    if len(labels) != len(runs):
        raise ValueError(f"labels: expected {len(runs)}, got {len(labels)}")
    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    xlabel = X_AXES.get(x, (x,))[0]
    for run, label in zip(runs, labels):
        p = read_progress(run)
        xs, xlabel = _x(p, x, run)
        axes[0].plot(xs, _smooth(p["reward_per_step"], smooth), label=label)
        axes[1].plot(xs, _smooth(p["success_rate"], smooth), label=label)
    axes[0].set(xlabel=xlabel, ylabel="reward per step", title="teacher reward")
    axes[1].set(xlabel=xlabel, ylabel="success rate (episodes ended)", title="training success", ylim=(0, 1))
    if title:
        fig.suptitle(title)
    for a in axes:
        a.grid(alpha=0.3)
    axes[1].legend(fontsize=8)
    fig.tight_layout()
    import io

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    plt.close(fig)
    return atomic_write_bytes(out, buf.getvalue())


#: (progress.csv column(s), panel title, log scale) of the diagnostics figure: the return and success beside
#: PPO's own state, so that a fall in the return can be read against the critic, the step size and the noise
DIAGNOSTIC_PANELS = (
    (("mean_return",), "episode return", False),
    (("success_rate",), "training success (episodes ended)", False),
    (("value_loss",), "value loss", True),
    (("surrogate_loss",), "surrogate loss", False),
    (("learning_rate",), "learning rate", True),
    (("policy_kl",), "KL of the update (rollout -> updated policy)", True),
    (("action_std",), "action std", False),
    (("entropy",), "entropy", False),
    (("r_obj", "r_hand", "r_wrist"), "tracking terms per step", False),
)


def plot_training_diagnostics(runs, out, labels=None, smooth: int = 5, x: str = "iteration") -> Path:
    """One PNG of :data:`DIAGNOSTIC_PANELS` (3 x 3) against ``x`` (a key of :data:`X_AXES`; default iterations),
    one line per run (a column a run's progress.csv lacks is skipped for that run)."""
    import io

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from dsr.io_utils import atomic_write_bytes

    labels = labels or [_run_label(r) for r in runs]
    if len(labels) != len(runs):
        raise ValueError(f"labels: expected {len(runs)}, got {len(labels)}")
    fig, axes = plt.subplots(3, 3, figsize=(16, 11))
    styles = ("-", "--", ":")
    for k, (run, label) in enumerate(zip(runs, labels)):
        p = read_progress(run)
        xs, xlabel = _x(p, x, run)
        color = f"C{k}"
        for ax, (cols, title, log) in zip(axes.flat, DIAGNOSTIC_PANELS):
            for j, c in enumerate(col for col in cols if col in p):
                ax.plot(xs, _smooth(p[c], smooth), color=color, ls=styles[j % 3],
                        label=label if len(cols) == 1 else f"{label}: {c}")
            ax.set(title=title, xlabel=xlabel, yscale="log" if log else "linear")
    for ax in axes.flat:
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100)
    plt.close(fig)
    return atomic_write_bytes(out, buf.getvalue())
