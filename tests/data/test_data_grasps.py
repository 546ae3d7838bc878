"""The demonstrator's planned pinch grasps (bottle, hammer, watering can, book): geometry, reachability, and that the
robot lifts the objects with them."""
import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from dsr import kernels
from dsr.data import demos
from dsr.data.hand import FINGERTIP_KEYPOINTS, hand_keypoints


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


@pytest.mark.parametrize("task", ["bottle", "watering_can"])
def test_contacts_are_reachable_by_the_hand(task):
    """The planned contacts are within 3 mm of the hand IK's reach, and the object's surface there within 5 mm."""
    hand = kernels.HandKinematics.compiled_default()
    _, reach_error = hand.ik(demos._script(task, np.random.default_rng(0))[-1][1])
    assert reach_error.max() < 3e-3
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


def test_kinematic_retargeting_lifts_and_pours_the_watering_can():
    lift, success = _kinematic_lift("watering_can")
    assert np.median(lift) > 0.08  # the reference lifts it 13 cm
    assert success.mean() > 0.5
