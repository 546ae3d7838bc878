"""The object pushed before the grasp (sim.push) and the mid-episode re-query of the reference (sim.requery,
dsr.sim.requery): the rule, the splice, the environment's use of both, and their config errors."""
from __future__ import annotations

import numpy as np
import pytest

from dsr import kernels
from dsr.data.features import FEATURE_SLICES as FS
from dsr.sim.requery import (before_grasp, features_rest_end, requery_mask, rigid_transform,
                                    splice_reference)
from dsr.sim.config import RequeryConfig, load_sim_config
from dsr.sim.env import DexEnv
from tests.sim.test_sim_env import handmade_reference, scene

PUSH_M, PUSH_STEP = 0.05, 5
REST_Z = 0.115  #: m, where the bottle scene's object frame settles on the table (nominal model)


@pytest.fixture(autouse=True)
def _in_tmp_dir(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # MuJoCo's MUJOCO_LOG.TXT


class RigidSampler:
    """A reference source that samples for given poses: ``base`` (T, 93) moved rigidly onto each asked pose."""

    def __init__(self, base: np.ndarray):
        self.base, self.calls = base, []
        self.R0 = kernels.rot6d_to_matrix(np.ascontiguousarray(base[0, FS["object_rot6d"]]))
        self.p0 = base[0, FS["object_pos"]]

    def __call__(self, env_ids, rng):
        return [self.base] * np.asarray(env_ids).size

    def sample_at(self, o0, rng):
        self.calls.append(np.array(o0))
        R_req = kernels.rot6d_to_matrix(np.ascontiguousarray(o0[:, 3:]))
        R_c = R_req @ self.R0.T
        p_c = o0[:, :3] - R_c @ self.p0
        return rigid_transform(np.repeat(self.base[None], len(o0), axis=0), R_c, p_c)


def resting_reference(num_frames: int = 40) -> np.ndarray:
    """handmade_reference with the object at its resting height (it stays there under kinematic retargeting)."""
    x = handmade_reference(num_frames)
    x[:, FS["object_pos"].start + 2] = REST_Z
    return x


def lifted_reference(num_frames: int = 40, lift_from: int = 15) -> np.ndarray:
    """resting_reference whose object rises 10 cm over the 10 frames from ``lift_from`` on (the hand's lift)."""
    x = resting_reference(num_frames)
    s = np.clip((np.arange(num_frames) - lift_from + 1) / 10.0, 0.0, 1.0)
    x[:, FS["object_pos"].start + 2] += 0.10 * s
    return x


def make_env(base, requery=True, push=True, n=3, **requery_kw):
    sampler = RigidSampler(base)
    cfg = load_sim_config(task="bottle", num_envs=n, seed=0, randomization={"enabled": False},
                          action={"representation": "kinematic_retargeting"}, physics={"nthread": 0},
                          requery={"enabled": requery, **requery_kw},
                          push={"distance_m": PUSH_M if push else 0.0, "step": PUSH_STEP})
    model, index = scene("bottle")
    return DexEnv(cfg, [base] * n, model=model, index=index, reference_sampler=sampler), sampler


def object_xy(env):
    return env.backend.qpos()[:, env.layout.object_qpos_adr[:2]].copy()


def run_to(env, t_end):
    """Steps until the episode clock reads t_end (before the episode's last step)."""
    assert t_end < int(env.episode_length()[0])
    infos = []
    while int(env.t[0]) < t_end:
        infos.append(env.step(None)[3])
    return infos


# -- the rule and the splice --------------------------------------------------------------------------------------
def test_rest_end_is_the_last_frame_of_the_objects_rest():
    cfg = RequeryConfig()
    x = np.stack([handmade_reference(40), lifted_reference(40, 15)])
    rest = features_rest_end(cfg, x)
    assert rest[0] == 39  # never moves
    # the lift's first frame (15) moves the object by 1 cm > rest_tol_m
    assert rest[1] == 14
    assert before_grasp(cfg, np.array([4, 5]), rest[[1, 1]]).tolist() == [True, False]


def test_requery_mask_triggers_on_drift_before_the_grasp_only():
    cfg = RequeryConfig(enabled=True, threshold_m=0.02, threshold_deg=15.0, lead_steps=10, max_per_episode=1)
    pos = np.array([0.03, 0.01, 0.01, 0.03, 0.03, np.nan])
    rot = np.array([0.0, 0.0, np.deg2rad(20.0), 0.0, 0.0, 0.0])
    t = np.array([5, 5, 5, 30, 5, 5])
    count = np.array([0, 0, 0, 0, 1, 0])
    got = requery_mask(cfg, pos, rot, t, np.full(6, 39), count)
    assert got.tolist() == [True, False, True, False, False, False]
    assert not requery_mask(RequeryConfig(), pos, rot, t, np.full(6, 39), count).any()  # off by default


def _wrist(x):
    R = kernels.rot6d_to_matrix(np.ascontiguousarray(x[:, FS["wrist_rot6d"]]))
    return x[:, FS["wrist_pos"]], R


def test_splice_continues_from_the_old_frame_and_ends_on_the_new_reference():
    cfg = RequeryConfig(enabled=True, lead_steps=10)
    old = handmade_reference(40)
    R = kernels.axis_angle_to_matrix(np.array([[0.0, 0.0, 0.4]]))
    new = rigid_transform(handmade_reference(40)[None], R, np.array([[0.03, -0.05, 0.0]]))[0]
    t = 7
    out = splice_reference(cfg, old[None], new[None], np.array([t]))[0]
    assert out.shape == new.shape  # the new reference rests until 39 >= t + lead: no shift
    np.testing.assert_array_equal(out[:t], old[:t])  # the past is the old reference's
    np.testing.assert_allclose(out[t, FS["wrist_pos"]], old[t, FS["wrist_pos"]], atol=1e-12)
    np.testing.assert_allclose(out[t, FS["keypoints"]], old[t, FS["keypoints"]], atol=1e-12)
    (_, R_out), (_, R_old) = _wrist(out[t:t + 1]), _wrist(old[t:t + 1])
    np.testing.assert_allclose(R_out, R_old, atol=1e-9)
    np.testing.assert_array_equal(out[t:, FS["object_pos"]], new[t:, FS["object_pos"]])  # the new object
    np.testing.assert_allclose(out[-1], new[-1], atol=1e-12)  # blended out at the arrival (frame 39)
    # the wrist's per-frame step grows by at most 1.875 |offset| / (arrival - t)
    offset = np.linalg.norm(old[t, FS["wrist_pos"]] - new[t, FS["wrist_pos"]])
    step = lambda x: np.linalg.norm(np.diff(x[t:, FS["wrist_pos"]], axis=0), axis=1)  # noqa: E731
    assert step(out).max() <= step(new).max() + 1.875 * offset / (39 - t) + 1e-9
    assert offset > 0.05  # the test has a jump to remove


def test_splice_delays_a_new_reference_whose_hand_would_arrive_within_the_lead():
    cfg = RequeryConfig(enabled=True, lead_steps=8)
    old, new = handmade_reference(40), lifted_reference(40, lift_from=6)  # the new one rests until frame 5
    t = 10
    out = splice_reference(cfg, old[None], new[None], np.array([t]))[0]
    shift = t + 8 - 5
    assert out.shape[0] == 40 + shift
    np.testing.assert_array_equal(out[t:t + 5, FS["object_pos"]], np.repeat(new[:1, FS["object_pos"]], 5, axis=0))
    # the new object rests from the splice on and moves lead frames after t
    assert features_rest_end(cfg, out[None], np.array([t]))[0] == t + 8
    np.testing.assert_allclose(out[t + 8:], new[5:], atol=1e-12)


# -- the environment ------------------------------------------------------------------------------------------------
def test_push_without_requery_leaves_the_reference_unchanged():
    env, sampler = make_env(resting_reference(40), requery=False)
    packed = env.refs.packed.copy()
    run_to(env, PUSH_STEP)
    xy0 = object_xy(env)
    info = env.step(None)[3]
    assert info["pushed"].all() and (info["requeries"] == 0).all()
    np.testing.assert_allclose(np.linalg.norm(object_xy(env) - xy0, axis=1), PUSH_M, atol=2e-3)
    assert (info["object_pos_err"] > 0.04).all()
    run_to(env, 20)
    np.testing.assert_array_equal(env.refs.packed, packed)
    assert sampler.calls == []
    env.close()


def test_requery_matches_the_pushed_object_and_keeps_the_wrist_continuous():
    base = resting_reference(40)
    env, sampler = make_env(base)
    run_to(env, PUSH_STEP)
    old = env.refs.features.copy()
    info = env.step(None)[3]
    t = PUSH_STEP + 1
    assert int(env.t[0]) == t and info["pushed"].all() and (info["requeries"] == 1).all()
    assert len(sampler.calls) == 1 and sampler.calls[0].shape == (3, 9)  # one batched query
    # the new reference's object at the current frame is the pushed object's pose
    adr = env.layout.object_qpos_adr
    np.testing.assert_allclose(env.refs.object_pos[:, t], env.backend.qpos()[:, adr[:3]], atol=1e-9)
    q = env.backend.qpos()[:, adr[3:]]
    np.testing.assert_allclose(np.abs(np.sum(env.refs.object_quat[:, t] * q / np.linalg.norm(q, axis=1)[:, None],
                                             axis=1)), 1.0, atol=1e-9)
    # the clock runs on: frames up to t are the old reference's, the wrist continuous at t
    np.testing.assert_allclose(env.refs.features[:, :t + 1, FS["wrist_pos"]], old[:, :t + 1, FS["wrist_pos"]],
                               atol=1e-12)
    steps = np.linalg.norm(np.diff(env.refs.wrist_pos[:, t:40], axis=1), axis=2)
    old_steps = np.linalg.norm(np.diff(old[:, t:40, FS["wrist_pos"]], axis=1), axis=2)
    assert steps.max() <= old_steps.max() + 1.875 * 0.06 / (39 - t)
    # the observation shows the new reference at frame t; the next step targets its frame t + 1
    np.testing.assert_array_equal(env.kernels.frame(env.t)["object_pos"], env.refs.object_pos[:, t])
    infos = run_to(env, 38)
    assert int(env.t[0]) == 38 and all((i["requeries"] == 1).all() for i in infos)
    assert max(float(i["object_pos_err"].max()) for i in infos) < 0.02  # tracking the new reference
    # the episode ends (step 39, the reference's last frame) with its count; the next one starts at 0
    info = env.step(None)[3]
    assert info["time_outs"].all() and (info["requeries"] == 1).all() and (env.requeries == 0).all()
    env.close()


def test_requery_never_triggers_after_the_grasp():
    """The reference lifts the object from frame 15 while the real one stays: the drift grows past the threshold
    after the grasp, and neither a push (at step 5, inside the lead of the rest's end 14) nor a re-query happens."""
    env, sampler = make_env(lifted_reference(40, 15), lead_steps=10)
    assert (env.rest_end == 14).all()
    infos = run_to(env, 35)
    assert max(float(i["object_pos_err"].max()) for i in infos) > 0.05
    assert not any(i["pushed"].any() or i["requeries"].any() for i in infos)
    assert sampler.calls == []
    env.close()


def test_requery_is_off_by_default_and_the_step_unchanged():
    env, _ = make_env(resting_reference(40), requery=False, push=False)
    cfg = load_sim_config(task="bottle", num_envs=3, seed=0, randomization={"enabled": False},
                          action={"representation": "kinematic_retargeting"}, physics={"nthread": 0})
    assert not cfg.requery.enabled and cfg.push.distance_m == 0.0
    model, index = scene("bottle")
    plain = DexEnv(cfg, [resting_reference(40)] * 3, model=model, index=index)
    assert plain.refs.features is None  # no feature copy without re-query
    for _ in range(8):
        a, b = env.step(None), plain.step(None)
        np.testing.assert_array_equal(a[0]["tau_hat"], b[0]["tau_hat"])
        np.testing.assert_array_equal(a[1], b[1])
    env.close()
    plain.close()


def test_requery_needs_a_sampler_that_samples_at_a_pose():
    cfg = load_sim_config(task="bottle", num_envs=1, randomization={"enabled": False}, requery={"enabled": True})
    model, index = scene("bottle")
    ref = handmade_reference(20)
    with pytest.raises(ValueError, match="sim.requery.enabled.*sample_at"):
        DexEnv(cfg, [ref], model=model, index=index, reference_sampler=lambda ids, rng: [ref] * len(ids))


@pytest.mark.parametrize("overrides, key", [
    ({"requery": {"enabled": "yes"}}, "sim.requery.enabled"),
    ({"requery": {"threshold_m": 0.0}}, "sim.requery.threshold_m"),
    ({"requery": {"threshold_deg": 200.0}}, "sim.requery.threshold_deg"),
    ({"requery": {"lead_steps": 0}}, "sim.requery.lead_steps"),
    ({"requery": {"max_per_episode": 0}}, "sim.requery.max_per_episode"),
    ({"requery": {"rest_tol_m": -0.001}}, "sim.requery.rest_tol_m"),
    ({"requery": {"rest_tol_deg": 0.0}}, "sim.requery.rest_tol_deg"),
    ({"requery": {"threshold": 0.02}}, "requery.threshold"),
    ({"push": {"distance_m": -0.05}}, "sim.push.distance_m"),
    ({"push": {"distance_m": float("nan")}}, "sim.push.distance_m"),
    ({"push": {"step": 0}}, "sim.push.step"),
])
def test_bad_requery_and_push_configs_fail_naming_the_key(overrides, key):
    with pytest.raises(ValueError, match=key.replace(".", r"\.")):
        load_sim_config(**overrides)
