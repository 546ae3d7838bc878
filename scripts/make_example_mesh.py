"""Write the example task's mesh: a mug (a cylinder cup with a handle) as a watertight OBJ, deterministically.

    python scripts/make_example_mesh.py [--out configs/tasks/meshes/mug.obj]

The mug stands on z = 0 with its axis along z (the object frame of configs/tasks/mug.yaml): an 8 cm wide,
9.5 cm tall cup with 4 mm walls and a 6 mm bottom, and a round handle (9 mm thick) on its +y side. Two closed,
outward-oriented triangle shells (the cup, the handle: the handle's ends sit inside the cup's wall), 400 triangles
in all. MuJoCo draws the mesh as it is and collides with its convex hull (docs/tasks.md, "Collision geometry").
The same run writes the same bytes.
"""
from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

RADIUS, WALL, HEIGHT, BOTTOM = 0.04, 0.004, 0.095, 0.006  # the cup [m]
SEGMENTS = 24  # around the cup
HANDLE_ARC_Y, HANDLE_ARC_Z, HANDLE_ARC_R, HANDLE_TUBE_R = 0.0436, 0.05, 0.028, 0.0045  # [m]
HANDLE_OVERSHOOT = 0.2  # [rad] the handle's arc runs this far past the vertical at both ends, back into the wall
HANDLE_STEPS, HANDLE_SIDES = 12, 8


def _ring(r: float, z: float, n: int) -> np.ndarray:
    a = 2 * np.pi * np.arange(n) / n
    return np.stack([r * np.cos(a), r * np.sin(a), np.full(n, z)], axis=1)


def cup() -> tuple[np.ndarray, list]:
    """The cup's vertices and outward triangles (0-based)."""
    n, r_in = SEGMENTS, RADIUS - WALL
    ob, ot = _ring(RADIUS, 0.0, n), _ring(RADIUS, HEIGHT, n)  # outer bottom / top
    it, ib = _ring(r_in, HEIGHT, n), _ring(r_in, BOTTOM, n)  # inner top / bottom
    v = np.concatenate([ob, ot, it, ib, [[0.0, 0.0, 0.0], [0.0, 0.0, BOTTOM]]])
    OB, OT, IT, IB, C0, C1 = 0, n, 2 * n, 3 * n, 4 * n, 4 * n + 1
    f = []
    for i in range(n):
        k = (i + 1) % n
        f += [(OB + i, OB + k, OT + k), (OB + i, OT + k, OT + i)]  # outer wall, normals out
        f += [(IB + i, IT + k, IB + k), (IB + i, IT + i, IT + k)]  # inner wall, normals toward the axis
        f += [(IT + i, OT + i, OT + k), (IT + i, OT + k, IT + k)]  # rim, normals up
        f += [(C0, OB + k, OB + i)]  # outer bottom, normal down
        f += [(C1, IB + i, IB + k)]  # the inside's floor, normal up
    return v, f


def handle() -> tuple[np.ndarray, list]:
    """The handle's vertices and outward triangles (0-based): a tube along an arc in the y-z plane, capped."""
    th = np.linspace(-HANDLE_OVERSHOOT, np.pi + HANDLE_OVERSHOOT, HANDLE_STEPS + 1)
    centre = np.stack([np.zeros_like(th), HANDLE_ARC_Y + HANDLE_ARC_R * np.sin(th),
                       HANDLE_ARC_Z + HANDLE_ARC_R * np.cos(th)], axis=1)
    normal = np.stack([np.zeros_like(th), np.sin(th), np.cos(th)], axis=1)  # away from the arc's centre
    binormal = np.array([1.0, 0.0, 0.0])
    phi = 2 * np.pi * np.arange(HANDLE_SIDES) / HANDLE_SIDES
    rings = (centre[:, None] + HANDLE_TUBE_R * (np.cos(phi)[None, :, None] * normal[:, None]
                                                + np.sin(phi)[None, :, None] * binormal))
    v = np.concatenate([rings.reshape(-1, 3), centre[[0, -1]]])
    m, s = HANDLE_SIDES, HANDLE_STEPS
    at = lambda j, k: j * m + k % m  # noqa: E731
    f = []
    for j in range(s):
        for k in range(m):
            f += [(at(j, k), at(j, k + 1), at(j + 1, k + 1)), (at(j, k), at(j + 1, k + 1), at(j + 1, k))]
    c_start, c_end = len(v) - 2, len(v) - 1
    f += [(c_start, at(0, k + 1), at(0, k)) for k in range(m)]
    f += [(c_end, at(s, k), at(s, k + 1)) for k in range(m)]
    # orient every triangle outward: the tube's away from its centre line, the caps' along the tube's ends
    tangent = np.diff(centre, axis=0)
    out = []
    for tri in f:
        p = v[list(tri)]
        nrm = np.cross(p[1] - p[0], p[2] - p[0])
        if c_start in tri:
            away = -tangent[0]
        elif c_end in tri:
            away = tangent[-1]
        else:
            j = min(tri) // m
            away = p.mean(axis=0) - 0.5 * (centre[j] + centre[min(j + 1, s)])
        out.append(tri if np.dot(nrm, away) > 0 else (tri[0], tri[2], tri[1]))
    return v, out


def signed_volume(v: np.ndarray, f: list) -> float:
    """The enclosed volume of a closed shell [m^3] (positive for outward triangles)."""
    p = v[np.asarray(f)]
    return float(np.einsum("ij,ij->i", p[:, 0], np.cross(p[:, 1], p[:, 2])).sum() / 6.0)


def obj_text() -> str:
    parts = [cup(), handle()]
    lines = ["# mug: an example task object (scripts/make_example_mesh.py); metres, z up, standing on z = 0",
             f"# {sum(len(v) for v, _ in parts)} vertices, {sum(len(f) for _, f in parts)} triangles: the cup and "
             "the handle, two closed shells"]
    base = 0
    for name, (v, f) in zip(("cup", "handle"), parts):
        assert signed_volume(v, f) > 0, name
        lines.append(f"o {name}")
        lines += [f"v {x:.6f} {y:.6f} {z:.6f}" for x, y, z in v]
        lines += [f"f {a + 1 + base} {b + 1 + base} {c + 1 + base}" for a, b, c in f]
        base += len(v)
    return "\n".join(lines).replace("-0.000000", "0.000000") + "\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", default=str(Path(__file__).resolve().parents[1] / "configs" / "tasks" / "meshes" /
                                         "mug.obj"))
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(obj_text())
    print(f"wrote {out} ({out.stat().st_size} bytes)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
