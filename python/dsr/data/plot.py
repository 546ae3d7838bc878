"""Figure 3(a)-style plot of HOI trajectories.

Three panels:

- left, 3-D (equal axis scaling): one demonstration's wrist path coloured by time, its object-centre path dashed,
  the table plane z = 0, and, at a few key frames (start, grasp, mid-task, release, end), the hand keypoint
  skeleton in the world (thumb in its own colour) and the object as a light wireframe of its shape;
- middle, top view (x-y, equal scaling): the wrist and object paths of several demonstrations with start markers;
- right, over time for the first demonstration: object height, object tilt and finger flexion, grasp shaded.

Frames: world z up, table top z = 0; keypoints are stored in the wrist frame and drawn via
``Trajectory.keypoints_world`` (x_tk = R_wrist_to_world h_tk + p_wrist).
"""
from __future__ import annotations

import numpy as np

from dsr.data.schema import Trajectory

__all__ = ["plot_trajectories", "object_wireframe", "key_frames", "grasp_interval", "finger_flexion_deg",
           "object_tilt_deg"]

_THUMB_COLOR = "#d62728"
_FINGER_COLOR = "#1f3b73"
_OBJECT_COLOR = "#4a5a6a"


# ----------------------------------------------------------------------------------------------- object shapes
def _ring(r: float, z: float, n: int = 24) -> np.ndarray:
    a = np.linspace(0.0, 2 * np.pi, n + 1)
    return np.stack([r * np.cos(a), r * np.sin(a), np.full_like(a, z)], -1)


def _polyline_segments(p: np.ndarray) -> np.ndarray:
    return np.stack([p[:-1], p[1:]], 1)


def _cylinder(r: float, z0: float, z1: float, n_lines: int = 8, r1: float | None = None) -> np.ndarray:
    """Segments (S, 2, 3) of a cylinder (or a truncated cone, top radius r1) about the object's z axis."""
    r1 = r if r1 is None else r1
    segs = [_polyline_segments(_ring(r, z0)), _polyline_segments(_ring(r1, z1))]
    a = np.linspace(0.0, 2 * np.pi, n_lines, endpoint=False)
    c, s = np.cos(a), np.sin(a)
    segs.append(np.stack([np.stack([r * c, r * s, np.full_like(a, z0)], -1),
                          np.stack([r1 * c, r1 * s, np.full_like(a, z1)], -1)], 1))
    return np.concatenate(segs)


def _box(hx: float, hy: float, hz: float, center=(0.0, 0.0, 0.0)) -> np.ndarray:
    """Segments (12, 2, 3) of the edges of a box with half extents (hx, hy, hz)."""
    corners = np.array(np.meshgrid([-1, 1], [-1, 1], [-1, 1], indexing="ij")).reshape(3, -1).T
    edges = [(i, j) for i in range(8) for j in range(i + 1, 8) if np.sum(corners[i] != corners[j]) == 1]
    pts = corners * np.array([hx, hy, hz]) + np.asarray(center, float)
    return np.stack([pts[[i for i, _ in edges]], pts[[j for _, j in edges]]], 1)


def _bowl() -> np.ndarray:
    # rim (r 8 cm) at the top, a 4.5 cm foot ring on the table, curved meridians between them
    z = np.linspace(-0.03, 0.03, 7)
    r = 0.045 + 0.035 * np.sin(0.5 * np.pi * (z + 0.03) / 0.06)
    a = np.linspace(0.0, 2 * np.pi, 8, endpoint=False)
    meridians = np.stack([r[None, :] * np.cos(a)[:, None], r[None, :] * np.sin(a)[:, None],
                          np.broadcast_to(z, (8, 7))], -1)
    segs = [_polyline_segments(_ring(0.08, 0.03)), _polyline_segments(_ring(0.045, -0.03)),
            _polyline_segments(_ring(float(r[3]), float(z[3])))]
    segs += [_polyline_segments(m) for m in meridians]
    return np.concatenate(segs)


def _watering_can() -> np.ndarray:
    body = _cylinder(0.07, -0.08, 0.08)
    handle = _box(0.06, 0.01, 0.012, (0.0, 0.0, 0.12))  # the top handle the hand holds
    posts = np.array([[[-0.05, 0, 0.08], [-0.05, 0, 0.108]], [[0.05, 0, 0.08], [0.05, 0, 0.108]]])
    spout = np.array([[[0.07, 0.0, -0.04], [0.20, 0.0, 0.09]], [[0.07, 0.0, 0.0], [0.20, 0.0, 0.09]]])
    return np.concatenate([body, handle, posts, spout])


#: Wireframe segments (S, 2, 3) of each object in its own frame [m] (the shapes of ``dsr.data.demos``).
_WIREFRAMES = {
    "pringles_bottle": _cylinder(0.0375, -0.115, 0.115),
    "hammer": np.concatenate([_box(0.15, 0.013, 0.013), _box(0.015, 0.055, 0.018, (0.135, 0.0, 0.0))]),
    "watering_can": _watering_can(),
    "book": _box(0.12, 0.085, 0.015),
    "bowl": _bowl(),
}


def object_wireframe(name: str) -> np.ndarray | None:
    """(S, 2, 3) wireframe segments of object ``name`` in the object frame [m], or None if unknown."""
    w = _WIREFRAMES.get(name)
    return None if w is None else w.copy()


# ----------------------------------------------------------------------------------------------- signals
def grasp_interval(tr: Trajectory) -> tuple[int, int] | None:
    """(first, last) grasped frame: from ``meta.extra['grasp_frames']``, else the frames where the object moves."""
    g = tr.meta.extra.get("grasp_frames") if isinstance(tr.meta.extra, dict) else None
    if g:
        return int(g[0]), int(g[-1])
    speed = np.linalg.norm(np.diff(tr.object_pos, axis=0), axis=-1) * tr.meta.fps
    moving = np.flatnonzero(speed > 0.01)  # 1 cm/s
    if moving.size == 0:
        return None
    return int(moving[0]), int(moving[-1] + 1)


def object_tilt_deg(tr: Trajectory) -> np.ndarray:
    """(T,) angle [deg] between the object's z axis and the world z axis."""
    return np.rad2deg(np.arccos(np.clip(tr.object_rot[:, 2, 2], -1.0, 1.0)))


def _rotation_from_start_deg(tr: Trajectory) -> np.ndarray:
    R = np.einsum("ji,tjk->tik", tr.object_rot[0], tr.object_rot)  # R_0^T R_t
    return np.rad2deg(np.arccos(np.clip((np.trace(R, axis1=1, axis2=2) - 1.0) / 2.0, -1.0, 1.0)))


def finger_flexion_deg(tr: Trajectory) -> np.ndarray:
    """(T, 5) total flexion [deg] of each finger: the sum of the bend angles at its three joints (points 1-3),
    from the keypoints (wrist frame); 0 for a straight finger."""
    kp = tr.keypoints.reshape(-1, 5, 5, 3)
    bones = np.diff(kp[:, :, 1:], axis=2)  # (T, 5, 3, 3): the three phalanges
    bones /= np.linalg.norm(bones, axis=-1, keepdims=True)
    cos = np.clip(np.sum(bones[:, :, :-1] * bones[:, :, 1:], -1), -1.0, 1.0)
    # the first joint bends relative to the metacarpal (point 0 -> 1)
    meta = kp[:, :, 1] - kp[:, :, 0]
    meta /= np.linalg.norm(meta, axis=-1, keepdims=True)
    cos0 = np.clip(np.sum(meta * bones[:, :, 0], -1), -1.0, 1.0)
    return np.rad2deg(np.arccos(cos0) + np.arccos(cos).sum(-1))


def key_frames(tr: Trajectory) -> list[tuple[str, int]]:
    """Named key frames: start, grasp, mid-task (the grasped frame farthest in rotation/height from the grasp
    pose), release, end; without a grasp, five evenly spaced frames."""
    T = tr.num_frames
    g = grasp_interval(tr)
    if g is None:
        return [(f"t{i}", int(t)) for i, t in enumerate(np.linspace(0, T - 1, 5).round().astype(int))]
    g0, g1 = g
    if g1 - g0 >= 2:
        inner = np.arange(g0 + 1, g1)
        rot = _rotation_from_start_deg(tr)[inner] / 90.0
        rise = (tr.object_pos[inner, 2] - tr.object_pos[g0, 2]) / 0.1
        # prefer a clearly rotated (poured, reoriented, swung) or lifted pose, then the middle of the grasp
        score = rot + 0.5 * rise - 0.2 * np.abs(inner - 0.5 * (g0 + g1)) / max(g1 - g0, 1)
        mid = int(inner[np.argmax(score)])
    else:
        mid = g0
    frames = [("start", 0), ("grasp", g0), ("mid-task", mid), ("release", g1), ("end", T - 1)]
    out, seen = [], set()
    for name, t in frames:
        if t not in seen:
            out.append((name, t))
            seen.add(t)
    return out


# ----------------------------------------------------------------------------------------------- drawing
def _hand_segments(kw: np.ndarray, wrist: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(fingers (S, 2, 3), thumb (4+1, 2, 3)) skeleton segments of one frame's world keypoints kw (25, 3)."""
    k = kw.reshape(5, 5, 3)
    segs = [np.stack([np.broadcast_to(wrist, (5, 3)), k[:, 0]], 1)]  # wrist to each finger base
    segs += [_polyline_segments(k[f]) for f in range(5)]  # base to tip
    segs.append(_polyline_segments(k[1:, 1]))  # the knuckle line (MCPs) outlines the palm
    segs = np.concatenate(segs)
    is_thumb = np.zeros(len(segs), bool)
    is_thumb[0] = True
    is_thumb[5:9] = True
    return segs[~is_thumb], segs[is_thumb]


def _colored_line_3d(ax, p: np.ndarray, t: np.ndarray, cmap, lw: float):
    from mpl_toolkits.mplot3d.art3d import Line3DCollection

    lc = Line3DCollection(_polyline_segments(p), cmap=cmap, linewidths=lw)
    lc.set_array(0.5 * (t[:-1] + t[1:]))
    ax.add_collection3d(lc)
    return lc


def _panel_3d(ax, tr: Trajectory, cmap, fig):
    from mpl_toolkits.mplot3d.art3d import Line3DCollection, Poly3DCollection

    t = np.arange(tr.num_frames) / tr.meta.fps
    kw = tr.keypoints_world()
    kfs = key_frames(tr)
    wire = object_wireframe(tr.meta.object_name)

    # extents: the paths, the hands and the objects at the key frames
    pts = [tr.wrist_pos, tr.object_pos, kw[[f for _, f in kfs]].reshape(-1, 3)]
    if wire is not None:
        for _, f in kfs:
            pts.append(wire.reshape(-1, 3) @ tr.object_rot[f].T + tr.object_pos[f])
    pts = np.concatenate(pts)
    lo, hi = pts.min(0) - 0.02, pts.max(0) + 0.02
    lo[2] = 0.0

    x0, x1, y0, y1 = lo[0], hi[0], lo[1], hi[1]
    table = Poly3DCollection([[(x0, y0, 0), (x1, y0, 0), (x1, y1, 0), (x0, y1, 0)]], facecolor="#c8b89a",
                             edgecolor="#a89878", alpha=0.18, linewidths=0.6)
    ax.add_collection3d(table)

    lc = _colored_line_3d(ax, tr.wrist_pos, t, cmap, 2.2)
    ax.plot(*tr.object_pos.T, color="0.25", lw=1.2, ls="--")
    norm_t = lambda f: t[f] / max(t[-1], 1e-9)  # noqa: E731

    drawn_obj = []
    for name, f in kfs:
        if wire is not None and not any(np.allclose(tr.object_pos[f], tr.object_pos[g], atol=1e-4)
                                        and np.allclose(tr.object_rot[f], tr.object_rot[g], atol=1e-4)
                                        for g in drawn_obj):
            segs = wire @ tr.object_rot[f].T + tr.object_pos[f]
            ax.add_collection3d(Line3DCollection(segs, colors=_OBJECT_COLOR, linewidths=0.8, alpha=0.6))
            drawn_obj.append(f)
        fingers, thumb = _hand_segments(kw[f], tr.wrist_pos[f])
        ax.add_collection3d(Line3DCollection(fingers, colors=_FINGER_COLOR, linewidths=1.3))
        ax.add_collection3d(Line3DCollection(thumb, colors=_THUMB_COLOR, linewidths=1.6))
        ax.scatter(*tr.wrist_pos[f], s=28, color=cmap(norm_t(f)), edgecolor="k", linewidth=0.5, depthshade=False,
                   zorder=5)
    # one label per place: key frames whose wrists nearly coincide (grasp and release in place) share a label
    groups: list[list[tuple[str, int]]] = []
    for name, f in kfs:
        for grp in groups:
            if np.linalg.norm(tr.wrist_pos[grp[0][1]] - tr.wrist_pos[f]) < 0.03:
                grp.append((name, f))
                break
        else:
            groups.append([(name, f)])
    for grp in groups:
        lab = tr.wrist_pos[grp[0][1]] + np.array([0.0, 0.0, 0.03])
        text = "\n".join(f"{name} {t[f]:.1f}s" for name, f in grp)
        ax.text(*lab, text, fontsize=7, ha="center", va="bottom", color="0.1",
                bbox=dict(boxstyle="round,pad=0.15", fc="white", ec="none", alpha=0.6))

    c, r = 0.5 * (lo + hi), hi - lo
    ax.set_xlim(lo[0], hi[0]); ax.set_ylim(lo[1], hi[1]); ax.set_zlim(lo[2], hi[2])
    ax.set_box_aspect(tuple(r))  # equal scaling: box sides proportional to the data ranges
    del c
    ax.set_xlabel("x [m]", fontsize=8, labelpad=1); ax.set_ylabel("y [m]", fontsize=8, labelpad=1)
    ax.set_zlabel("z [m]", fontsize=8, labelpad=1)
    ax.tick_params(labelsize=6, pad=0)
    ax.view_init(elev=22, azim=-58)
    ax.set_title("one demonstration: wrist path (colour: time), object centre (dashed),\n"
                 "hand skeleton (thumb red) and object at key frames", fontsize=9)
    cb = fig.colorbar(lc, ax=ax, shrink=0.45, pad=0.1, fraction=0.03, location="left")
    cb.set_label("time [s]", fontsize=7)
    cb.ax.tick_params(labelsize=6)
    lc.set_clim(0.0, t[-1])


def _panel_top(ax, trajs: list[Trajectory]):
    colors = [ax._get_lines.get_next_color() for _ in trajs]
    for j, (tr, c) in enumerate(zip(trajs, colors)):
        ax.plot(*tr.wrist_pos[:, :2].T, color=c, lw=1.4, label="wrist" if j == 0 else None)
        ax.plot(*tr.object_pos[:, :2].T, color=c, lw=1.2, ls="--", label="object" if j == 0 else None)
        ax.plot(*tr.wrist_pos[0, :2], "o", color=c, ms=5, mec="k", mew=0.5)
        ax.plot(*tr.object_pos[0, :2], "s", color=c, ms=5, mec="k", mew=0.5)
        wire = object_wireframe(tr.meta.object_name)
        if wire is not None:
            for f, a in ((0, 0.35), (tr.num_frames - 1, 0.2)):
                segs = wire @ tr.object_rot[f].T + tr.object_pos[f]
                from matplotlib.collections import LineCollection

                ax.add_collection(LineCollection(segs[:, :, :2], colors=c, linewidths=0.5, alpha=a))
    ax.plot([], [], "o", color="0.5", mec="k", mew=0.5, label="wrist start")
    ax.plot([], [], "s", color="0.5", mec="k", mew=0.5, label="object start")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x [m]", fontsize=8); ax.set_ylabel("y [m]", fontsize=8)
    ax.tick_params(labelsize=7)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=6, loc="best", framealpha=0.7)
    ax.set_title(f"top view, {len(trajs)} demonstrations\n(object outline faint at start and end)", fontsize=9)


def _panel_signals(axs, tr: Trajectory):
    t = np.arange(tr.num_frames) / tr.meta.fps
    g = grasp_interval(tr)
    flex = finger_flexion_deg(tr)
    series = [
        (tr.object_pos[:, 2] * 100.0, None, "object z [cm]"),
        (object_tilt_deg(tr), _rotation_from_start_deg(tr), "tilt [deg]"),
        (flex[:, 1:].mean(1), flex[:, 0], "flexion [deg]"),
    ]
    legends = [(None, None), ("z axis vs vertical", "rotation from start"), ("fingers (mean)", "thumb")]
    for ax, (a, b, label), names in zip(axs, series, legends):
        if g is not None:
            ax.axvspan(t[g[0]], t[g[1]], color="#ffd27f", alpha=0.35, lw=0)
        ax.plot(t, a, color="k", lw=1.1, label=names[0])
        if b is not None:
            ax.plot(t, b, color=_THUMB_COLOR if label.startswith("flex") else "tab:blue", lw=1.0, ls="--",
                    label=names[1])
        lo, hi = min(np.min(a), np.inf if b is None else np.min(b)), max(np.max(a), -np.inf if b is None else np.max(b))
        span = {"o": 5.0, "t": 10.0, "f": 20.0}[label[0]]  # a flat signal stays flat, not magnified noise
        if hi - lo < span:
            ax.set_ylim(0.5 * (lo + hi) - 0.6 * span, 0.5 * (lo + hi) + 0.6 * span)
        ax.set_ylabel(label, fontsize=7)
        ax.tick_params(labelsize=6)
        ax.grid(alpha=0.3)
    for ax in axs[1:]:
        ax.legend(fontsize=5.5, loc="best", framealpha=0.7)
    axs[0].set_title("first demonstration over time\n(shaded: grasped)", fontsize=9)
    axs[-1].set_xlabel("time [s]", fontsize=7)
    for ax in axs[:-1]:
        ax.tick_params(labelbottom=False)


def plot_trajectories(trajs: list[Trajectory], path, title: str = "", num_hands: int = 5) -> None:
    """Write a PNG to ``path`` (atomically): a 3-D view of ``trajs[0]`` with hands and object at key frames, a top
    view of all ``trajs``' wrist and object paths, and ``trajs[0]``'s object height, tilt and finger flexion.

    ``num_hands`` is kept for compatibility; the key frames are chosen by ``key_frames`` (at most 5).
    """
    import io

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.gridspec import GridSpec

    from dsr.io_utils import atomic_write_bytes

    del num_hands
    if not trajs:
        raise ValueError("trajs: expected at least one trajectory")
    fig = plt.figure(figsize=(14.5, 5.6))
    gs = GridSpec(3, 3, figure=fig, width_ratios=[1.55, 1.0, 0.8], wspace=0.28, hspace=0.12,
                  left=0.045, right=0.985, top=0.86, bottom=0.09)
    ax3 = fig.add_subplot(gs[:, 0], projection="3d")
    _panel_3d(ax3, trajs[0], plt.cm.viridis, fig)
    _panel_top(fig.add_subplot(gs[:, 1]), trajs)
    axs = [fig.add_subplot(gs[i, 2]) for i in range(3)]
    _panel_signals(axs, trajs[0])
    synth = " (SYNTHETIC scripted demonstrations)" if trajs[0].meta.synthetic else ""
    fig.suptitle((title or trajs[0].meta.task_text) + synth, fontsize=11)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100)
    plt.close(fig)
    atomic_write_bytes(path, buf.getvalue())
