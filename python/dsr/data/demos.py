"""A scripted, human-like demonstrator for the tasks (SYNTHETIC data: no motion capture exists).

Each demonstration: a reach from the canonical hand start pose to a pre-grasp above the object, a descent with
the fingers closing, the task motion, the release and a retreat. Keyframes of the wrist are joined by minimum-jerk
segments (positions lerped, rotations slerped with the minimum-jerk time scaling); the fingers follow closure
profiles on the parametric hand (``dsr.data.hand``). While grasped, the object moves rigidly with the wrist
(o_t = w_t T_ow^-1, with the grasp relation T_ow = o^-1 w fixed at the grasp); otherwise it rests on the table.

World frame: z up, the table top is z = 0, the person/robot sits on the -x side, objects lie near ``OBJECT_XY``.
Each task is scripted in a canonical frame (object at ``OBJECT_XY``, yaw 0); a demonstration is that script moved
by a planar transform (the initial yaw, a few cm of offset) plus seeded noise in timing, via points and keypoints.

The script is the task's ``demo.script`` (its YAML, dsr.tasks.registry): the five benchmark tasks' own, or
``pick_place``, a generic pick-and-place for any object (a mesh task's) parametrized by the ``demo`` keys and the
object's bounding box: a pinch across the object from above, a lift, a carry and a placement (docs/tasks.md).
"""
from __future__ import annotations

import numpy as np

from dsr.data.hand import FINGERTIP_KEYPOINTS, hand_keypoints
from dsr.data.poses import compose, interp_poses, invert, minimum_jerk, rot_z
from dsr.data.schema import Trajectory, TrajectoryMeta
from dsr.tasks.registry import TASK_NAMES, task_spec

__all__ = ["TASK_NAMES", "OBJECT_XY", "FPS", "KEYPOINT_NOISE_M", "canonical_start_pose", "make_demo", "make_task_demos"]

FPS = 30.0
#: the keypoints' sensor noise std [m] (dsr.data.config.DemoConfig.keypoint_noise_m)
KEYPOINT_NOISE_M = 0.0005
OBJECT_XY = np.array([0.55, 0.0])


def _frame(fingers, palm_normal) -> np.ndarray:
    """Wrist rotation from the finger direction (+z) and the palm normal (+x), in the world (a right hand:
    +y = z x x points to the thumb side)."""
    x = np.asarray(palm_normal, float).copy()
    x /= np.linalg.norm(x)
    z = np.asarray(fingers, float)
    z = z - np.dot(z, x) * x
    z /= np.linalg.norm(z)
    return np.stack([x, np.cross(z, x), z], axis=-1)


def _pitched_frame(heading: float, pitch: float) -> np.ndarray:
    """Wrist rotation of a hand over an object: the fingers at ``heading`` [rad] about world z and ``pitch``
    [rad] below the horizontal, the palm facing down and back toward the wrist (the book's and the bowl's)."""
    h, a = heading, pitch
    return _frame([np.cos(h) * np.cos(a), np.sin(h) * np.cos(a), -np.sin(a)],
                  [-np.cos(h) * np.sin(a), -np.sin(h) * np.sin(a), -np.cos(a)])


def _axis_rot(axis, angle) -> np.ndarray:
    from dsr import kernels

    a = np.asarray(axis, float) / np.linalg.norm(axis)
    return kernels.axis_angle_to_matrix(a * angle)


def canonical_start_pose() -> tuple[np.ndarray, np.ndarray]:
    """The fixed hand start pose (p (3,), R (3, 3)): 30 cm above the table, palm down, fingers forward (+x)."""
    return np.array([0.30, -0.20, 0.30]), _frame([1.0, 0.0, -0.15], [0.0, 0.0, -1.0])


#: How far the planned fingertip contacts sit inside the object's surface [m]: a firm grip compresses the finger
#: pads, and the robot's position-controlled fingers only press when their targets lie inside the object.
GRASP_SQUEEZE = 0.015
#: How far the pre-shape's fingertips stand off the surface [m] while the open hand arrives around the object.
GRASP_CLEARANCE = 0.015
#: Fingertip radius of the robot hand [m] (the planned tip centres stand this far off the surface, less the squeeze).
TIP_RADIUS = 0.012


def cylinder_pinch_tips(axis_x: float, axis_z: float, radius: float, finger_deg: float, thumb_deg: float,
                        thumb_y: float, finger_spread: float = 0.045, squeeze: float = GRASP_SQUEEZE) -> np.ndarray:
    """(4, 3) fingertip centres (thumb, index, middle, ring; wrist frame [m]) of an opposed pinch around a cylinder
    whose axis runs along the wrist's y at (x, z) = (axis_x, axis_z).

    Angles are about the axis, from the wrist's +z (the fingers' direction) toward +x (the palm normal): the
    fingers at ``finger_deg``, the thumb at ``thumb_deg`` (near 180: opposite them, on the wrist's side of the
    cylinder). Index, middle and ring sit at y = +spread, 0, -spread, the thumb at ``thumb_y``. The tip centres
    stand radius + TIP_RADIUS - squeeze from the axis; on a thin handle a squeeze past that puts a target beyond
    the axis, which only makes the position-controlled finger press harder.
    """
    rr = radius + TIP_RADIUS - squeeze

    def on(deg: float, y: float) -> np.ndarray:
        t = np.deg2rad(deg)
        return np.array([axis_x + rr * np.sin(t), y, axis_z + rr * np.cos(t)])

    return np.stack([on(thumb_deg, thumb_y), on(finger_deg, finger_spread), on(finger_deg, 0.0),
                     on(finger_deg, -finger_spread)])


#: The bottle's grasp from above, the can lying along the wrist's y (world y), palm on top of it: index, middle
#: and ring curl over to the far side of the can below its equator, and the thumb opposes them on the near side,
#: so that the pinch across the diameter lifts it (docs/tasks.md). Keys of ``cylinder_pinch_tips``.
BOTTLE_GRASP = dict(axis_x=0.0111 + 0.0375 + 0.002, axis_z=0.11, radius=0.0375, finger_deg=20.0, thumb_deg=155.0,
                    thumb_y=0.02)


#: The hammer's grasp from above: the palm over the handle, index, middle and ring over the handle's far side, the
#: thumb opposing them on the near side (a pinch across the 2.6 cm handle). ``grip_x``: the grasp's place along
#: the handle (object x; the head starts at +0.12, the centre of mass is at +0.0945). Chosen by kinematic
#: retargeting on the scripted demonstrations (docs/tasks.md): nearer the head the index finger meets it, and a
#: shallower squeeze does not hold the hammer through the strikes. The planned pose is not fully reachable: the
#: arm's last links and the fingers meet the table about 2 cm above it, so the fingertips pinch the handle's
#: upper edges.
HAMMER_GRASP = dict(grip_x=0.04, axis_x=0.035, axis_z=0.12, radius=0.013, finger_deg=20.0, thumb_deg=170.0,
                    thumb_y=0.02, finger_spread=0.04, squeeze=0.03)


#: The watering can's grasp from above on its top handle (a 2.2 cm bar along the wrist's y): index, middle and
#: ring curl over the handle's far side and under it, the thumb opposes them on the near side (docs/data.md).
WATERING_CAN_GRASP = dict(axis_x=0.035, axis_z=0.11, radius=0.011, finger_deg=45.0, thumb_deg=170.0, thumb_y=0.0,
                          finger_spread=0.028)


#: The book's grasp from above, a span pinch across its 17 cm width: the hand pitched down by ``pitch_deg`` (the
#: fingers' angle below the horizontal), index, middle and ring on the far side face and the thumb on the near one,
#: the pinch line along the book's short axis, both at the faces' mid-height (the book's mid-plane, ``axis_x``,
#: ``axis_z`` in the wrist frame; ``radius``: its half width). The hand's span sets the pitch: the widest
#: thumb-to-middle-finger opening along a line at 0 / 15 / 25 deg below the palm's plane is 18.9 / 23.1 / 26.6 cm
#: (fingertip FK over the joint limits), and the pre-shape needs 22.4 cm. ``heading_deg``: the fingers' direction
#: about world z in the script's frame, the book lying across it. The arm IK, started from its home configuration
#: at the canonical start pose, reaches the pitched hand with the fingers 10-70 deg to the right of forward and
#: loses it toward the left (kinematic retargeting lifts the book at headings -70 ... -10 deg and at none of
#: 0 ... 10), so the script's heading is that range's middle and its demonstrations spread +/-30 deg about it.
#: ``finger_deg`` = -``pitch_deg`` and ``thumb_deg`` = 180 - ``pitch_deg``: the pinch line horizontal.
BOOK_GRASP = dict(pitch_deg=25.0, heading_deg=-40.0, axis_x=0.07, axis_z=0.135, radius=0.085, finger_deg=-25.0,
                  thumb_deg=155.0, thumb_y=0.04, finger_spread=0.045)


#: The bowl's grasp from above, a span pinch across it as the book's: the hand pitched down by ``pitch_deg``, the
#: fingers heading ``heading_deg`` (about world z in the script's frame), index, middle and ring on the outer
#: wall's far side and the thumb on its near side, ``thumb_y`` to the thumb side. ``pinch_z``: the pinch line's
#: height in the object frame (the rim's top is at +0.03); ``axis_x``, ``axis_z``: the bowl's axis at that height
#: in the wrist frame. The fingers sit on the wall's circle ``finger_spread`` apart. Chosen by kinematic
#: retargeting on augmented demonstrations (docs/tasks.md): a pinch 0.6 cm below the rim lifts the bowl where
#: one 1.8 cm below it tips it, and the arm keeps the pitched hand at headings about -60 deg, not at the book's -40.
BOWL_GRASP = dict(pitch_deg=25.0, heading_deg=-60.0, pinch_z=0.024, axis_x=0.07, axis_z=0.126, thumb_y=0.04,
                  finger_spread=0.04)

#: The share of its grasp closure by which a finger's tip reaches the pre-shape, per script (default 0.5: when the
#: wrist arrives at the grasp pose). The bowl's and the watering can's fingers come down beside a rim or a handle,
#: so they take the pre-shape by the pre-grasp (0.15, the closure there): half-way between the open hand and the
#: pre-shape they land on it.
PRESHAPE_AT = {"bowl": 0.15, "watering_can": 0.15}


def _bowl_tips(o_p: np.ndarray, w: tuple, grasp: dict) -> np.ndarray:
    """(2, 4, 3) the bowl grasp's pre-shape and contacts in the wrist frame (thumb, index, middle, ring), for the
    bowl at rest at ``o_p`` (upright) and the wrist pose ``w`` (p, R)."""
    from dsr.tasks.objects import bowl_outer_wall

    h = np.deg2rad(grasp["heading_deg"])
    radius, tilt = bowl_outer_wall(grasp["pinch_z"])
    centre = o_p + np.array([0.0, 0.0, grasp["pinch_z"]])
    u = np.array([np.cos(h), np.sin(h), 0.0])  # the fingers' heading, the pinch line
    v = w[1][:, 1] - np.dot(w[1][:, 1], u) * u  # the wrist's thumb side, horizontal
    v /= np.linalg.norm(v)
    s, ty = grasp["finger_spread"], grasp["thumb_y"]
    # on the wall's circle: the thumb on the near side, the fingers on the far side (lateral offset, along u)
    sites = [(ty, -1.0), (s, 1.0), (0.0, 1.0), (-s, 1.0)]
    pre, contact = [], []
    for lateral, side in sites:
        radial = side * np.sqrt(radius**2 - lateral**2) * u + lateral * v
        n = np.cos(tilt) * radial / radius - np.sin(tilt) * np.array([0.0, 0.0, 1.0])  # outward and down
        # the tips close horizontally, not along the normal: a squeeze along it pushes the bowl up out of the
        # pinch, and a closing with an upward part drags the wall up and tips the bowl; the horizontal one stays
        # 30 deg off the normal, inside the fingertips' friction cone (45 deg)
        touch = centre + radial + TIP_RADIUS * n
        pre.append(touch + GRASP_CLEARANCE * radial / radius)
        contact.append(touch - GRASP_SQUEEZE * radial / radius)
    return np.stack([(np.asarray(tips) - w[0]) @ w[1] for tips in (pre, contact)])  # world -> wrist: R^T (p - w)


def _planned_tips(grasp: dict) -> np.ndarray:
    """(2, 4, 3) the pre-shape (GRASP_CLEARANCE off the surface) and the contacts of a pinch grasp dict (the
    ``cylinder_pinch_tips`` keys; others are ignored)."""
    keys = ("axis_x", "axis_z", "radius", "finger_deg", "thumb_deg", "thumb_y", "finger_spread", "squeeze")
    pinch = {k: v for k, v in grasp.items() if k in keys}
    return np.stack([cylinder_pinch_tips(**{**pinch, "squeeze": -GRASP_CLEARANCE}), cylinder_pinch_tips(**pinch)])


#: The generic pick-and-place's grasp from above (``demo.script: pick_place``): palm down, the fingers forward
#: (+x) over the object's far side, the thumb opposing them on the near side, a pinch across the object along
#: world x. ``reach``: the pinch's centre along the fingers from the wrist [m] (the bottle's and the watering
#: can's 11 cm); ``palm``: the palm's surface below the wrist origin [m] (the bottle grasp's 1.11 cm) and
#: ``clearance`` above the object's top; ``max_depth``: a default pinch at most this far below the top [m];
#: ``closure``: the bottle grasp's.
PICK_PLACE_GRASP = dict(reach=0.11, palm=0.0111, clearance=0.002, max_depth=0.05,
                        closure=(0.55, 0.6, 0.62, 0.64, 0.66))


def _pick_place(cfg, rng: np.random.Generator, o: tuple):
    """The generic pick-and-place script of ``cfg`` (a TaskConfig) with the object at rest pose ``o`` (p, R), in
    the canonical frame (the returns of ``_script``).

    The grasp comes from the ``demo`` keys and the object's bounding box at rest (dsr.tasks.objects): the pinch
    closes around ``demo.grasp_center`` (default: the box's centre, at most ``max_depth`` below its top) across
    ``demo.grasp_width`` (default: the box's x extent); the object is lifted by ``demo.lift_height``, carried to
    ``demo.place_offset`` (default: the target region's centre, else its start) and put down in its rest
    orientation.
    """
    from dsr.tasks.objects import object_bounds, task_object

    j = lambda s: rng.uniform(-s, s)  # noqa: E731  (via-point jitter)
    d, g = cfg.demo, PICK_PLACE_GRASP
    op, R0 = o
    lo, hi = object_bounds(task_object(cfg))
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
    world = corners @ R0.T + op  # the box at rest, in the canonical frame
    wlo, whi = world.min(axis=0), world.max(axis=0)
    if d.grasp_center is None:
        c = 0.5 * (wlo + whi)
        c[2] = max(c[2], whi[2] - g["max_depth"])
    else:
        c = op + R0 @ np.asarray(d.grasp_center, float)
    width = d.grasp_width or float(whi[0] - wlo[0])
    wrist_z = whi[2] + g["palm"] + g["clearance"]
    depth = wrist_z - c[2]  # the pinch's depth below the wrist, along the palm normal
    R_w = _frame([1, 0, 0], [0, 0, -1])  # palm down, fingers forward (+x)
    w = (c - R_w @ np.array([depth, 0.0, g["reach"]]), R_w)
    spread = min(0.045, 0.35 * float(whi[1] - wlo[1]))
    tips = _planned_tips(dict(axis_x=depth, axis_z=g["reach"], radius=0.5 * width, finger_deg=0.0,
                              thumb_deg=180.0, thumb_y=0.0, finger_spread=spread))
    if d.place_offset is not None:
        place_xy = np.asarray(d.place_offset, float)
    elif max(cfg.target.region_half) > 0:
        place_xy = np.asarray(cfg.target.region_center[:2], float) - OBJECT_XY
    else:
        place_xy = np.zeros(2)
    lift = op + [-0.02 + j(0.01), j(0.01), d.lift_height + j(0.01)]
    place = op + [place_xy[0] + j(0.01), place_xy[1] + j(0.01), 0.0]
    keys = [(0.9, lift, R0), (1.1, place + [0, 0, 0.5 * d.lift_height], R0), (0.6, place, R0)]
    return o, w, np.array(g["closure"]), keys, np.array([0, 0, 0.10]), tips


def _script(task, rng: np.random.Generator):
    """The task (a registered name or a TaskConfig) in the canonical frame: object rest pose, grasp wrist pose,
    object keyframes while grasped; the script is the task's ``demo.script``.

    Returns (o_rest (p, R), w_grasp (p, R), closure at grasp (5,), grasped_keys: list of (duration, p, R) object
    poses after the grasp, the last one resting on the table), approach offset (3,) world), planned fingertips
    ((2, 4, 3) wrist frame, thumb/index/middle/ring: the pre-shape around the object, then the contacts; or None:
    the parametric hand's closure alone).
    """
    cfg = task_spec(task) if isinstance(task, str) else task
    task = cfg.demo.script
    if task == "pick_place":
        from dsr import kernels
        from dsr.tasks.objects import task_object

        shape = task_object(cfg)
        o = (np.array([*OBJECT_XY, float(shape.rest_pos[2])]), kernels.quat_to_matrix(np.asarray(shape.rest_quat)))
        return _pick_place(cfg, rng, o)
    j = lambda s: rng.uniform(-s, s)  # noqa: E731  (via-point jitter)
    x0, y0 = OBJECT_XY
    I = np.eye(3)
    if task == "bottle":
        R0 = _axis_rot([1, 0, 0], np.pi / 2)  # lying on its side, axis along world y (dsr.tasks.objects)
        o = (np.array([x0, y0, 0.0375]), R0)
        g = BOTTLE_GRASP
        # palm down on the can's top, fingers forward (+x) over its far side; the can axis along the wrist's y
        R_w = _frame([1, 0, 0], [0, 0, -1])
        w = (o[0] - R_w @ np.array([g["axis_x"], 0.0, g["axis_z"]]), R_w)
        closure = np.array([0.55, 0.6, 0.62, 0.64, 0.66])
        lift = np.array([x0 - 0.04 + j(0.01), y0 + j(0.01), 0.21 + j(0.015)])
        place = np.array([x0 - 0.02 + j(0.01), y0 - 0.03 + j(0.01), 0.115])
        # upright by a quarter turn about world x, thumb down (the wrist pronates, the palm ends facing -y: turning
        # the other way runs the Panda's last joint into its limit)
        keys = [(0.9, lift, R0), (1.1, lift + [0, 0, 0.02], I), (0.8, place + [0, 0, 0.03], I), (0.5, place, I)]
        return o, w, closure, keys, np.array([0, 0, 0.10]), _planned_tips(g)
    if task == "hammer":
        R0 = rot_z(np.pi / 2)[0]  # the handle along world y, the head at +y, its striking face down (dsr.tasks.objects)
        o = (np.array([x0, y0, 0.018]), R0)
        g = HAMMER_GRASP
        grip_obj = np.array([g["grip_x"], 0.0, -0.005])  # the handle's axis at the grasp, object frame
        grip = o[0] + R0 @ grip_obj
        # palm down on the handle, fingers forward (+x) over its far side, the thumb toward the head
        R_w = _frame([1, 0, 0], [0, 0, -1])
        w = (grip - R_w @ np.array([g["axis_x"], 0.0, g["axis_z"]]), R_w)
        closure = np.array([0.6, 0.72, 0.75, 0.77, 0.78])

        def about_grip(angle, z, dx=0.0):  # the hammer pitched by angle about the grip's x axis, grip at height z
            R = _axis_rot([1, 0, 0], angle) @ R0
            return np.array([grip[0] + dx, grip[1], z]) - R @ grip_obj, R

        keys = [(0.8, *about_grip(0.0, 0.17 + j(0.01), -0.02))]
        for _ in range(3):  # raise the head, then strike down
            keys += [(0.45 + j(0.05), *about_grip(np.deg2rad(45 + j(5)), 0.20 + j(0.01), -0.02)),
                     (0.22 + j(0.02), *about_grip(np.deg2rad(-18 + j(3)), 0.13 + j(0.005), -0.02))]
        keys += [(0.7, *about_grip(0.0, 0.17, -0.02)), (0.8, o[0] + [0, 0, 0.05], R0), (0.5, o[0], R0)]
        return o, w, closure, keys, np.array([0, 0, 0.10]), _planned_tips(g)
    if task == "watering_can":
        R0 = rot_z(np.pi / 2)[0]  # the handle along world y, the spout toward +y (dsr.tasks.objects)
        o = (np.array([x0, y0, 0.08]), R0)
        closure = np.array([0.6, 0.7, 0.72, 0.74, 0.75])
        # lifted 22 cm before the pour: lower, the tilted can's wrist poses leave the arm's reach (a 13 cm lift: 87 % of
        # the frames within 1 cm and 5 deg, 22 cm: 94 %; tests/sim/test_reachability.py, docs/data.md)
        lift = o[0] + [-0.03 + j(0.01), j(0.01), 0.22 + j(0.01)]
        handle = np.array([0, 0, 0.12])
        tilt = _axis_rot([1, 0, 0], -np.deg2rad(38 + j(4)))  # the spout (+y) down: about world x, thumb down
        pour = lift + handle - tilt @ handle
        keys = [(1.0, lift, R0), (0.9, pour, tilt @ R0), (1.0, pour + [0, 0, j(0.005)], tilt @ R0), (0.9, lift, R0),
                (0.8, o[0] + [0, 0, 0.03], R0), (0.5, o[0] + [j(0.01), j(0.01), 0], R0)]
        g = WATERING_CAN_GRASP
        # palm down on the top handle, fingers forward over its far side and under it, the thumb on the near side
        R_w = _frame([1, 0, 0], [0, 0, -1])
        w = (o[0] + handle - R_w @ np.array([g["axis_x"], 0.0, g["axis_z"]]), R_w)
        # the pre-grasp 4 cm beyond the handle: from straight above, the arm's lag puts the fingers on its top
        return o, w, closure, keys, np.array([0.04, 0.0, 0.10]), _planned_tips(g)
    if task == "book":
        g = BOOK_GRASP
        h, a = np.deg2rad(g["heading_deg"]), np.deg2rad(g["pitch_deg"])
        # lying flat, its short axis along the fingers' heading (the task's initial yaw range is set to match)
        R0 = rot_z(h + np.pi / 2)[0]
        o = (np.array([x0, y0, 0.015]), R0)
        # the palm over the book, the fingers along its short axis and pitched down onto the far side face
        R_w = _pitched_frame(h, a)
        w = (o[0] - R_w @ np.array([g["axis_x"], 0.0, g["axis_z"]]), R_w)
        closure = np.array([0.75, 0.45, 0.45, 0.47, 0.5])
        lift = o[0] + [-0.03 + j(0.01), 0.05 + j(0.01), 0.15 + j(0.01)]
        place = o[0] + [-0.05 + j(0.01), 0.23 + j(0.01), 0]  # the target region's centre (docs/tasks.md)
        R_place = rot_z(np.deg2rad(j(5)))[0] @ R0
        keys = [(0.9, lift, R0), (1.1, place + [0, 0, 0.08], R_place), (0.6, place, R_place)]
        # the pre-grasp above and behind the grasp, along the fingers' heading
        approach = rot_z(h)[0] @ np.array([-0.03, 0.0, 0.10])
        return o, w, closure, keys, approach, _planned_tips(g)
    if task == "bowl":
        g = BOWL_GRASP
        h, a = np.deg2rad(g["heading_deg"]), np.deg2rad(g["pitch_deg"])
        o = (np.array([x0, y0, 0.03]), I)
        # the palm over the rim's near side, the fingers along the heading and pitched down across the bowl
        R_w = _pitched_frame(h, a)
        w = (o[0] + [0.0, 0.0, g["pinch_z"]] - R_w @ np.array([g["axis_x"], 0.0, g["axis_z"]]), R_w)
        closure = np.array([0.75, 0.45, 0.45, 0.47, 0.5])
        lift = o[0] + [-0.03 + j(0.01), 0.04 + j(0.01), 0.14 + j(0.01)]
        place = o[0] + [-0.04 + j(0.01), 0.25 + j(0.01), 0]
        keys = [(0.9, lift, I), (1.1, place + [0, 0, 0.06], I), (0.6, place, I)]
        approach = rot_z(h)[0] @ np.array([-0.03, 0.0, 0.10])
        return o, w, closure, keys, approach, _bowl_tips(o[0], w, g)
    raise ValueError(f"{cfg.path or cfg.name}: demo.script: expected one of the scripts, got {task!r}")


def make_demo(task: str, yaw: float, seed: int, offset_xy=(0.0, 0.0), fps: float = FPS,
              keypoint_noise_m: float = KEYPOINT_NOISE_M) -> Trajectory:
    """One synthetic demonstration of ``task`` (a registered task with a ``demo.script``) with initial object yaw
    ``yaw`` [rad], deterministic in ``seed``; its keypoints carry i.i.d. Gaussian noise of std
    ``keypoint_noise_m`` [m] (0: the noise-free twin, every other draw the same)."""
    if not (np.isfinite(keypoint_noise_m) and keypoint_noise_m >= 0):
        raise ValueError(f"keypoint_noise_m: expected a finite std >= 0 [m], got {keypoint_noise_m!r}")
    rng = np.random.default_rng(seed)
    spec = task_spec(task)
    if spec.demo.script is None:
        raise ValueError(f"{spec.path}: demo.script: task {task!r} has no scripted demonstration (null); set one "
                         f"of the scripts (pick_place: docs/tasks.md) or import recordings with `dsr data import`")
    (op, oR), (wp, wR), closure, keys, approach, grasp_tips = _script(spec, rng)
    # the planar transform placing the canonical script: yaw about the object's vertical axis, then offset
    Rg = rot_z(yaw)[0]
    pivot = np.array([*OBJECT_XY, 0.0])
    bg = pivot + np.array([*offset_xy, 0.0]) - Rg @ pivot
    G = lambda p, R: (Rg @ p + bg, Rg @ R)  # noqa: E731
    op, oR = G(op, oR)
    wp, wR = G(wp, wR)
    T_ow_p, T_ow_R = compose(*invert(op, oR), wp, wR)  # wrist in the object frame, fixed while grasped
    tscale = rng.uniform(0.9, 1.1)
    sp, sR = canonical_start_pose()
    sp = sp + rng.normal(0, 0.01, 3)
    open_c = np.zeros(5)
    pre = wp + Rg @ approach + rng.normal(0, 0.01, 3)
    # wrist keyframes: (duration of the segment ending here [s], p, R, closure, grasped during the segment)
    kf = [(0.0, sp, sR, open_c, False), (1.3 * tscale, pre, wR, 0.15 * closure, False),
          (0.7 * tscale, wp, wR, 0.5 * closure, False), (0.35 * tscale, wp, wR, closure, False)]
    for dur, p, R in keys:
        p, R = G(np.asarray(p, float), R)
        kp, kR = compose(p, R, T_ow_p, T_ow_R)
        kf.append((dur * tscale, kp, kR, closure, True))
    rel_p, rel_R = kf[-1][1], kf[-1][2]
    back = rel_p + rel_R @ np.array([-0.07, 0.0, -0.05]) + [0, 0, 0.06]
    if grasp_tips is None:
        kf.append((0.35 * tscale, rel_p, rel_R, 0.2 * closure, False))  # release in place
        # retreat away from the palm (-x) and back along the fingers (-z), then up: never through the object
        kf.append((0.8 * tscale, back, rel_R, open_c, False))
    else:
        # release in place to the pre-shape (half closure), which clears the object; leave away from the palm
        # first, so that fingers wrapped around the object's far side do not drag it back, then as above
        kf.append((0.35 * tscale, rel_p, rel_R, 0.5 * closure, False))
        kf.append((0.4 * tscale, rel_p + rel_R @ np.array([-0.07, 0.0, 0.0]), rel_R, 0.4 * closure, False))
        kf.append((0.5 * tscale, back, rel_R, open_c, False))

    times = np.round(np.cumsum([k[0] for k in kf]) * fps) / fps  # keyframes on frames: exact rest poses
    T = int(np.floor(times[-1] * fps)) + 1
    t = np.arange(T) / fps
    seg = np.clip(np.searchsorted(times, t, side="right") - 1, 0, len(kf) - 2)
    tau = (t - times[seg]) / (times[seg + 1] - times[seg])
    s = minimum_jerk(tau)
    P = np.stack([k[1] for k in kf]); Rk = np.stack([k[2] for k in kf]); C = np.stack([k[3] for k in kf])
    w_p, w_R = interp_poses(P[seg], Rk[seg], P[seg + 1], Rk[seg + 1], s)
    clo = C[seg] + s[:, None] * (C[seg + 1] - C[seg])
    # a little physiological tremor on the free reach only (zero at its ends, so the grasp stays exact)
    reach = seg == 0
    env = np.where(reach, np.sin(np.pi * np.clip(tau, 0, 1)) ** 2, 0.0)
    freq, phase, amp = rng.uniform(0.4, 1.2, 3), rng.uniform(0, 2 * np.pi, 3), rng.uniform(0.002, 0.006, 3)
    w_p = w_p + env[:, None] * amp * np.sin(2 * np.pi * freq * t[:, None] + phase)

    flags = np.array([k[4] for k in kf])
    grasped = flags[seg + 1] | (flags[seg] & (tau == 0.0))  # a frame on a grasped keyframe is grasped
    g_idx = np.flatnonzero(grasped)
    o_p = np.repeat(op[None], T, 0)
    o_R = np.repeat(oR[None], T, 0)
    Tinv_p, Tinv_R = invert(T_ow_p, T_ow_R)
    carried_p, carried_R = compose(w_p, w_R, Tinv_p, Tinv_R)
    o_p[g_idx], o_R[g_idx] = carried_p[g_idx], carried_R[g_idx]
    after = np.arange(T) > g_idx[-1]
    o_p[after], o_R[after] = carried_p[g_idx[-1]], carried_R[g_idx[-1]]

    kp = hand_keypoints(clo)
    if grasp_tips is not None:
        # planned fingertips: as a finger closes (its closure over the grasp's, 0..1) its tip moves from the
        # parametric hand's to the pre-shape (by half closure, when the wrist arrives at the grasp pose) and then
        # onto its contact, so that no finger comes down on the object on the way in
        fingers = np.array([0, 1, 2, 3])  # thumb, index, middle, ring: the closure columns of the four tips
        frac = np.clip(clo[:, fingers] / closure[fingers], 0.0, 1.0)[..., None]
        at = PRESHAPE_AT.get(spec.demo.script, 0.5)
        to_pre, to_contact = np.clip(frac / at, 0.0, 1.0), np.clip(2.0 * frac - 1.0, 0.0, 1.0)
        pre, contact = grasp_tips
        tips = (1.0 - to_pre) * kp[:, FINGERTIP_KEYPOINTS] + to_pre * pre
        kp[:, FINGERTIP_KEYPOINTS] = (1.0 - to_contact) * tips + to_contact * contact
    kp = kp + keypoint_noise_m * rng.standard_normal((T, 25, 3))  # drawn at any std: the stream stays the same
    meta = TrajectoryMeta(task_text=spec.text, object_name=spec.object_name, fps=fps,
                          symmetry_axis=None if spec.symmetry_axis is None else np.array(spec.symmetry_axis, float),
                          source="scripted-demonstrator", synthetic=True,
                          extra={"task": task, "initial_yaw_rad": float(yaw), "seed": int(seed),
                                 "offset_xy": [float(v) for v in offset_xy],
                                 "grasp_frames": [int(g_idx[0]), int(g_idx[-1])]})
    return Trajectory(w_p, w_R, o_p, o_R, kp, meta)


def make_task_demos(task: str, num: int = 7, seed: int = 0, yaw_range_deg: float = 30.0,
                    keypoint_noise_m: float = KEYPOINT_NOISE_M) -> list[Trajectory]:
    """``num`` demonstrations with initial yaws spread over +/- yaw_range_deg (jittered), deterministic in seed
    (and in the task's seed stream: its benchmark index, else a number from its name); ``keypoint_noise_m``: as
    in make_demo."""
    rng = np.random.default_rng([seed, task_spec(task).seed_stream])
    yaws = np.deg2rad(np.linspace(-yaw_range_deg, yaw_range_deg, num) + rng.uniform(-3, 3, num))
    offsets = rng.uniform(-0.02, 0.02, (num, 2))
    seeds = rng.integers(0, 2**31, num)
    return [make_demo(task, float(y), int(sd), tuple(off), keypoint_noise_m=keypoint_noise_m)
            for y, sd, off in zip(yaws, seeds, offsets)]
