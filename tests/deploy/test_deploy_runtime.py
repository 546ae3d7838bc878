"""The deployment runtime (dsr.deploy.policy / runtime / streaming / loop / sim_robot): the deployable
observation is the training environment's, bit for bit, and holds no privileged block; rejected outputs hold the
last command; adversarial policies through the whole pipeline (real IK) never produce an unsafe command; the
end-to-end loop against the simulated robot, including the watchdog's stop."""
from __future__ import annotations

import logging

import numpy as np
import pytest

from dsr.data.demos import make_demo
from dsr.data.features import to_features
from dsr.deploy.policy import (DEPLOY_INPUTS, PRIVILEGED, STUDENT_DIM, DeployablePolicy, ZeroResidualPolicy,
                               student_vector, validate_observation)
from dsr.deploy.runtime import FixedReference, PolicyRuntime, ReferenceProvider
from dsr.deploy.safety import JointLimits, SafetyLayer
from dsr.deploy.streaming import TaskSpaceStreamer
from dsr.sim.rslrl import GROUP_DIMS
from tests.deploy.test_deploy_safety import StreamChecker

SOFT = JointLimits.soft()


@pytest.fixture(autouse=True)
def _quiet(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # MuJoCo's MUJOCO_LOG.TXT
    for name in ("dsr.deploy.safety", "dsr.deploy.move_to_start"):
        logging.getLogger(name).setLevel(logging.ERROR)
    yield
    for name in ("dsr.deploy.safety", "dsr.deploy.move_to_start"):
        logging.getLogger(name).setLevel(logging.NOTSET)


def demo_ref(frames=None, seed=0, task="bowl"):
    x = to_features(make_demo(task, yaw=0.1, seed=seed))
    return x if frames is None else x[:frames]


class ScriptedPolicy(DeployablePolicy):
    def __init__(self, outputs):
        self.outputs, self.k, self.num_actions = list(outputs), 0, 18

    def act(self, obs):
        validate_observation(obs)
        u = self.outputs[self.k % len(self.outputs)]
        self.k += 1
        return u


def test_deployable_inputs_are_not_privileged():
    assert not set(DEPLOY_INPUTS) & set(PRIVILEGED)
    assert STUDENT_DIM == GROUP_DIMS["student"]
    obs = {k: np.zeros(s) for k, s in DEPLOY_INPUTS.items()}
    validate_observation(obs)
    assert student_vector(obs).shape == (STUDENT_DIM,)
    for k in PRIVILEGED:
        with pytest.raises(ValueError, match=k):
            validate_observation({**obs, k: np.zeros(3)})
    with pytest.raises(ValueError, match="H_full"):
        validate_observation({**obs, "H_full": np.zeros((29, 67))})


def test_observation_matches_the_training_env_bit_for_bit():
    """DexEnv and PolicyRuntime on the same reference and the same measured state: p_arm, p_hand, tau_hat and
    H_full identical at every step (one function computes them); the student vector is the rsl-rl group."""
    from dsr.sim.config import load_sim_config
    from dsr.sim.env import DexEnv
    from dsr.sim.rslrl import RslRlVecEnv

    ref = demo_ref(40)
    cfg = load_sim_config(task="bowl", num_envs=1, seed=0, action={"representation": "task_residual"},
                          randomization={"enabled": False})
    env = DexEnv(cfg, [ref])
    rt = PolicyRuntime(ZeroResidualPolicy(), FixedReference(ref))
    rt.start(np.concatenate([ref[0, 9:12], [1.0, 0, 0, 0]]))
    lay = env.layout
    rng = np.random.default_rng(0)
    for step in range(8):
        qpos = env.backend.qpos()[0]
        obs = rt.observe(qpos[lay.arm_qpos_adr], qpos[lay.hand_qpos_adr], env.joint_target[0], np.r_[0, 0, 0, 1.0, 0, 0, 0])
        eo = env.observe(history=True)
        for k in ("p_arm", "p_hand", "tau_hat"):
            np.testing.assert_array_equal(obs[k], eo[k][0], err_msg=f"{k} at step {step}")
        np.testing.assert_array_equal(obs["H_full"], eo["H_full"][0])
        student = RslRlVecEnv(env, groups=("student",)).get_observations()["student"][0].numpy()
        np.testing.assert_array_equal(student_vector(obs), student)
        env.step(rng.uniform(-1, 1, (1, 18)))
        rt.t += 1
    env.close()


def test_zero_policy_targets_are_the_reference():
    ref = demo_ref(30)
    rt = PolicyRuntime(ZeroResidualPolicy(), FixedReference(ref))
    start = rt.start(np.r_[0.55, 0, 0.03, 1.0, 0, 0, 0])
    q = start["q"]
    wp, wq, tips = rt.step(q[:7], q[7:], q, np.r_[0.55, 0, 0.03, 1.0, 0, 0, 0])
    np.testing.assert_allclose(wp, rt.refs.wrist_pos[0, 1], atol=1e-12)
    np.testing.assert_allclose(np.abs(wq @ rt.refs.wrist_quat[0, 1]), 1.0, atol=1e-12)
    np.testing.assert_allclose(tips, rt.refs.tips_wrist[0, 1], atol=1e-12)
    assert rt.t == 1 and rt.episode_length == 29


def test_rejected_outputs_hold_and_are_counted():
    ref = demo_ref(30)
    safety = SafetyLayer()
    bad = [np.full(18, np.nan), np.full(18, np.inf), np.full(18, 5.0e3), np.zeros(17), np.zeros(18),
           np.full(18, 1.5)]
    rt = PolicyRuntime(ScriptedPolicy(bad), FixedReference(ref), safety=safety)
    q = rt.start(np.r_[0.55, 0, 0.03, 1.0, 0, 0, 0])["q"]
    out = [rt.step(q[:7], q[7:], q, np.r_[0.55, 0, 0.03, 1.0, 0, 0, 0]) for _ in bad]
    assert out[:4] == [None] * 4 and out[4] is not None and out[5] is not None
    assert rt.rejected == 4 and safety.counters["rejected_policy_output"] == 4
    # 1.5 is saturated to 1 (as the training environment clips), counted, not rejected
    assert rt.clamped == 1 and safety.counters["policy_output_clamped"] == 1
    assert rt.t == 2  # the reference time advanced only on the accepted outputs


class PoseProvider(ReferenceProvider):
    """``base`` (T, 93) moved rigidly onto the asked object pose; records the poses asked for."""

    def __init__(self, base):
        from dsr import kernels

        self.base, self.calls = base, []
        self.R0 = kernels.rot6d_to_matrix(np.ascontiguousarray(base[0, 12:18]))

    def reference(self, T):
        from dsr.sim.requery import rigid_transform

        self.calls.append(T.copy())
        R_c = T[:3, :3] @ self.R0.T
        p_c = T[:3, 3] - R_c @ self.base[0, 9:12]
        return rigid_transform(self.base[None], R_c[None], p_c[None])[0]


def _object_pose(ref):
    from dsr import kernels

    return np.r_[ref[0, 9:12], kernels.matrix_to_quat(kernels.rot6d_to_matrix(np.ascontiguousarray(ref[0, 12:18])))]


PUSH = np.r_[0.04, 0.03, 0.0, 0, 0, 0, 0]


def _stream(rt, pose_at, steps):
    """The runtime -> 1 kHz streamer -> safety layer, the robot = the command; returns (the wrist targets (K, 3),
    the safety layer, the stream checker)."""
    from dsr.deploy.move_to_start import clamp_start

    safety = rt.safety
    streamer = TaskSpaceStreamer(rt.arm, rt.hand)
    start = rt.start(pose_at(0))
    q = clamp_start(start["q"], SOFT)
    safety.reset(q)
    streamer.reset(q[:7], start["wrist_pos"], start["wrist_quat"], start["tips_wrist"])
    chk = StreamChecker(q[None])
    wrist = []
    for k in range(steps):
        cmd = safety.q[0]
        targets = rt.step(cmd[:7], cmd[7:], cmd, pose_at(k))
        wrist.append(targets[0])
        streamer.push(*targets)
        for _ in range(50):
            chk.push(safety.step(streamer.tick())[None], safety.effective_limits().q_min,
                     safety.effective_limits().q_max)
    return np.array(wrist), safety, chk


def _rest_end(cfg, ref) -> int:
    """The last frame at which the reference's object rests (dsr.sim.requery), at the runtime's frame rate."""
    rt = PolicyRuntime(ZeroResidualPolicy(), PoseProvider(ref), requery=cfg)
    rt.start(_object_pose(ref))
    return rt.rest_end


def test_requery_on_drift_is_continuous_and_the_stream_stays_safe():
    """The object moves 5 cm at step 10 before the grasp: one re-query for the moved pose, spliced in at the
    current frame (the training environment's rule and splice); the wrist targets step no farther than without
    the move plus the blend's bound, and every 1 kHz command respects the joint limits."""
    from dsr.sim.config import RequeryConfig

    ref = demo_ref(100)
    pose0 = _object_pose(ref)
    moved = lambda k: pose0 + (PUSH if k >= 10 else 0.0)  # noqa: E731
    cfg = RequeryConfig(enabled=True, lead_steps=10)
    prov = PoseProvider(ref)
    rt = PolicyRuntime(ZeroResidualPolicy(), prov, safety=SafetyLayer(), requery=cfg)
    wrist, safety, chk = _stream(rt, moved, 30)
    assert rt.requeries == 1 and len(prov.calls) == 2  # the start and the re-query at step 10
    np.testing.assert_allclose(prov.calls[1][:3, 3], moved(10)[:3], atol=1e-12)
    np.testing.assert_allclose(rt.refs.object_pos[0, 10], moved(10)[:3], atol=1e-9)  # the new object at frame t
    chk.assert_safe()
    assert safety.counters["limit_violation"] == 0
    base, _, _ = _stream(PolicyRuntime(ZeroResidualPolicy(), PoseProvider(ref), safety=SafetyLayer()), moved, 30)
    np.testing.assert_array_equal(wrist[:10], base[:10])  # the same until the move
    step, step_base = (np.linalg.norm(np.diff(w, axis=0), axis=1) for w in (wrist, base))
    arrive = _rest_end(cfg, ref)  # the frame the bowl demonstration's object rests until
    assert step.max() <= step_base.max() + 1.875 * np.linalg.norm(PUSH[:3]) / (arrive - 10) + 1e-9
    assert np.abs(wrist[-1] - base[-1]).max() > 1e-3  # the targets did change


def test_requery_is_off_by_default_and_never_after_the_grasp():
    from dsr.sim.config import RequeryConfig

    ref = demo_ref(100)
    pose0 = _object_pose(ref)
    cfg = RequeryConfig(enabled=True, lead_steps=10)
    after_grasp = _rest_end(cfg, ref) - cfg.lead_steps + 1  # from this step on, t + lead > the rest end
    assert 10 < after_grasp < 90
    for requery, move_at in ((None, 10), (cfg, after_grasp)):
        prov = PoseProvider(ref)
        rt = PolicyRuntime(ZeroResidualPolicy(), prov, requery=requery)
        q = rt.start(pose0)["q"]
        for k in range(after_grasp + 11):
            rt.step(q[:7], q[7:], q, pose0 + (PUSH if k >= move_at else 0.0))
        assert rt.requeries == 0 and len(prov.calls) == 1


@pytest.mark.parametrize("pattern", ["saturated", "alternating", "nan_inf", "uniform"])
def test_adversarial_policy_through_the_whole_pipeline(pattern):
    """Runtime (task_residual) -> quintic -> arm/hand IK at 1 kHz -> safety layer, robot = the command (ideal
    tracking): 60 adversarial outputs x 4 patterns (240 of the >= 10^6 of test_deploy_safety, through the real
    IK here), every tick differentiated."""
    rng = np.random.default_rng(hash(pattern) % 2**32)
    from tests.deploy.test_deploy_safety import adversarial_outputs

    outs = [adversarial_outputs(rng, pattern, (1, 18), k)[0] for k in range(60)]
    ref = demo_ref(70)
    safety = SafetyLayer()
    rt = PolicyRuntime(ScriptedPolicy(outs), FixedReference(ref), safety=safety)
    streamer = TaskSpaceStreamer(rt.arm, rt.hand)
    start = rt.start(np.r_[0.55, 0, 0.03, 1.0, 0, 0, 0])
    from dsr.deploy.move_to_start import clamp_start

    q = clamp_start(start["q"], SOFT)
    safety.reset(q)
    streamer.reset(q[:7], start["wrist_pos"], start["wrist_quat"], start["tips_wrist"])
    chk = StreamChecker(q[None])
    for _ in range(60):
        cmd = safety.q[0]
        targets = rt.step(cmd[:7], cmd[7:], cmd, np.r_[0.55, 0, 0.03, 1.0, 0, 0, 0])
        if targets is not None:
            streamer.push(*targets)
        for _ in range(50):
            qi = None if targets is None else streamer.tick()
            chk.push(safety.step(qi, stop=targets is None)[None], safety.effective_limits().q_min,
                     safety.effective_limits().q_max)
    chk.assert_safe()
    assert safety.counters["limit_violation"] == 0
    if pattern == "nan_inf":
        assert rt.rejected > 0


def _episode(frames, skip=(), task="bowl"):
    from dsr.deploy.loop import run_episode
    from dsr.deploy.safety import Watchdog
    from dsr.deploy.sim_robot import SimulatedRobot

    ref = demo_ref(frames, task=task)
    robot = SimulatedRobot(task)
    from dsr import kernels

    robot.reset(None, ref[0, 9:12], kernels.matrix_to_quat(kernels.rot6d_to_matrix(ref[0, 12:18])))
    safety = SafetyLayer()
    rt = PolicyRuntime(ZeroResidualPolicy(), FixedReference(ref), safety=safety)
    q_rest = robot.read_state().q
    res = run_episode(robot, robot, rt, TaskSpaceStreamer(rt.arm, rt.hand), safety, Watchdog(), settle_s=0.2,
                      speed_fraction=0.8, record=True, skip_policy_steps=skip)
    res.commands = np.concatenate([q_rest[None], res.commands])  # the stream starts at rest at q_rest
    return res, safety, robot


def test_end_to_end_loop_on_the_simulated_robot():
    res, safety, robot = _episode(16)
    assert res.steps == 15 and res.move_error <= 1e-6
    q0 = res.commands[0]
    chk = StreamChecker(q0[None])
    for q in res.commands[1:]:
        chk.push(q[None], safety.effective_limits().q_min, safety.effective_limits().q_max)
    chk.assert_safe()
    # the simulated robot follows the commands (PD servos lag moving targets, as in the training env's test;
    # wrong wiring of the actuators would be ~1 rad off)
    assert np.max(np.abs(robot.read_state().q[:7] - res.commands[-1][:7])) < 0.15
    assert robot.ticks == len(res.commands) - 1


def test_watchdog_in_the_loop_stops_smoothly():
    res, safety, _ = _episode(30, skip={8})
    assert res.steps == 9  # the late step trips the watchdog: the episode ends after the stop
    assert safety.counters["watchdog_trips"] == 1
    v = np.diff(res.commands, axis=0) / 1e-3
    assert np.abs(v[-1]).max() < 1e-3  # at rest
    chk = StreamChecker(res.commands[0][None])
    for q in res.commands[1:]:
        chk.push(q[None], safety.effective_limits().q_min, safety.effective_limits().q_max)
    chk.assert_safe()


def test_deploy_sim_references_are_at_the_policy_rate_and_the_env_comparison_runs_the_given_policy():
    from dsr.deploy.commands import _env_success, episode_references
    from dsr.deploy.policy import ZeroResidualPolicy
    from dsr.references import DataSampler

    refs = episode_references("bottle", 2, seed=0)
    from dsr.data.demos import make_task_demos

    demos = make_task_demos("bottle", num=2, seed=0)
    for r, d in zip(refs, demos):  # 30 fps demonstrations -> 20 Hz over the same duration, as DataSampler does
        assert r.shape[0] == int(np.floor((d.num_frames - 1) / d.meta.fps * 20 + 1e-9)) + 1
    assert DataSampler("bottle", 0.05).features[0].shape[1] == refs[0].shape[1] == 93
    short = [r[:70] for r in refs]  # through the grasp and the lift
    # the zero residual through the task-space residual pipeline is kinematic retargeting, episode for episode
    ok0, err0 = _env_success("bottle", short, 0, ZeroResidualPolicy())
    ok_kr, err_kr = _env_success("bottle", short, 0)
    np.testing.assert_array_equal(ok0, ok_kr)
    np.testing.assert_allclose(err0, err_kr, atol=1e-6)  # 1 um: the two pipelines round differently

    class Raise(ZeroResidualPolicy):  # the wrist residual +z at full scale: the hand lifts off the bottle it tracks
        def act(self, obs):
            u = np.zeros(self.num_actions)
            u[2] = 1.0
            return u

    _, err_up = _env_success("bottle", short, 0, Raise())
    assert np.abs(err_up - err_kr).max() > 0.005  # the given policy acts in the comparison
