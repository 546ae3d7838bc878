"""Figure 3(a)-style plot: wrist and object paths and hand keypoints of a few trajectories, in 3D."""
from __future__ import annotations

import numpy as np

from dsr.data.demos import OBJECT_SHAPES
from dsr.data.schema import Trajectory

__all__ = ["plot_trajectories"]

_BONES = [(5 * f + i, 5 * f + i + 1) for f in range(5) for i in range(4)]


def plot_trajectories(trajs: list[Trajectory], path, title: str = "", num_hands: int = 5) -> None:
    """Write a PNG to ``path`` (atomically): wrist paths (solid), object paths (dashed), hands at a few frames."""
    import io

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from dsr.io_utils import atomic_write_bytes

    fig = plt.figure(figsize=(11, 5.2))
    views = [(25, -60), (88, -90)]
    for v, (elev, azim) in enumerate(views):
        ax = fig.add_subplot(1, 2, v + 1, projection="3d")
        colors = plt.cm.viridis(np.linspace(0, 0.9, len(trajs)))
        for j, (tr, c) in enumerate(zip(trajs, colors)):
            ax.plot(*tr.wrist_pos.T, color=c, lw=1.4)
            ax.plot(*tr.object_pos.T, color=c, lw=1.0, ls="--")
            kw = tr.keypoints_world()
            frames = np.linspace(0, tr.num_frames - 1, num_hands).round().astype(int)
            g = tr.meta.extra.get("grasp_frames")
            if g:
                frames = np.unique(np.r_[frames, g])
            shape = OBJECT_SHAPES.get(tr.meta.object_name)
            for t in (frames if j == 0 and v == 0 else []):
                for a, b in _BONES:
                    ax.plot(*kw[t, [a, b]].T, color="tab:red", lw=0.8, alpha=0.8)
                ax.plot(*np.vstack([tr.wrist_pos[t], kw[t, [5 * f + 1 for f in range(5)]]])[[0, 1, 0, 2, 0, 3, 0, 4, 0, 5]].T,
                        color="tab:red", lw=0.6, alpha=0.6)
                if shape is not None:
                    pts = shape @ tr.object_rot[t].T + tr.object_pos[t]
                    ax.scatter(*pts.T, s=2, color="0.35")
        lo = np.min([np.r_[tr.wrist_pos, tr.object_pos].min(0) for tr in trajs], 0)
        hi = np.max([np.r_[tr.wrist_pos, tr.object_pos].max(0) for tr in trajs], 0)
        c, r = (lo + hi) / 2, (hi - lo).max() / 2 + 0.05
        ax.set_xlim(c[0] - r, c[0] + r); ax.set_ylim(c[1] - r, c[1] + r); ax.set_zlim(0, 2 * r)
        ax.set_xlabel("x [m]"); ax.set_ylabel("y [m]"); ax.set_zlabel("z [m]")
        ax.view_init(elev=elev, azim=azim)
        if v == 1:
            ax.set_zticks([]); ax.set_zlabel("")
        ax.set_title(("first trajectory, hand and object at key frames" if v == 0 else f"top view, {len(trajs)} trajectories") + "\n(solid: wrist, dashed: object)", fontsize=9)
    fig.suptitle(title or trajs[0].meta.task_text)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=90)
    plt.close(fig)
    atomic_write_bytes(path, buf.getvalue())
