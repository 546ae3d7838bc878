"""Batched environment (dsr.sim.env), physics backend, domain randomization, config loading, rsl-rl adapter."""
from __future__ import annotations

import mujoco
import numpy as np
import pytest

from dsr import kernels
from dsr.data.demos import make_demo
from dsr.data.features import to_features
from dsr.data.schema import FEATURE_DIM
from dsr.sim.backend import RolloutBackend
from dsr.sim.config import ACTION_REPRESENTATIONS, KNOWN_TASKS, RandomizationConfig, load_sim_config
from dsr.sim.env import OBS_DIMS, DexEnv
from dsr.sim.randomization import PARAM_NAMES, DomainRandomizer
from dsr.sim.reference import ReferenceBank
from dsr.sim.scene import build_scene

_SCENES: dict = {}


@pytest.fixture(autouse=True)
def _in_tmp_dir(tmp_path, monkeypatch):
    """MuJoCo appends its warnings (the divergence tests provoke some) to MUJOCO_LOG.TXT in the working dir."""
    monkeypatch.chdir(tmp_path)


def scene(task="bottle"):
    if task not in _SCENES:
        _SCENES[task] = build_scene(task)
    return _SCENES[task]


def handmade_reference(num_frames: int = 40, shift=(0.0, 0.0)) -> np.ndarray:
    """A (T, 93) reference: the wrist descends toward the object, palm down, fingers forward (+x); fingertips
    close from a straight to a curled pose (FK of the hand model); the object rests at the initial region."""
    T = num_frames
    s = np.linspace(0.0, 1.0, T)[:, None]
    x = np.zeros((T, FEATURE_DIM))
    start, end = np.array([0.40, 0.0, 0.35]), np.array([0.45, 0.0, 0.22])
    x[:, 0:3] = start + s * (end - start) + np.array([shift[0], shift[1], 0.0])
    R = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]])  # wrist +x (palm) down, +z forward
    x[:, 3:9] = kernels.matrix_to_rot6d(R)
    x[:, 9:12] = np.array([0.55 + shift[0], shift[1], 0.06])
    x[:, 12:18] = kernels.matrix_to_rot6d(np.eye(3))
    hand = kernels.HandKinematics.from_description()
    q = hand.q_min + (0.2 + 0.4 * s) * (hand.q_max - hand.q_min)
    tips = hand.fk(q)
    kp = np.zeros((T, 25, 3))
    for f in range(4):
        for k in range(5):
            kp[:, 5 * f + k] = tips[:, f] * (k + 1) / 5.0
    kp[:, 20:] = kp[:, 15:20]
    x[:, 18:] = kp.reshape(T, 75)
    return x


def make_env(n=4, representation="task_residual", task="bottle", dr=True, seed=0, nthread=0, refs=None,
             randomization=None, **kw):
    cfg = load_sim_config(task=task, num_envs=n, seed=seed, action={"representation": representation},
                          randomization={"enabled": dr, **(randomization or {})}, physics={"nthread": nthread}, **kw)
    refs = refs if refs is not None else [handmade_reference(40, (0.01 * i, 0.0)) for i in range(n)]
    model, index = scene(task)
    return DexEnv(cfg, refs, model=model, index=index)


def test_observation_shapes_match_table8():
    env = make_env(3)
    obs = env.observe(history=True)
    for name, dim in OBS_DIMS.items():
        assert obs[name].shape == (3, dim), name
    assert (OBS_DIMS["p_arm"], OBS_DIMS["p_hand"], OBS_DIMS["b"], OBS_DIMS["f"], OBS_DIMS["tau_hat"]) == (23, 44, 11, 33, 46)
    assert obs["H_full"].shape == (3, 30, 67) and obs["H_hand"].shape == (3, 30, 44)
    p0 = np.concatenate([obs["p_arm"], obs["p_hand"]], axis=1).copy()
    obs, r, d, info = env.step(np.zeros((3, env.num_actions)))
    assert r.shape == (3,) and d.shape == (3,) and info["reward_terms"].shape == (3, 6)
    assert set(np.unique(obs["b"])) <= {0.0, 1.0}
    assert np.all(np.linalg.norm(obs["f"].reshape(3, 11, 3), axis=2) <= 1.0 + 1e-12)
    # the history: the newest row is the current proprioception, the one before the first step's
    first = np.concatenate([obs["p_arm"], obs["p_hand"]], axis=1).copy()
    for _ in range(2):
        obs, *_ = env.step(np.zeros((3, env.num_actions)))
    H = env.observe(history=True)["H_full"]
    np.testing.assert_array_equal(H[:, -1], np.concatenate([obs["p_arm"], obs["p_hand"]], axis=1))
    np.testing.assert_array_equal(H[:, -3], first)
    np.testing.assert_array_equal(H[:, :-3], np.repeat(p0[:, None], 27, axis=1))  # reset: filled with the start
    env.close()


def test_observations_are_consistent_with_the_model_sites():
    """p_arm's wrist and p_hand's fingertips (C++ FK of the measured q) equal the MuJoCo sites."""
    env = make_env(2, dr=False)
    for _ in range(3):
        obs, *_ = env.step(np.zeros((2, env.num_actions)))
    model, index = env.model, env.index
    data = mujoco.MjData(model)
    for i in range(2):
        data.qpos[:] = env.backend.qpos()[i]
        mujoco.mj_kinematics(model, data)
        np.testing.assert_allclose(obs["p_arm"][i, 7:10], data.site_xpos[index.site_wrist], atol=1e-9)
        np.testing.assert_allclose(obs["p_hand"][i, 16:28].reshape(4, 3), data.site_xpos[index.site_tips], atol=1e-9)
    env.close()


@pytest.mark.parametrize("task", KNOWN_TASKS)
def test_kinematic_retargeting_runs_end_to_end(task):
    """Each task's demo as the reference, through IK, to the episode's end: finite, tracked, timed out."""
    refs = [to_features(make_demo(task, yaw=0.2 * i, seed=i)) for i in range(2)]
    env = make_env(2, "kinematic_retargeting", task=task, dr=False, refs=refs)
    steps = int(env.episode_length().max())
    timed_out = np.zeros(2, dtype=bool)
    joint_err = []
    for _ in range(steps):
        obs, r, d, info = env.step(None)
        assert all(np.isfinite(v).all() for v in obs.values()) and np.isfinite(r).all()
        assert info["num_diverged"] == 0
        timed_out |= info["time_outs"]
        joint_err.append(np.abs(obs["p_arm"][:, :7] - obs["p_arm"][:, 16:23]).max(axis=1))
    assert timed_out.all()
    # the arm follows the IK's joint targets (the demos' wrist poses are not all within the Panda's reach, so
    # the wrist's distance to its reference is not a property of this pipeline)
    assert np.median(np.concatenate(joint_err)) < 0.15  # servo lag behind moving targets; wrong wiring: ~1 rad
    env.close()


@pytest.mark.parametrize("representation", ACTION_REPRESENTATIONS)
def test_random_actions_never_produce_nan(representation):
    env = make_env(4, representation, dr=True)
    rng = np.random.default_rng(1)
    for _ in range(25):
        obs, r, d, info = env.step(rng.uniform(-1, 1, (4, env.num_actions)))
        assert all(np.isfinite(v).all() for v in obs.values()), representation
        assert np.isfinite(r).all()
    env.close()


def test_fixed_seed_reproduces_observations_over_100_steps():
    def run(nthread):
        env = make_env(4, "task_residual", dr=True, seed=7, nthread=nthread)
        rng = np.random.default_rng(3)
        out = []
        for _ in range(100):
            obs, r, d, info = env.step(rng.uniform(-1, 1, (4, env.num_actions)))
            out.append(np.concatenate([obs[k] for k in OBS_DIMS], axis=1).copy())
        env.close()
        return np.stack(out)

    a, b, c = run(0), run(0), run(2)
    np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(a, c)  # the thread count does not change the results


def test_different_seeds_differ():
    a = make_env(2, seed=1).observe()["e"]
    b = make_env(2, seed=2).observe()["e"]
    assert not np.array_equal(a, b)


def test_reset_subset_leaves_the_others():
    env = make_env(3, dr=False)
    for _ in range(5):
        env.step(np.zeros((3, env.num_actions)))
    before = env.backend.qpos().copy()
    new_ref = [handmade_reference(30, (0.02, 0.01))]
    env.reset([1], references=new_ref)
    after = env.backend.qpos()
    np.testing.assert_array_equal(after[[0, 2]], before[[0, 2]])
    assert list(env.t) == [5, 0, 5]
    assert env.refs.length[1] == 30
    np.testing.assert_allclose(after[1, env.layout.object_qpos_adr[:3]], [0.57, 0.01, 0.06])
    env.close()


def test_divergence_resets_only_the_affected_instance():
    env = make_env(3, dr=False)
    env.step(np.zeros((3, env.num_actions)))
    # blow up instance 2: a huge joint velocity
    rows = env.backend._state
    rows[2, 1 + env.model.nq + int(env.layout.arm_qvel_adr[0])] = 1e9
    obs, r, d, info = env.step(np.zeros((3, env.num_actions)))
    assert info["diverged"].tolist() == [False, False, True]
    assert info["num_diverged"] == 1 and r[2] == 0.0 and d[2]
    assert list(env.t) == [2, 2, 0]
    assert all(np.isfinite(v).all() for v in obs.values())
    env.close()


@pytest.mark.parametrize("reading", ["last", "mean"])
def test_backend_equals_sequential_mj_step(reading):
    """qpos, qvel after S substeps and the sensors of the last one, or with sensor_reading "mean" their mean over
    the S substeps, equal S mj_step calls'."""
    model, _ = scene("bottle")
    m = __import__("copy").copy(model)
    n, S = 3, 6
    be = RolloutBackend(m, n, nthread=2, sensor_reading=reading)
    rng = np.random.default_rng(0)
    qpos = np.repeat(m.qpos0[None], n, axis=0)
    qpos[:, :7] = m.key_qpos[0, :7] + 0.1 * rng.standard_normal((n, 7))
    be.reset(np.arange(n), qpos, np.zeros((n, m.nv)))
    ctrl = m.key_ctrl[0] + 0.05 * rng.standard_normal((n, S, m.nu))
    be.set_controls(ctrl)
    be.step(S)
    for i in range(n):
        d = mujoco.MjData(m)
        d.qpos[:] = qpos[i]
        readings = []
        for k in range(S):
            d.ctrl[:] = ctrl[i, k]
            mujoco.mj_step(m, d)
            readings.append(d.sensordata.copy())
        np.testing.assert_allclose(be.qpos()[i], d.qpos, atol=1e-12)
        np.testing.assert_allclose(be.qvel()[i], d.qvel, atol=1e-10)
        expected = np.mean(readings, axis=0) if reading == "mean" else readings[-1]
        np.testing.assert_allclose(be.sensordata()[i], expected, atol=1e-8)
    assert not be.diverged().any()
    be.close()


def test_randomized_parameters_stay_in_table9_ranges():
    cfg = RandomizationConfig()
    model, index = scene("bottle")
    env = make_env(2)
    rnd = DomainRandomizer(cfg, env.model, env.layout, 2)
    samples = rnd.sample(np.random.default_rng(0), 2000)
    table9 = {"robot_mass_scale": (0.5, 1.5), "robot_static_friction": (0.2, 1.0), "robot_dynamic_friction": (0.2, 1.0),
              "robot_restitution": (0.0, 0.4), "joint_stiffness_scale": (0.5, 1.5), "joint_damping_scale": (0.3, 3.0),
              "joint_limit_scale": (0.95, 1.05), "joint_friction_scale": (0.8, 1.2), "armature_scale": (0.8, 1.2),
              "object_mass": (0.1, 1.0), "object_static_friction": (0.2, 0.6), "object_dynamic_friction": (0.2, 0.6),
              "object_restitution": (0.0, 0.4), "object_com_offset": (-0.02, 0.02), "object_scale": (0.95, 1.05),
              "desk_static_friction": (0.5, 1.1), "desk_dynamic_friction": (0.5, 1.1), "desk_restitution": (0.0, 0.4),
              "gravity_z_offset": (0.0, 0.5)}
    assert set(samples) == set(table9) == set(PARAM_NAMES)
    for name, (lo, hi) in table9.items():
        v = samples[name]
        assert v.min() >= lo and v.max() <= hi, name
        assert v.max() - v.min() > 0.9 * (hi - lo), name  # the whole range is used
    # what the environment wrote into instance 0's model is what it reports
    p = {k: v[0] for k, v in env.randomizer.params.items()}
    m0 = env.backend.instance_model(0)
    ob = env.layout.object_body_id
    assert m0.body_mass[ob] == pytest.approx(p["object_mass"])
    np.testing.assert_allclose(m0.geom_friction[env.layout.object_geom_ids, 0], p["object_static_friction"])
    assert m0.opt.gravity[2] == pytest.approx(env.model.opt.gravity[2] + p["gravity_z_offset"])
    act = env.layout.actuator_ids
    np.testing.assert_allclose(m0.actuator_gainprm[act, 0], env.model.actuator_gainprm[act, 0] * p["joint_stiffness_scale"])
    np.testing.assert_allclose(env.observe()["e"][0, 0], p["object_mass"])
    for name, (lo, hi) in table9.items():
        v = env.randomizer.params[name]
        assert v.min() >= lo and v.max() <= hi, name
    env.close()


def test_each_instance_steps_with_its_own_randomized_model():
    """Identical references and actions: with randomization the instances' physics differ, without it they do
    not (the rollout gets the per-instance model list)."""
    ref = [handmade_reference(40)] * 3
    for dr in (False, True):
        env = make_env(3, "kinematic_retargeting", dr=dr, refs=ref)
        for _ in range(5):
            env.step(None)
        q = env.backend.qpos()
        same = np.array_equal(q[0], q[1]) and np.array_equal(q[1], q[2])
        assert same == (not dr)
        env.close()


def test_restitution_maps_onto_the_contact_damping_by_default():
    from dsr.sim.randomization import restitution_solref

    env = make_env(2)
    m0, p = env.backend.instance_model(0), env.randomizer.params
    g = env.layout.object_geom_ids
    np.testing.assert_allclose(m0.geom_solref[g], np.broadcast_to(restitution_solref(p["object_restitution"][0]), (len(g), 2)))
    env.close()
    env = make_env(2, randomization={"restitution_via_damping": False})
    np.testing.assert_array_equal(env.backend.instance_model(0).geom_solref, env.model.geom_solref)
    env.close()


def drop_rebound(model, object_qpos_adr, height: float = 0.15) -> float:
    """Rebound coefficient of the object dropped ``height`` onto the table from the scene's keyframe pose: its
    upward over its downward speed at the first bounce (1 s at the scene's 120 Hz)."""
    data = mujoco.MjData(model)
    z_adr = int(np.asarray(object_qpos_adr)[2])
    mujoco.mj_resetDataKeyframe(model, data, 0)
    data.qpos[z_adr] += height
    z = []
    for _ in range(120):
        mujoco.mj_step(model, data)
        z.append(data.qpos[z_adr])
    vz = np.diff(z) / model.opt.timestep
    i = int(np.argmin(vz[:60]))
    return float(-vz[i:i + 30].max() / vz[i])


def test_restitution_solref_gives_the_rebound_it_names():
    """Drop the bowl on the table with both contact sides at restitution e: the measured rebound coefficient
    (upward over downward speed at the bounce) grows with e and stays near it (MuJoCo's discrete soft contact adds
    a small rebound of its own at e = 0)."""
    from dsr.sim.randomization import restitution_solref
    from dsr.sim.scene import build_scene

    model, index = build_scene("bowl")  # a private model: the test writes its solref
    geoms = np.concatenate([np.asarray(index.object_geom_ids), np.atleast_1d(index.table_geom_id)])
    measured = []
    for e in (0.0, 0.2, 0.4):
        model.geom_solref[geoms] = restitution_solref(e)
        measured.append(drop_rebound(model, index.object_qpos_adr))
    assert measured[0] < measured[1] < measured[2]
    np.testing.assert_allclose(measured, [0.0, 0.2, 0.4], atol=0.12)


def test_randomization_off_keeps_the_nominal_model():
    env = make_env(2, dr=False)
    assert not env.backend._private.any()
    assert env.randomizer.params["robot_mass_scale"].tolist() == [1.0, 1.0]
    assert env.randomizer.params["object_mass"][0] == pytest.approx(env.model.body_mass[env.layout.object_body_id])
    env.close()


@pytest.mark.parametrize("overrides, key", [
    ({"task": "juggling"}, "sim.task"),
    ({"action": {"representation": "telepathy"}}, "sim.action.representation"),
    ({"action": {"alpha": 1.5}}, "sim.action.alpha"),
    ({"physics": {"substeps": 0}}, "sim.physics.substeps"),
    ({"randomization": {"object_mass": [0.5, 0.1]}}, "sim.randomization.object_mass"),
    ({"randomization": {"robot_restitution": [0.0, 3.0]}}, "sim.randomization.robot_restitution"),
    ({"observation": {"histroy": 30}}, "sim.observation.histroy"),
    ({"observation": {"contact_reading": "median"}}, "sim.observation.contact_reading"),
    ({"num_envs": 0}, "sim.num_envs"),
    ({"physics": {"nthread": "two"}}, "sim.physics.nthread"),
    ({"physics": {"object_deviation_limit": -0.1}}, "sim.physics.object_deviation_limit"),
    ({"contact": {"cone": "round"}}, "sim.contact"),
    ({"contact": {"condimm": 3}}, "sim.contact.condimm"),
])
def test_bad_configs_fail_naming_the_key(overrides, key):
    with pytest.raises(ValueError, match=key.replace(".", r"\.")):
        load_sim_config(**overrides)


def test_yaml_configs_load(tmp_path):
    from tests.conftest import REPO_ROOT

    root = REPO_ROOT / "configs" / "sim"
    files = sorted(root.glob("*.yaml"))
    assert files
    reps = {load_sim_config(f).action.representation for f in files}
    assert reps == set(ACTION_REPRESENTATIONS)
    bad = tmp_path / "bad.yaml"
    bad.write_text("action:\n  representation: task_residual\n  wrist_pos_limit: -1\n")
    with pytest.raises(ValueError, match=r"bad\.yaml.*action\.wrist_pos_limit"):
        load_sim_config(bad)


def test_resolved_config_round_trips(tmp_path):
    from dsr.sim.config import save_sim_config, sim_config_to_dict

    cfg = load_sim_config(task="book", num_envs=3, action={"representation": "object_centric", "alpha": 0.5},
                          randomization={"object_mass": [0.2, 0.3]}, contact={"cone": "elliptic"})
    path = save_sim_config(cfg, tmp_path / "run" / "sim.yaml")
    assert sim_config_to_dict(load_sim_config(path)) == sim_config_to_dict(cfg)


def test_reference_bank_decodes_the_feature_layout():
    x = handmade_reference(10)
    bank = ReferenceBank(2)
    bank.assign([0, 1], [x, x[:6]])
    assert bank.length.tolist() == [10, 6]
    fr = bank.frame(np.array([3, 8]))
    np.testing.assert_allclose(fr["wrist_pos"][0], x[3, :3])
    np.testing.assert_allclose(fr["wrist_pos"][1], x[5, :3])  # clamped to the last frame
    R = kernels.quat_to_matrix(fr["wrist_quat"][:1])[0]
    np.testing.assert_allclose(kernels.matrix_to_rot6d(R[None])[0], x[3, 3:9], atol=1e-12)
    kp = x[3, 18:].reshape(25, 3)
    np.testing.assert_allclose(fr["tips_wrist"][0].reshape(4, 3), kp[[4, 9, 14, 19]])
    np.testing.assert_allclose(fr["tips_world"][0].reshape(4, 3), kp[[4, 9, 14, 19]] @ R.T + x[3, :3], atol=1e-12)
    with pytest.raises(ValueError, match="references"):
        bank.assign([0], [np.zeros((5, 92))])


def test_rslrl_adapter_groups_and_one_ppo_iteration(tmp_path):
    torch = pytest.importorskip("torch")
    from rsl_rl.runners import OnPolicyRunner

    from dsr.sim.rslrl import GROUP_DIMS, RslRlVecEnv

    venv = RslRlVecEnv(make_env(4), groups=tuple(GROUP_DIMS))
    td = venv.get_observations()
    for g, dim in GROUP_DIMS.items():
        assert tuple(td[g].shape) == (4, dim), g
    # the per-block groups are the Table 8 blocks the combined groups are made of
    assert torch.equal(td["actor"], torch.cat([td[k] for k in ("e", "p_hand", "p_arm", "b", "f", "tau_hat")], 1))
    assert torch.equal(td["critic"][:, :57], td["priv"])
    obs, rew, done, extras = venv.step(torch.zeros(4, venv.num_actions))
    assert rew.shape == (4,) and done.shape == (4,) and "time_outs" in extras
    cfg = {
        "num_steps_per_env": 4, "save_interval": 1000, "obs_groups": {"actor": ["actor"], "critic": ["critic"]},
        "actor": {"class_name": "MLPModel", "hidden_dims": [32], "activation": "elu", "obs_normalization": True,
                  "distribution_cfg": {"class_name": "GaussianDistribution", "init_std": 1.0, "std_type": "scalar"}},
        "critic": {"class_name": "MLPModel", "hidden_dims": [32], "activation": "elu", "obs_normalization": True},
        "algorithm": {"class_name": "PPO", "num_learning_epochs": 1, "num_mini_batches": 1, "clip_param": 0.2,
                      "gamma": 0.99, "lam": 0.95, "value_loss_coef": 1.0, "entropy_coef": 0.005,
                      "learning_rate": 1e-3, "max_grad_norm": 1.0, "schedule": "fixed", "desired_kl": 0.01},
        "logger": "tensorboard",
    }
    runner = OnPolicyRunner(venv, cfg, log_dir=str(tmp_path), device="cpu")
    runner.learn(1)
    with torch.inference_mode():
        a = runner.get_inference_policy("cpu")(venv.get_observations())
    assert tuple(a.shape) == (4, 18) and torch.isfinite(a).all()
    venv.env.close()


def test_rslrl_distillation_uses_the_student_and_teacher_groups(tmp_path):
    torch = pytest.importorskip("torch")
    from rsl_rl.runners import DistillationRunner

    from dsr.sim.rslrl import RslRlVecEnv

    venv = RslRlVecEnv(make_env(2))
    cfg = {
        "num_steps_per_env": 3, "save_interval": 1000,
        "obs_groups": {"student": ["student"], "teacher": ["teacher"]},
        "student": {"class_name": "MLPModel", "hidden_dims": [16], "obs_normalization": True,
                    "distribution_cfg": {"class_name": "GaussianDistribution", "init_std": 0.1}},
        "teacher": {"class_name": "MLPModel", "hidden_dims": [16], "obs_normalization": True,
                    "distribution_cfg": {"class_name": "GaussianDistribution", "init_std": 0.1}},
        "algorithm": {"class_name": "Distillation", "num_learning_epochs": 1, "gradient_length": 3,
                      "learning_rate": 1e-3, "loss_type": "mse"},
        "logger": "tensorboard",
    }
    runner = DistillationRunner(venv, cfg, log_dir=str(tmp_path), device="cpu")
    runner.alg.teacher_loaded = True  # an untrained teacher is enough to exercise the data path
    runner.learn(1)
    with torch.inference_mode():
        a = runner.get_inference_policy("cpu")(venv.get_observations())
    assert tuple(a.shape) == (2, 18) and torch.isfinite(a).all()
    with pytest.raises(ValueError, match="groups"):
        RslRlVecEnv(venv.env, groups=("actor", "bogus"))
    venv.env.close()


def test_contact_blocks_equal_the_scene_reading_in_a_grasp():
    """b and f are dsr.sim.scene.read_contacts of the backend's sensor reading (with the env's threshold/scale),
    and a retargeted grasp of the can does touch it."""
    from dsr.sim.reference import ReferenceBank
    from dsr.sim.scene import read_contacts

    x = to_features(make_demo("bottle", yaw=0.0, seed=0))
    bank = ReferenceBank(1)
    bank.assign([0], [x])
    g = int(np.argmin(np.linalg.norm(bank.tips_world[0].reshape(-1, 4, 3).mean(axis=1) - bank.object_pos[0], axis=1)))
    env = make_env(2, "kinematic_retargeting", dr=False, refs=[x[max(0, g - 5):]] * 2)
    touched = 0.0
    for _ in range(10):
        obs, *_ = env.step(None)
        touched = max(touched, obs["b"].sum(axis=1).min())
    oc = env.cfg.observation
    b, f = read_contacts(env.backend.sensordata(), env.index, force_scale=oc.force_scale, threshold=oc.contact_threshold)
    np.testing.assert_array_equal(obs["b"], b)
    np.testing.assert_allclose(obs["f"], f, atol=1e-15)
    assert touched >= 1
    env.close()


def test_mean_contact_reading_gives_b_and_f_of_the_substeps_mean_force():
    """With observation.contact_reading "mean" the env sets its backend to average the sensors over the policy
    step's substeps and b, f are read_contacts of that mean; a backend that cannot is refused, naming the key."""
    from dsr.sim.backend import PhysicsBackend
    from dsr.sim.scene import read_contacts

    x = to_features(make_demo("bottle", yaw=0.0, seed=0))
    model, index = scene("bottle")
    given = RolloutBackend(__import__("copy").copy(model), 2, nthread=0)  # reads "last" until the env sets it
    cfg = load_sim_config(task="bottle", num_envs=2, randomization={"enabled": False},
                          action={"representation": "kinematic_retargeting"}, observation={"contact_reading": "mean"})
    env = DexEnv(cfg, [x[60:]] * 2, model=model, index=index, backend=given)
    assert env.backend is given and given.sensor_reading == "mean"
    for _ in range(5):
        obs, *_ = env.step(None)
    window = given.substep_sensordata()
    np.testing.assert_allclose(given.sensordata(), window.mean(axis=1), atol=1e-15)
    oc = env.cfg.observation
    b, f = read_contacts(given.sensordata(), env.index, force_scale=oc.force_scale, threshold=oc.contact_threshold)
    np.testing.assert_array_equal(obs["b"], b)
    np.testing.assert_allclose(obs["f"], f, atol=1e-15)
    assert obs["b"].sum() >= 1  # the retargeted grasp touches the can
    env.close()
    with pytest.raises(ValueError, match=r"sim\.observation\.contact_reading"):
        PhysicsBackend.set_sensor_reading(RolloutBackend(model, 1, nthread=0), "mean")  # the interface's default
    with pytest.raises(ValueError, match="sensor_reading"):
        RolloutBackend(model, 1, sensor_reading="median")


def test_object_deviation_limit_terminates_only_the_instance_that_lost_the_object():
    """Instance 1's reference carries the object 0.3 m away from step 5 on while the object stays on the table:
    with the limit it is terminated (not timed out) at the first step beyond 0.10 m, instance 0 runs on."""
    refs = [handmade_reference(40), handmade_reference(40)]
    refs[1][5:, 9:12] += np.array([0.0, 0.3, 0.0])
    for limit, expect in ((0.10, True), (0.0, False)):
        cfg = load_sim_config(task="bottle", num_envs=2, action={"representation": "kinematic_retargeting"},
                              randomization={"enabled": False},
                              physics={"nthread": 0, "object_deviation_limit": limit})
        env = DexEnv(cfg, [r.copy() for r in refs], *scene("bottle"))
        ended = np.zeros(2, dtype=bool)
        for t in range(10):
            _, _, done, info = env.step(None)
            assert not info["time_outs"].any()
            if info["terminated"][1] and not ended[1]:
                assert t + 1 == 5 and info["object_pos_err"][1] > 0.10
            ended |= info["terminated"]
        assert ended.tolist() == [False, expect]
        env.close()


def test_randomization_strength_shrinks_every_range_toward_the_nominal_model():
    from hypothesis import given, settings
    from hypothesis import strategies as st

    model, index = scene("bowl")
    from dsr.sim.layout import SceneLayout

    rnd = DomainRandomizer(RandomizationConfig(), model, SceneLayout.from_index(model, index), 4)
    full = rnd.ranges()
    rnd.strength = 0.0
    for name, (lo, hi) in rnd.ranges().items():  # strength 0: the nominal value (clipped into the Table 9 range)
        np.testing.assert_allclose(lo, hi)
        np.testing.assert_allclose(lo, np.clip(rnd.nominal[name], *full[name]))

    @settings(max_examples=25, deadline=None)
    @given(st.floats(0.0, 1.0), st.floats(0.0, 1.0))
    def nested(a, b):
        (a, b) = sorted((a, b))
        rnd.strength = a
        ra = rnd.ranges()
        rnd.strength = b
        rb = rnd.ranges()
        for name in full:  # a weaker strength's range lies inside a stronger one's, all inside Table 9's
            assert np.all(rb[name][0] <= ra[name][0] + 1e-12) and np.all(ra[name][1] <= rb[name][1] + 1e-12)
            assert np.all(full[name][0] - 1e-12 <= rb[name][0]) and np.all(rb[name][1] <= full[name][1] + 1e-12)
        draws = rnd.sample(np.random.default_rng(0), 64)
        for name, v in draws.items():
            assert np.all(v >= rb[name][0] - 1e-12) and np.all(v <= rb[name][1] + 1e-12)

    nested()


def _three_sided_contact_model():
    """A desk plane, an object box resting on it, and a robot box pressing on both (three contact pairs)."""
    xml = """<mujoco><worldbody><geom name="desk" type="plane" size="1 1 .1"/>
      <body pos="0 0 0.099"><freejoint/><geom name="object" type="box" size=".1 .1 .1"/></body>
      <body pos="0.199 0 0.099"><freejoint/><geom name="robot" type="box" size=".1 .1 .1"/></body>
      </worldbody></mujoco>"""
    return mujoco.MjModel.from_xml_string(xml)


def test_averaged_contact_sides_give_each_pair_the_mean_of_its_sides_under_mujocos_rules():
    """MuJoCo itself (mj_forward) combines the side values: the hand-object and object-desk contacts get the
    means of their two sides, for friction and for restitution (direct solref)."""
    from hypothesis import given, settings
    from hypothesis import strategies as st

    from dsr.sim.randomization import averaged_friction_sides, averaged_solref_sides, restitution_solref

    model = _three_sided_contact_model()
    data = mujoco.MjData(model)
    desk, obj, robot = (mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, n) for n in ("desk", "object", "robot"))
    mu, e = st.floats(0.01, 1.0), st.floats(0.0, 1.0)  # MuJoCo clamps a friction to at least mjMINMU = 1e-5

    @settings(max_examples=30, deadline=None)
    @given(mu, mu, mu, e, e, e)
    def check(mu_r, mu_o, mu_d, e_r, e_o, e_d):
        for geoms, mu, ref in zip((robot, obj, desk), averaged_friction_sides(mu_r, mu_o, mu_d),
                                  averaged_solref_sides(e_r, e_o, e_d)):
            model.geom_friction[geoms, 0], model.geom_solref[geoms] = mu, ref
        mujoco.mj_forward(model, data)
        pairs = {frozenset((int(c.geom1), int(c.geom2))): c for c in data.contact[:data.ncon]}
        for a, b, mu, e in ((robot, obj, (mu_r + mu_o) / 2, (e_r + e_o) / 2), (obj, desk, (mu_o + mu_d) / 2, (e_o + e_d) / 2)):
            c = pairs[frozenset((a, b))]
            np.testing.assert_allclose(c.friction[0], mu, rtol=1e-12)
            np.testing.assert_allclose(c.solref, restitution_solref(e), rtol=1e-12)

    check()


def test_average_contact_combine_writes_the_pair_means_of_the_sampled_sides():
    env = make_env(3, task="bowl", randomization={"contact_combine": "average"})
    p, lay = env.randomizer.params, env.layout
    robot = np.flatnonzero(np.isin(env.model.geom_bodyid, lay.robot_body_ids))
    for i in range(3):
        m = env.backend.instance_model(i)
        side = lambda geoms: m.geom_friction[geoms, 0]  # noqa: E731
        hand_object = np.maximum(side(robot)[:, None], side(lay.object_geom_ids)[None, :])  # MuJoCo's rule
        object_desk = np.maximum(side(lay.object_geom_ids)[:, None], side(lay.desk_geom_ids)[None, :])
        np.testing.assert_allclose(hand_object, 0.5 * (p["robot_static_friction"][i] + p["object_static_friction"][i]))
        np.testing.assert_allclose(object_desk, 0.5 * (p["object_static_friction"][i] + p["desk_static_friction"][i]))
    env.close()
    with pytest.raises(ValueError, match=r"randomization\.contact_combine"):
        make_env(1, randomization={"contact_combine": "physx"})


@pytest.mark.parametrize("rule", ["mujoco", "average"])
def test_hand_contact_intrinsics_report_the_friction_mujoco_gives_the_hand_object_contact(rule):
    """With ``intrinsics_friction: hand_contact`` e's frictions are the coefficient of the hand-object contact
    itself (MuJoCo: the larger of the two geoms' written values), under either combine rule; with "object" they
    are the object's own draws."""
    env = make_env(3, task="bowl", randomization={"contact_combine": rule, "intrinsics_friction": "hand_contact"})
    lay, e = env.layout, env.randomizer.intrinsics()
    robot = np.flatnonzero(np.isin(env.model.geom_bodyid, lay.robot_body_ids))
    for i in range(3):
        m = env.backend.instance_model(i)
        hand_object = np.maximum(m.geom_friction[robot, 0][:, None], m.geom_friction[lay.object_geom_ids, 0][None, :])
        np.testing.assert_allclose(hand_object, e[i, 1])
        # the dynamic friction acts on nothing in MuJoCo: its entry combines the two sides' draws by the same rule
        p = env.randomizer.params
        r_dyn, o_dyn = p["robot_dynamic_friction"][i], p["object_dynamic_friction"][i]
        np.testing.assert_allclose(e[i, 2], max(r_dyn, o_dyn) if rule == "mujoco" else 0.5 * (r_dyn + o_dyn))
    assert np.ptp(e[:, 1]) > 0
    env.close()
    own = make_env(3, task="bowl", randomization={"contact_combine": rule})
    np.testing.assert_array_equal(own.randomizer.intrinsics()[:, 1], own.randomizer.params["object_static_friction"])
    own.close()
    with pytest.raises(ValueError, match=r"randomization\.intrinsics_friction"):
        make_env(1, randomization={"intrinsics_friction": "robot"})


def test_rslrl_success_bonus_and_time_out_bootstrap():
    """The learner's reward gains success_bonus x reward_scale exactly at the steps where an episode ends in
    success, and nowhere else; without the time-out bootstrap the adapter does not hand rsl-rl ``time_outs``."""
    torch = pytest.importorskip("torch")
    from dsr.sim.rslrl import RslRlVecEnv

    def env():
        cfg = load_sim_config(task="bottle", num_envs=3, seed=0, randomization={"enabled": False},
                              physics={"nthread": 0})
        refs = [handmade_reference(40, (0.01 * i, 0.0)) for i in range(3)]
        model, index = scene("bottle")
        always = lambda pos, quat, ref_pos, ref_quat: np.ones(len(pos), dtype=bool)  # noqa: E731
        return DexEnv(cfg, refs, model=model, index=index, success_fn=always)

    plain = RslRlVecEnv(env(), reward_scale=0.05)
    bonus = RslRlVecEnv(env(), reward_scale=0.05, success_bonus=100.0, bootstrap_time_outs=False)
    ended = False
    for _ in range(200):
        a = torch.zeros(3, plain.num_actions)
        _, r0, d0, x0 = plain.step(a)
        _, r1, d1, x1 = bonus.step(a)
        assert torch.equal(d0, d1) and "time_outs" in x0 and "time_outs" not in x1
        expected = r0 + 0.05 * 100.0 * d0.to(r0.dtype)  # every ended episode succeeds under `always`
        assert torch.allclose(r1, expected, atol=1e-4), (r0, r1, d0)
        ended |= bool(d0.any())
        if ended:
            break
    assert ended, "no episode ended within 200 steps"
    with pytest.raises(ValueError, match="success_bonus"):
        RslRlVecEnv(plain.env, success_bonus=float("nan"))
    plain.env.close()
    bonus.env.close()


def test_turning_about_the_symmetry_axis_puts_the_com_lowest_and_keeps_the_axis(rng):
    from dsr.sim.randomization import turn_com_below_axis

    q = rng.normal(size=(256, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    axis = np.array([0.0, 0.0, 1.0])
    lying = np.abs(kernels.quat_to_matrix(q).reshape(-1, 3, 3)[:, 2, :] @ axis) < np.cos(np.deg2rad(60.0))
    q = q[lying][:64]  # axes more than 60 deg from vertical: on their side
    com = rng.uniform(-0.02, 0.02, size=(len(q), 3))
    turned = turn_com_below_axis(q, com, axis)
    R, R2 = (kernels.quat_to_matrix(x).reshape(-1, 3, 3) for x in (q, turned))
    np.testing.assert_allclose(R2 @ axis, R @ axis, atol=1e-12)  # the axis stays where it was
    np.testing.assert_allclose(np.einsum("nij,nj->ni", R2, com * [0, 0, 1]),
                               np.einsum("nij,nj->ni", R, com * [0, 0, 1]), atol=1e-12)  # so does the on-axis part
    off = com * [1, 1, 0]
    angles = np.linspace(0.0, 2 * np.pi, 361)
    spun = np.stack([kernels.axis_angle_to_matrix(axis * t).reshape(3, 3) for t in angles])  # (A, 3, 3)
    lowest = np.min(np.einsum("nj,ajk,nk->na", R[:, 2, :], spun, off), axis=1)  # world z of R spun off
    height = np.einsum("nj,nj->n", R2[:, 2, :], off)
    assert np.all(height <= lowest + 1e-6)  # no turn about the axis puts it lower
    tilted = kernels.matrix_to_quat(kernels.axis_angle_to_matrix(np.array([[0.5, 0.0, 0.0], [0.0, -0.9, 0.0],
                                                                            [0.0, 0.0, 0.0]])))
    tilted = np.asarray(tilted).reshape(-1, 4)  # axes 29, 52 and 0 deg from vertical: standing on the base
    np.testing.assert_allclose(turn_com_below_axis(tilted, com[:3], axis), tilted, atol=1e-12)
    on_axis = com[:3] * [0, 0, 1]
    np.testing.assert_allclose(np.abs(turn_com_below_axis(q[:3], on_axis, axis)), np.abs(q[:3]), atol=1e-12)


@pytest.mark.parametrize("rest", [True, False])
def test_a_lying_can_with_its_com_off_the_axis_starts_at_rest_only_when_turned(rest):
    """Table 9's COM offset on the lying bottle: turned so that its COM is below the axis it stays where it was
    put; left at the reference's pose some cans roll away before the hand arrives."""
    x = to_features(make_demo("bottle", yaw=0.0, seed=0))
    n = 16
    from dsr.evaluation.sensitivity import randomize_only

    probe = make_env(1, "kinematic_retargeting", dr=False, refs=[x])
    nominal = {k: float(np.mean(v)) for k, v in probe.randomizer.nominal.items()}
    only_com = randomize_only(("object_com_offset",), nominal)  # every other term at its nominal value
    probe.close()
    env = make_env(n, "kinematic_retargeting", dr=True, refs=[x] * n,
                   randomization={**only_com, "rest_symmetric_objects": rest})
    lay = env.layout
    start = env.backend.qpos()[:, lay.object_qpos_adr[:3]].copy()
    if rest:
        from dsr.sim.randomization import turn_com_below_axis

        expected = turn_com_below_axis(env.refs.object_quat[:, 0], env.randomizer.object_com(np.arange(n)),
                                       env.task_config.symmetry_axis)
        np.testing.assert_allclose(env.backend.qpos()[:, lay.object_qpos_adr[3:]], expected, atol=1e-12)
    for _ in range(15):  # the hand is still 20 cm above the can
        env.step(None)
    moved = np.linalg.norm(env.backend.qpos()[:, lay.object_qpos_adr[:2]] - start[:, :2], axis=1)
    env.close()
    if rest:
        assert moved.max() < 0.005, moved
    else:
        assert moved.max() > 0.01, moved
