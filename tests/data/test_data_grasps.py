"""The demonstrator's planned pinch grasps (bottle, hammer, watering can, book, bowl): geometry, reachability, and
that the robot lifts the objects with them."""
import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from dsr import kernels
from dsr.data import demos
from dsr.data.hand import FINGERTIP_KEYPOINTS, hand_keypoints
from dsr.tasks.objects import bowl_outer_wall


def _direction(deg: float) -> np.ndarray:
    """Unit vector (x, z) in the wrist frame at ``deg`` about the axis, from +z toward +x."""
    return np.array([np.sin(np.deg2rad(deg)), np.cos(np.deg2rad(deg))])


@settings(max_examples=50, deadline=None)
@given(axis_x=st.floats(0.02, 0.08), axis_z=st.floats(0.05, 0.15), radius=st.floats(0.01, 0.06),
       finger_deg=st.floats(-40, 40), thumb_deg=st.floats(140, 220), thumb_y=st.floats(-0.05, 0.05),
       squeeze=st.floats(-0.02, 0.04))
def test_pinch_tips_lie_on_the_squeezed_circle(axis_x, axis_z, radius, finger_deg, thumb_deg, thumb_y, squeeze):
    tips = demos.cylinder_pinch_tips(axis_x, axis_z, radius, finger_deg, thumb_deg, thumb_y, squeeze=squeeze)
    assert tips.shape == (4, 3)
    offset = tips[:, [0, 2]] - [axis_x, axis_z]  # in the plane normal to the axis (the wrist's y)
    reach = radius + demos.TIP_RADIUS - squeeze  # signed: a squeeze past the axis puts the target beyond it
    np.testing.assert_allclose(offset[0], reach * _direction(thumb_deg), atol=1e-12)
    for k in (1, 2, 3):
        np.testing.assert_allclose(offset[k], reach * _direction(finger_deg), atol=1e-12)
    np.testing.assert_allclose(tips[:, 1], [thumb_y, 0.045, 0.0, -0.045], atol=1e-12)


GRASPS = {"bottle": demos.BOTTLE_GRASP, "hammer": demos.HAMMER_GRASP, "watering_can": demos.WATERING_CAN_GRASP,
          "book": demos.BOOK_GRASP}


@pytest.mark.parametrize("task", list(GRASPS))
def test_planned_grasp_is_opposed(task):
    """The thumb pushes against the fingers (their directions about the axis more than 120 deg apart), and the
    pre-shape stands GRASP_CLEARANCE + squeeze farther out than the contacts, along the same directions."""
    g = GRASPS[task]
    assert _direction(g["thumb_deg"]) @ _direction(g["finger_deg"]) < np.cos(np.deg2rad(120))
    pre, contact = demos._script(task, np.random.default_rng(0))[-1]
    step = demos.GRASP_CLEARANCE + g.get("squeeze", demos.GRASP_SQUEEZE)
    np.testing.assert_allclose((pre - contact)[0, [0, 2]], step * _direction(g["thumb_deg"]), atol=1e-12)
    np.testing.assert_allclose((pre - contact)[1:, [0, 2]], np.tile(step * _direction(g["finger_deg"]), (3, 1)),
                               atol=1e-12)


def _bowl_plan_in_world():
    """The bowl grasp's pre-shape and contacts (2, 4, 3) in the script's frame, and the bowl's rest position."""
    (op, _), (wp, wR), *_, tips = demos._script("bowl", np.random.default_rng(0))
    return tips @ wR.T + wp, op


def test_bowl_grasp_closes_horizontally_onto_the_outer_wall():
    """Each tip closes horizontally toward the bowl's axis (a squeeze along the leaning wall's normal would push
    the bowl up), by GRASP_CLEARANCE + GRASP_SQUEEZE, and ends GRASP_SQUEEZE inside the point where the tip sphere
    touches the outer wall; the thumb stands on the far side of the axis from the fingers."""
    (pre, contact), op = _bowl_plan_in_world()
    step = pre - contact
    np.testing.assert_allclose(step[:, 2], 0.0, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(step, axis=1), demos.GRASP_CLEARANCE + demos.GRASP_SQUEEZE,
                               atol=1e-12)
    g = demos.BOWL_GRASP
    radial = contact[:, :2] - op[:2]
    assert np.all(np.einsum("ij,ij->i", step[:, :2], radial) > 0)  # outward from the axis
    radius, tilt = bowl_outer_wall(g["pinch_z"])
    touch = contact + demos.GRASP_SQUEEZE * np.c_[radial / np.linalg.norm(radial, axis=1, keepdims=True),
                                                  np.zeros(4)]
    # the touching tip's centre stands TIP_RADIUS off the wall along its normal (outward, leaning down by tilt)
    height = touch[:, 2] - op[2] + demos.TIP_RADIUS * np.sin(tilt)
    np.testing.assert_allclose(height, g["pinch_z"], atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(touch[:, :2] - op[:2], axis=1),
                               radius + demos.TIP_RADIUS * np.cos(tilt), atol=1e-12)
    assert np.all(radial[1:] @ radial[0] < 0)


def _boxes(shape):
    """The (half sizes, pos, R) of an ObjectShape's box geoms, from their MJCF attributes."""
    import re

    out = []
    for g in shape.geoms:
        if 'type="box"' in g:
            attr = {k: np.array(v.split(), float) for k, v in re.findall(r'(\w+)="([^"]*)"', g) if k != "type"}
            out.append((attr["size"], attr["pos"], kernels.quat_to_matrix(attr["quat"])))
    return out


@pytest.mark.parametrize("z", [0.0, 0.02, 0.027])
def test_bowl_wall_matches_the_object(z):
    """bowl_outer_wall is the bowl's outer surface (its wall boxes): at a wall box's middle, a point 0.5 mm
    outside it is in no box and one 0.5 mm inside it is in a box."""
    from dsr.tasks.objects import object_shape

    radius, tilt = bowl_outer_wall(z)
    assert np.isclose(np.degrees(tilt), 30.3, atol=0.1)
    boxes = _boxes(object_shape("bowl"))
    assert len(boxes) == 16

    def in_a_box(p):
        return any(np.all(np.abs(R.T @ (p - pos)) <= half) for half, pos, R in boxes)

    a = 2 * np.pi * 3 / 16  # a box's middle (boxes overlap at their edges)
    d = np.array([np.cos(a), np.sin(a), 0.0])
    centre = np.array([0.0, 0.0, z])
    assert not in_a_box(centre + (radius + 5e-4) * d)
    assert in_a_box(centre + (radius - 5e-4) * d)


@pytest.mark.parametrize("task", ["bottle", "watering_can", "bowl"])
def test_contacts_are_reachable_by_the_hand(task):
    """The planned contacts are within 3 mm of the hand IK's reach, and the object's surface there within 5 mm."""
    hand = kernels.HandKinematics.compiled_default()
    _, reach_error = hand.ik(demos._script(task, np.random.default_rng(0))[-1][1])
    assert reach_error.max() < 3e-3
    if task in GRASPS:
        _, reach_error = hand.ik(demos.cylinder_pinch_tips(**GRASPS[task], squeeze=0.0))
        assert reach_error.max() < 5e-3


@pytest.mark.parametrize("task", list(GRASPS))
def test_demo_fingertips_follow_the_plan(task):
    """While grasped, the demonstration's four tracked fingertips are the planned contacts (plus the keypoint
    noise); at the start they are the parametric open hand's."""
    traj = demos.make_demo(task, 0.2, seed=3)
    contact = demos._script(task, np.random.default_rng(0))[-1][1]  # the plan does not depend on the jitter
    first, last = traj.meta.extra["grasp_frames"]
    np.testing.assert_allclose(traj.keypoints[(first + last) // 2, FINGERTIP_KEYPOINTS], contact, atol=0.003)
    open_hand = hand_keypoints(np.zeros((1, 5)))[0]
    np.testing.assert_allclose(traj.keypoints[0, FINGERTIP_KEYPOINTS], open_hand[FINGERTIP_KEYPOINTS], atol=0.003)


def _kinematic_lift(task: str, num_envs: int = 7):
    """Plays the scripted demonstrations through the IK (kinematic retargeting, no policy) for one episode; returns
    the object's highest rise above its start (num_envs,) [m] and each episode's success (num_envs,)."""
    from dsr.rl.config import load_rl_config, rl_config_from_dict, rl_config_to_dict
    from dsr.rl.train import make_env

    d = rl_config_to_dict(load_rl_config("cpu_nodr_demos", task=task, action="kinematic_retargeting"))
    d.update(num_envs=num_envs, seed=0)
    env, vec = make_env(rl_config_from_dict(d, "test"))
    z_adr = env.layout.object_qpos_adr[2]
    z0 = env.backend.qpos()[:, z_adr].copy()
    lift, success, done_once = np.zeros(num_envs), np.zeros(num_envs, bool), np.zeros(num_envs, bool)
    for _ in range(int(env.episode_length().max())):
        _, _, dones, _ = vec.step(torch.zeros(num_envs, vec.num_actions))
        done = dones.numpy().astype(bool)
        live = ~done_once & ~done
        lift = np.where(live, np.maximum(lift, env.backend.qpos()[:, z_adr] - z0), lift)
        success = np.where(done & ~done_once, vec.last_info["success"], success)
        done_once |= done
    env.close()
    return lift, success


def test_kinematic_retargeting_lifts_and_rights_the_bottle():
    lift, success = _kinematic_lift("bottle")
    assert np.median(lift) > 0.12  # the reference lifts it 17-19 cm
    assert success.mean() > 0.5


def test_kinematic_retargeting_lifts_the_hammer():
    lift, _ = _kinematic_lift("hammer")
    assert np.median(lift) > 0.05  # the reference lifts it about 16 cm before the strikes


def test_kinematic_retargeting_lifts_and_places_the_book():
    lift, success = _kinematic_lift("book")
    assert np.median(lift) > 0.10  # the reference lifts it 15 cm
    assert success.mean() > 0.5


def test_kinematic_retargeting_lifts_and_places_the_bowl():
    lift, success = _kinematic_lift("bowl")
    assert np.median(lift) > 0.08  # the reference lifts it 14 cm
    assert success.mean() > 0.5


def test_kinematic_retargeting_lifts_and_pours_the_watering_can():
    lift, success = _kinematic_lift("watering_can")
    assert np.median(lift) > 0.08  # the reference lifts it 13 cm
    assert success.mean() > 0.5
