"""Multi-threaded batched kinematics (dsr.kernels.batched_kinematics): bit-identity with the single-threaded kernels
for any thread count, the task-space control and proprioception kernels against their NumPy references, the
environment's use of them, and bad input."""
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dsr import _core
from dsr.kernels import ArmIkSettings, ArmKinematics, BatchedKinematics, HandKinematics
from dsr.kernels.arm import _core_settings
from dsr.reference import batched_kinematics as ref
from dsr.reference.hand import HandReference

S = 6
NU = 26  # wider than the 23 joints: columns the kernel must leave alone


@pytest.fixture(scope="module")
def arm():
    return ArmKinematics.wrist(T_base_to_world=(np.array([0.1, -0.2, 0.05]), np.array([0.97, 0.0, 0.0, 0.24])))


@pytest.fixture(scope="module")
def hand():
    return HandKinematics.from_description()


@pytest.fixture(scope="module")
def hand_ref():
    return HandReference()


@pytest.fixture(scope="module")
def pools(arm, hand):
    return {t: BatchedKinematics(arm, hand, t) for t in (1, 2, 3)}


def substep_targets(arm, hand_ref, rng, n, step=0.04):
    """(positions (N, S, 15), quats (N, S, 4), q_init (N, 7)): the wrist along FK of a joint path of small steps,
    fingertips FK of rule-satisfying hand joints (reachable), all warm starts the path's start."""
    q = rng.uniform(arm.q_min + 0.1, arm.q_max - 0.1, (n, 7))
    q_init = q.copy()
    pos, quat = np.empty((n, S, 3)), np.empty((n, S, 4))
    for k in range(S):
        q = np.clip(q + rng.uniform(-step, step, q.shape), arm.q_min, arm.q_max)
        pos[:, k], quat[:, k] = arm.fk(q)
    tips = hand_ref.fk(hand_ref.sample_rule_joints(rng, n * S)).reshape(n, S, 12)
    return np.ascontiguousarray(np.concatenate([pos, tips], axis=2)), quat, q_init


def shuffled_columns(rng):
    cols = rng.permutation(NU)
    return cols[:7].astype(np.int64), cols[7:23].astype(np.int64)


def test_batched_fk_and_ik_are_bit_identical_to_the_single_threaded_kernels(arm, hand, pools, hand_ref, rng):
    n = 301
    q = rng.uniform(arm.q_min, arm.q_max, (n, 7))
    pos, quat = arm.fk(q)
    q_init = np.clip(q + rng.uniform(-0.3, 0.3, q.shape), arm.q_min, arm.q_max)
    expected_ik = arm.ik(pos, quat, q_init, max_iterations=20)
    hq = hand_ref.sample_rule_joints(rng, n)
    tips = hand.fk(hq)
    expected_hand = hand.ik(tips)
    for t, bk in pools.items():
        assert bk.num_threads == t
        p2, q2 = bk.arm_fk(q)
        assert np.array_equal(p2, pos) and np.array_equal(q2, quat)
        res = bk.arm_ik(pos, quat, q_init, max_iterations=20)
        for field in ("q", "pos_err", "rot_err", "iterations", "converged"):
            assert np.array_equal(getattr(res, field), getattr(expected_ik, field)), (t, field)
        assert np.array_equal(bk.hand_fk(hq), tips)
        hq2, err = bk.hand_ik(tips)
        assert np.array_equal(hq2, expected_hand[0]) and np.array_equal(err, expected_hand[1])


@pytest.mark.parametrize("solve_hand", [True, False])
def test_task_space_controls_match_the_numpy_reference(arm, pools, hand_ref, rng, solve_hand):
    n = 120
    positions, quats, q_init = substep_targets(arm, hand_ref, rng, n)
    arm_cols, hand_cols = shuffled_columns(rng)
    ctrl0 = rng.normal(size=(n, S, NU))
    s = ArmIkSettings(max_iterations=20)
    expected = ref.task_space_controls(arm.geometry, hand_ref, positions, quats, q_init, s, solve_hand, arm_cols,
                                       hand_cols, ctrl0)
    for t, bk in pools.items():
        out = bk.task_space_controls(positions, quats, q_init, arm_cols, hand_cols, ctrl=ctrl0.copy(), settings=s,
                                     solve_hand=solve_hand)
        np.testing.assert_allclose(out.ctrl, expected.ctrl, rtol=0, atol=1e-9, err_msg=f"{t} threads")
        np.testing.assert_allclose(out.q_last, expected.q_last, rtol=0, atol=1e-9)
        np.testing.assert_allclose(out.max_pos_err, expected.max_pos_err, rtol=0, atol=1e-9)
        np.testing.assert_allclose(out.max_rot_err, expected.max_rot_err, rtol=0, atol=1e-9)
        untouched = np.setdiff1d(np.arange(NU), np.concatenate([arm_cols, hand_cols] if solve_hand else [arm_cols]))
        assert np.array_equal(out.ctrl[:, :, untouched], ctrl0[:, :, untouched])
    # reachable targets: every substep converged
    assert out.max_pos_err.max() < 1e-5 and out.max_rot_err.max() < 1e-4


def test_task_space_controls_equal_the_substep_loop_of_the_single_threaded_kernels(arm, hand, pools, hand_ref, rng):
    """Bit for bit the loop the environment ran before (arm IK per substep, warm-started from the previous, then
    the hand IK of all substeps), for every thread count."""
    n = 77
    positions, quats, q_init = substep_targets(arm, hand_ref, rng, n, step=0.1)
    arm_cols, hand_cols = shuffled_columns(rng)
    s = ArmIkSettings(max_iterations=5)  # some rows stop at the cap
    expected = np.zeros((n, S, NU))
    q = q_init
    for k in range(S):
        q = arm.ik(np.ascontiguousarray(positions[:, k, :3]), np.ascontiguousarray(quats[:, k]), q, s).q
        expected[:, k, arm_cols] = q
    expected[:, :, hand_cols] = hand.ik(positions[:, :, 3:].reshape(n * S, 4, 3))[0].reshape(n, S, 16)
    for bk in pools.values():
        out = bk.task_space_controls(positions, quats, q_init, arm_cols, hand_cols, nu=NU, settings=s)
        assert np.array_equal(out.ctrl, expected)
        assert np.array_equal(out.q_last, q)


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(1, 40), threads=st.sampled_from([1, 2, 3]))
def test_task_space_controls_stay_within_the_joint_limits(arm, hand, seed, n, threads):
    """Any targets (reachable or not, any warm start): joints within the limits, thread count irrelevant."""
    rng = np.random.default_rng(seed)
    positions = np.concatenate([rng.uniform(-1.0, 1.0, (n, S, 3)), rng.uniform(-0.2, 0.2, (n, S, 12))], axis=2)
    quats = rng.normal(size=(n, S, 4))
    q_init = rng.uniform(-4, 4, (n, 7))
    cols = np.arange(23, dtype=np.int64)
    outs = [BatchedKinematics(arm, hand, t).task_space_controls(positions, quats, q_init, cols[:7], cols[7:], nu=23,
                                                                settings=ArmIkSettings(max_iterations=3))
            for t in (1, threads)]
    q_arm, q_hand = outs[0].ctrl[..., :7], outs[0].ctrl[..., 7:]
    assert np.all(q_arm >= arm.q_min) and np.all(q_arm <= arm.q_max)
    assert np.all(q_hand >= hand.q_min) and np.all(q_hand <= hand.q_max)
    assert np.array_equal(outs[0].ctrl, outs[1].ctrl) and np.array_equal(outs[0].q_last, q_arm[:, -1])


def test_proprioception_matches_the_numpy_reference(arm, pools, hand_ref, rng):
    n, nq = 700, 35
    state = rng.uniform(-2, 2, (n, nq + 12))
    qpos = state[:, 5:5 + nq]  # strided rows, read in place
    adr = rng.permutation(nq)
    arm_qpos, hand_qpos, palm = adr[:7], adr[7:23], np.array([0.02, -0.01, 0.1])
    ref_quat = rng.normal(size=(n, 4))
    expected = ref.proprioception(arm.geometry, hand_ref, qpos, arm_qpos, hand_qpos, palm, ref_quat)
    first = None
    for t, bk in pools.items():
        out = bk.proprioception(qpos, arm_qpos, hand_qpos, palm, ref_quat)
        for field in expected._fields:
            np.testing.assert_allclose(getattr(out, field), getattr(expected, field), rtol=0, atol=1e-9, err_msg=field)
        if first is None:
            first = out
        for a, b in zip(out, first):
            assert np.array_equal(a, b), f"{t} threads"
    assert bk.proprioception(qpos, arm_qpos, hand_qpos, palm).wrist_angle_error is None


# ---- the environment -----------------------------------------------------------------------------------------

def _env(n, nthread, representation="task_residual"):
    from tests.sim.test_sim_env import make_env

    return make_env(n, representation, dr=True, seed=5, nthread=nthread)


@pytest.mark.parametrize("representation", ["task_residual", "object_centric"])
def test_env_controls_are_the_reference_glue_of_its_interpolated_targets(representation, hand_ref):
    """The env's controls: the NumPy reference of the task-space glue applied to the interpolator's samples
    (the hybrid representation solves the arm only; its hand columns come from the joint-space path)."""
    env = _env(3, 0, representation)
    samples = []
    k = env.kernels  # the host kernel set: its interpolator and actuator columns
    step = k.interp.step
    k.interp.step = lambda *a: samples.append(step(*a)) or samples[-1]
    rng = np.random.default_rng(0)
    for _ in range(4):
        warm = env.arm_warm.copy()
        ctrl_before = env.ctrl.copy()
        env.step(rng.uniform(-1, 1, (3, env.num_actions)))
        smp = samples[-1]
        expected = ref.task_space_controls(
            env.arm.geometry, hand_ref, smp.positions.pos, smp.rotations.quat_wxyz, warm,
            ArmIkSettings(max_iterations=env.cfg.physics.ik_max_iterations), representation == "task_residual",
            k.arm_cols, k.hand_cols, ctrl_before)
        np.testing.assert_allclose(env.ctrl[:, :, k.arm_cols], expected.ctrl[:, :, k.arm_cols], atol=1e-9)
        if representation == "task_residual":
            np.testing.assert_allclose(env.ctrl[:, :, k.hand_cols], expected.ctrl[:, :, k.hand_cols], atol=1e-9)
        np.testing.assert_allclose(env.joint_target, env.ctrl[:, -1, np.concatenate([k.arm_cols, k.hand_cols])])


def test_env_observations_do_not_depend_on_the_kinematics_thread_count():
    envs = [_env(6, t) for t in (0, 2)]
    assert [e.kernels.kin.num_threads for e in envs] == [1, 2]
    rng = np.random.default_rng(1)
    for _ in range(15):
        a = rng.uniform(-1, 1, (6, envs[0].num_actions))
        outs = [e.step(a) for e in envs]
        for k in outs[0][0]:
            assert np.array_equal(outs[0][0][k], outs[1][0][k]), k
        assert np.array_equal(outs[0][1], outs[1][1])


# ---- bad input -----------------------------------------------------------------------------------------------

def _tsc_args(n=3):
    return dict(positions=np.zeros((n, S, 15)), quats=np.tile([1.0, 0, 0, 0], (n, S, 1)), q_init=np.zeros((n, 7)),
                settings=_core.ArmIkSettings(), solve_hand=True, arm_cols=np.arange(7, dtype=np.int64),
                hand_cols=np.arange(7, 23, dtype=np.int64), ctrl=np.zeros((n, S, 23)), q_last=np.empty((n, 7)))


@pytest.mark.parametrize("name, defect", [(name, defect) for name in ("positions", "quats", "q_init", "ctrl", "q_last")
                                           for defect in ("shape", "dtype", "noncontiguous")]
                         + [(name, "nan") for name in ("positions", "quats", "q_init")])
def test_task_space_controls_reject_bad_arrays(pools, name, defect):
    args = _tsc_args()
    a = args[name]
    if defect == "shape":  # ctrl's width is nu, free: change its substep count instead
        args[name] = np.zeros((3, S + 1, 23) if name == "ctrl" else a.shape[:-1] + (a.shape[-1] + 1,))
    elif defect == "dtype":
        args[name] = a.astype(np.float32)
    elif defect == "noncontiguous":
        args[name] = np.zeros((a.shape[0] * 2,) + a.shape[1:])[::2]
    else:
        args[name] = a.copy()
        args[name].flat[4] = np.nan
    with pytest.raises(ValueError, match=name):
        pools[2]._model.task_space_controls(**args)


@pytest.mark.parametrize("change, name", [
    (lambda a: a.update(arm_cols=np.arange(7, dtype=np.int32)), "arm_cols"),
    (lambda a: a.update(hand_cols=np.arange(6, 22, dtype=np.int64)), "hand_cols"),  # overlaps arm column 6
    (lambda a: a.update(hand_cols=np.arange(8, 24, dtype=np.int64)), "hand_cols"),  # 23 is outside nu
    (lambda a: a.update(arm_cols=np.arange(6, dtype=np.int64)), "arm_cols"),
    (lambda a: a.update(quats=np.zeros((3, S, 4))), "quats"),
    (lambda a: a.update(ctrl=np.zeros((3, S + 1, 23))), "ctrl"),
])
def test_task_space_controls_reject_bad_layouts(pools, change, name):
    args = _tsc_args()
    change(args)
    with pytest.raises(ValueError, match=name):
        pools[1]._model.task_space_controls(**args)


def test_proprioception_and_construction_reject_bad_input(arm, hand, pools):
    bk = pools[2]
    good = dict(qpos=np.zeros((4, 30)), arm_qpos=np.arange(7), hand_qpos=np.arange(7, 23), palm_in_wrist=np.zeros(3))
    with pytest.raises(ValueError, match="qpos"):
        bk.proprioception(**{**good, "qpos": np.zeros((4, 30))[:, ::2]})
    bad = np.zeros((4, 30))
    bad[2, 3] = np.inf
    with pytest.raises(ValueError, match="qpos"):
        bk.proprioception(**{**good, "qpos": bad})
    with pytest.raises(ValueError, match="hand_qpos"):
        bk.proprioception(**{**good, "hand_qpos": np.arange(20, 36)})
    with pytest.raises(ValueError, match="ref_wrist_quat"):
        bk.proprioception(**good, ref_wrist_quat=np.zeros((5, 4)))
    with pytest.raises(ValueError, match="num_threads"):
        BatchedKinematics(arm, hand, 0)
    with pytest.raises(ValueError, match="num_threads"):
        _core.BatchedKinematics(arm._model, hand._model, 0)
    with pytest.raises(ValueError, match="q_init"):
        bk.arm_ik(np.zeros((3, 3)), np.tile([1.0, 0, 0, 0], (3, 1)), np.zeros((2, 7)))
    with pytest.raises(ValueError, match="settings.max_iterations"):
        s = _core_settings(ArmIkSettings())
        s.max_iterations = -1
        bk._model.task_space_controls(**{**_tsc_args(), "settings": s})
