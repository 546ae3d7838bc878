"""The start configuration (dsr.sim.start): the arm reaches the canonical start pose there, and starts near that
pose stay on its branch; the environment starts every episode from it."""
import numpy as np
import pytest

from dsr import kernels
from dsr.data.demos import canonical_start_pose
from dsr.kernels.arm import ArmKinematics
from dsr.robot.description import load_description
from dsr.sim.start import NEAR_START_DEG, NEAR_START_M, start_configuration, start_ik


@pytest.fixture(scope="module")
def arm():
    return ArmKinematics.wrist(load_description())


def _canonical():
    p, R = canonical_start_pose()
    return p, kernels.matrix_to_quat(np.ascontiguousarray(R[None]))[0]


def _perturbed(num: int, pos_m: float, rot_deg: float, seed: int):
    """num start poses within pos_m and rot_deg of the canonical one: (num, 3), (num, 4) wxyz."""
    rng = np.random.default_rng(seed)
    p, R = canonical_start_pose()
    axis = rng.normal(size=(num, 3))
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    dR = kernels.axis_angle_to_matrix(np.ascontiguousarray(axis * np.deg2rad(rot_deg) * rng.uniform(0, 1, (num, 1))))
    pos = p + rng.uniform(-pos_m, pos_m, size=(num, 3))
    return pos, kernels.matrix_to_quat(np.ascontiguousarray(dR @ R))


def test_start_configuration_reaches_the_canonical_pose_within_the_limits(arm):
    desc = load_description()
    q = start_configuration(arm, desc.arm.q_home)
    assert q.shape == (7,)
    assert np.all(q >= arm.q_min) and np.all(q <= arm.q_max)
    p, quat = arm.fk(q[None])
    p_ref, quat_ref = _canonical()
    assert np.linalg.norm(p[0] - p_ref) < 1e-4
    assert abs(abs(float(quat[0] @ quat_ref)) - 1.0) < 1e-8


def test_starts_near_the_canonical_pose_stay_on_its_branch(arm):
    """Prior samples start within a few mm and a fraction of a degree of the canonical pose (first-frame error);
    each such start must converge next to the start configuration, not on another branch of the 7-DoF arm."""
    q_start = start_configuration(arm, load_description().arm.q_home)
    pos, quat = _perturbed(300, pos_m=0.005, rot_deg=1.5, seed=0)
    q = start_ik(arm, q_start, load_description().arm.q_home, pos, quat)
    assert np.abs(q - q_start).max() < 0.15
    p, _ = arm.fk(q)
    assert np.linalg.norm(p - pos, axis=1).max() < 1e-4


def test_a_solve_from_q_home_does_not_keep_the_branch(arm):
    """Why near starts are warm-started at the start configuration: solved from q_home (2.9 rad away), some of
    the same nearby starts end on other branches. If this ever stops holding, the start configuration is still
    correct, but this test documents the failure it prevents."""
    desc = load_description()
    q_start = start_configuration(arm, desc.arm.q_home)
    pos, quat = _perturbed(300, pos_m=0.005, rot_deg=1.5, seed=0)
    q = arm.ik(pos, quat, np.repeat(desc.arm.q_home[None], len(pos), axis=0)).q
    assert (np.abs(q - q_start).max(axis=1) > 0.5).any()


def test_start_configuration_rejects_an_unreachable_start():
    class Unreachable:
        def ik(self, pos, quat, q0):
            from dsr.kernels.arm import ArmIkResult

            return ArmIkResult(q=q0.copy(), pos_err=np.ones(1), rot_err=np.ones(1), iterations=np.ones(1, np.int32),
                               converged=np.zeros(1, np.uint8))

    with pytest.raises(ValueError, match="canonical start pose"):
        start_configuration(Unreachable(), np.zeros(7))


def test_env_starts_every_episode_from_the_start_configuration():
    """References whose wrist is turned by up to 1.5 deg and moved by up to 5 mm start the arm next to q_start."""
    from dsr.data.features import FEATURE_SLICES
    from dsr.references.samplers import make_reference_sampler
    from dsr.rl.config import load_rl_config
    from dsr.rl.train import make_env, make_sim_config

    cfg = load_rl_config("tiny", task="book", action="kinematic_retargeting")
    sampler = make_reference_sampler(cfg, None, make_sim_config(cfg).physics.policy_dt)
    env, _ = make_env(cfg, reference_sampler=sampler)
    try:
        n = env.num_envs
        refs = [np.array(r) for r in sampler(np.arange(n), np.random.default_rng(0))]  # (T_i, 93) each
        pos, quat = _perturbed(n, pos_m=0.005, rot_deg=1.5, seed=1)
        p0, R0 = canonical_start_pose()
        dR = kernels.quat_to_matrix(np.ascontiguousarray(quat)) @ R0.T  # (n, 3, 3): the turn of each start
        for k, r in enumerate(refs):  # every frame's wrist turned and moved as its start is
            R_w = kernels.rot6d_to_matrix(np.ascontiguousarray(r[:, FEATURE_SLICES["wrist_rot6d"]]))
            r[:, FEATURE_SLICES["wrist_rot6d"]] = kernels.matrix_to_rot6d(np.ascontiguousarray(dR[k] @ R_w))
            r[:, FEATURE_SLICES["wrist_pos"]] += pos[k] - p0
        env.reset(references=refs)
        q_arm = env.phys.qpos()[:, env.layout.arm_qpos_adr]
        assert np.abs(q_arm - env.q_start).max() < 0.15
        assert np.abs(np.asarray(env.arm_warm) - q_arm).max() < 1e-12
    finally:
        env.close()


def test_a_start_far_from_the_canonical_pose_is_solved_from_q_home(arm):
    desc = load_description()
    q_start = start_configuration(arm, desc.arm.q_home)
    p, quat = _canonical()
    pos = np.array([p + [NEAR_START_M + 0.02, 0.0, 0.0], p])
    q_far = start_ik(arm, q_start, desc.arm.q_home, pos[:1], quat[None])
    np.testing.assert_array_equal(q_far, arm.ik(pos[:1], quat[None], desc.arm.q_home[None]).q)
    q_near = start_ik(arm, q_start, desc.arm.q_home, pos[1:], quat[None])
    np.testing.assert_array_equal(q_near, arm.ik(pos[1:], quat[None], q_start[None]).q)
    R_turn = kernels.axis_angle_to_matrix(np.array([[0.0, 0.0, np.deg2rad(NEAR_START_DEG + 5)]]))
    turned = kernels.matrix_to_quat(np.ascontiguousarray(R_turn @ canonical_start_pose()[1]))
    np.testing.assert_array_equal(start_ik(arm, q_start, desc.arm.q_home, pos[1:], turned),
                                  arm.ik(pos[1:], turned, desc.arm.q_home[None]).q)


#: the canonical start pose's branch farthest inside the joint limits (python scripts/start_branches.py --widest 4000)
WIDEST = (0.52, -1.05, -1.34, -2.78, 2.31, 2.71, 0.48)


@pytest.fixture
def widest_can(tmp_path, monkeypatch):
    """A task of one's own: the watering can with its start on the WIDEST branch (arm_start_near)."""
    from dsr.tasks import registry

    (tmp_path / "can_widest.yaml").write_text(f"base: watering_can\nbenchmark_index: null\n"
                                              f"arm_start_near: {list(WIDEST)}\n")
    monkeypatch.setenv(registry.TASKS_DIR_ENV, str(tmp_path))
    registry.reload()
    yield "can_widest"
    monkeypatch.delenv(registry.TASKS_DIR_ENV)
    registry.reload()


def test_a_start_branch_of_one_s_own_reaches_the_canonical_pose_farther_inside_the_limits(arm):
    """Solved next to arm_start_near: the same canonical start pose on another branch, every joint farther from
    its limits than on the branch solved from q_home; the runtime starts there too."""
    from dsr.deploy.policy import ZeroResidualPolicy
    from dsr.deploy.runtime import FixedReference, PolicyRuntime

    desc = load_description()
    q_default = start_configuration(arm, desc.arm.q_home)
    q = start_configuration(arm, desc.arm.q_home, WIDEST)
    p, quat = arm.fk(q[None])
    p_ref, quat_ref = _canonical()
    assert np.linalg.norm(p[0] - p_ref) < 1e-4
    assert abs(abs(float(quat[0] @ quat_ref)) - 1.0) < 1e-8
    margin = lambda x: np.minimum(x - arm.q_min, arm.q_max - x).min()
    assert margin(q) > margin(q_default) + 0.1
    assert np.abs(q - q_default).max() > 0.5  # another branch, not the same one moved
    rt = PolicyRuntime(ZeroResidualPolicy(), FixedReference(np.zeros((2, 93))), start_near=WIDEST)
    np.testing.assert_allclose(rt.q_start, q, atol=1e-12)


def test_the_environment_starts_on_the_task_s_branch(widest_can):
    from dsr.rl.config import load_rl_config
    from dsr.rl.train import make_env
    from dsr.tasks import load_task_config

    desc = load_description()
    assert load_task_config(widest_can).arm_start_near == WIDEST
    assert load_task_config("watering_can").arm_start_near is None
    for task, near in ((widest_can, WIDEST), ("watering_can", None)):
        env, _ = make_env(load_rl_config("tiny", task=task, action="kinematic_retargeting"))
        try:
            np.testing.assert_allclose(env.q_start, start_configuration(env.arm, desc.arm.q_home, near), atol=1e-12)
        finally:
            env.close()
