"""The five task objects as MuJoCo primitives, in the object frame [m] (the shapes of dsr.data.demos / plot).

Each object is a list of geoms on one free body; the body frame is the object frame of the HOI data (the
reference's object poses are poses of this frame). ``rest_pose`` gives the pose it lies in on the table (z = 0)
before the task's yaw is applied. Shapes:

- bottle (Pringles can): a cylinder r 3.75 cm, 23 cm tall, axis = object z; it starts lying on its side, the
  axis along world y (across the robot's reach, so that the hand grasps it from above with the fingers forward).
- hammer: a 30 x 2.6 x 2.6 cm handle along x and a 3 x 11 x 3.6 cm head at x = +13.5 cm; the handle is
  lowered 5 mm so that handle and head both rest on the table. It rests with the handle along world y (the head
  at +y), across the robot's reach.
- watering_can: a cylinder body r 7 cm, 16 cm tall, a top handle (12 x 2 x 2.4 cm box on two posts) and a spout
  (a capsule from the body's side at +x, rising to (0.20, 0, 0.09)).
- book: a 24 x 17 x 3 cm box.
- bowl (concave): a bottom disc r 4.5 cm and a ring of 16 slanted wall boxes from r 4.5 cm at z -3 cm to the rim
  r 8 cm at z +3 cm.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["ObjectShape", "object_shape", "BOWL_WALL_SEGMENTS"]

BOWL_WALL_SEGMENTS = 16


@dataclass(frozen=True)
class ObjectShape:
    geoms: tuple  #: MJCF geom attribute strings (without mass), object frame
    mass_fractions: tuple  #: (G,) share of the object's mass per geom
    rest_pos: np.ndarray  #: (3,) object origin at rest on the table, before yaw/xy placement [m]
    rest_quat: np.ndarray  #: (4,) wxyz
    head_point: np.ndarray | None = None  #: hammer: the head's striking point (object frame)
    spout_point: np.ndarray | None = None  #: watering can: the spout tip (object frame)


def _f(x) -> str:
    return " ".join(repr(float(v)) for v in np.atleast_1d(np.asarray(x, float)))


def _cyl(r, h, pos=(0, 0, 0)):
    return f'type="cylinder" size="{_f([r, h])}" pos="{_f(pos)}"'


def _box(half, pos=(0, 0, 0), quat=(1, 0, 0, 0)):
    return f'type="box" size="{_f(half)}" pos="{_f(pos)}" quat="{_f(quat)}"'


def _capsule(p0, p1, r):
    return f'type="capsule" fromto="{_f(p0)} {_f(p1)}" size="{float(r)!r}"'


def object_shape(task: str, scale: float = 1.0) -> ObjectShape:
    """The object of ``task``, uniformly scaled by ``scale``."""
    s = float(scale)
    I = np.array([1.0, 0.0, 0.0, 0.0])
    if task == "bottle":
        r, h = 0.0375 * s, 0.115 * s
        side = np.array([np.cos(np.pi / 4), np.sin(np.pi / 4), 0.0, 0.0])  # RotX(90 deg): axis along world y
        return ObjectShape((_cyl(r, h),), (1.0,), np.array([0.0, 0.0, r]), side)
    if task == "hammer":
        handle = _box(np.array([0.15, 0.013, 0.013]) * s, np.array([0.0, 0.0, -0.005]) * s)
        head = _box(np.array([0.015, 0.055, 0.018]) * s, np.array([0.135, 0.0, 0.0]) * s)
        across = np.array([np.cos(np.pi / 4), 0.0, 0.0, np.sin(np.pi / 4)])  # RotZ(90 deg): handle along world y
        return ObjectShape((handle, head), (0.3, 0.7), np.array([0.0, 0.0, 0.018 * s]), across,
                           head_point=np.array([0.135, 0.0, -0.018]) * s)
    if task == "watering_can":
        body = _cyl(0.07 * s, 0.08 * s)
        handle = _box(np.array([0.06, 0.01, 0.012]) * s, np.array([0.0, 0.0, 0.12]) * s)
        posts = [_capsule(np.array([x, 0, 0.08]) * s, np.array([x, 0, 0.108]) * s, 0.008 * s) for x in (-0.05, 0.05)]
        spout = _capsule(np.array([0.06, 0.0, -0.03]) * s, np.array([0.20, 0.0, 0.09]) * s, 0.012 * s)
        across = np.array([np.cos(np.pi / 4), 0.0, 0.0, np.sin(np.pi / 4)])  # RotZ(90 deg): the spout toward +y
        return ObjectShape((body, handle, *posts, spout), (0.75, 0.07, 0.03, 0.03, 0.12),
                           np.array([0.0, 0.0, 0.08 * s]), across, spout_point=np.array([0.20, 0.0, 0.09]) * s)
    if task == "book":
        return ObjectShape((_box(np.array([0.12, 0.085, 0.015]) * s),), (1.0,), np.array([0.0, 0.0, 0.015 * s]), I)
    if task == "bowl":
        r0, r1, z0, z1, wall = 0.045 * s, 0.08 * s, -0.03 * s, 0.03 * s, 0.003 * s
        geoms = [_cyl(r0, wall, (0.0, 0.0, z0 + wall))]
        zw = z0 + 2.5 * wall  # the walls start just above the foot: only the disc rests on the table
        r0w = r0 + (r1 - r0) * (zw - z0) / (z1 - z0)
        foot_z = z0
        r0, z0 = r0w, zw
        slant = np.hypot(r1 - r0, z1 - z0)
        tilt = np.arctan2(r1 - r0, z1 - z0)  # the wall leans out by this from vertical
        rm = 0.5 * (r0 + r1)
        half_width = np.pi * rm / BOWL_WALL_SEGMENTS * 1.1  # a little overlap: no gap between the boxes
        for k in range(BOWL_WALL_SEGMENTS):
            a = 2 * np.pi * k / BOWL_WALL_SEGMENTS
            # box frame: z along the slant, x radial (thickness), y tangential; RotZ(a) RotY(tilt)
            qz = np.array([np.cos(a / 2), 0, 0, np.sin(a / 2)])
            qy = np.array([np.cos(tilt / 2), 0, np.sin(tilt / 2), 0])
            q = np.array([qz[0] * qy[0], -qz[3] * qy[2], qz[0] * qy[2], qz[3] * qy[0]])
            geoms.append(_box([wall, half_width, 0.5 * slant], (rm * np.cos(a), rm * np.sin(a), 0.5 * (z0 + z1)), q))
        n = len(geoms)
        return ObjectShape(tuple(geoms), (0.2,) + (0.8 / (n - 1),) * (n - 1), np.array([0.0, 0.0, -foot_z]), I)
    raise ValueError(f"task: unknown task {task!r}")
