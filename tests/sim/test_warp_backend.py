"""MuJoCo Warp backend (dsr.sim.warp_backend) against the CPU backend (mujoco.rollout), on Warp's CPU device.

Parity tolerances (docs/warp_backend.md; MuJoCo Warp computes in float32, the CPU backend in float64, and the
two collide and solve with different code): over 120 policy steps (720 physics steps) of the bottle scene, from
the same state with the same controls, in free motion, a hand pushing the object and the object dropped onto
the table: |dqpos| <= 2e-3, |dqvel| <= 0.2, contact sensor forces within 2.5e-2 N, the same contact counts.
(Measured, worst world: 5.3e-4, 4.8e-2, 4.9e-3 N.) The first run compiles Warp's kernels (about 40-110 s on 2 loaded cores;
cached in Warp's kernel cache dir, $DSR_WARP_CACHE overrides it), later runs load them.
"""
from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("mujoco_warp", reason="mujoco_warp is not installed (pip install '.[warp]')")

from dsr.sim.backend import RolloutBackend  # noqa: E402
from dsr.sim.config import load_sim_config  # noqa: E402
from dsr.sim.env import DexEnv  # noqa: E402
from dsr.sim.scene import build_scene  # noqa: E402
from dsr.sim.warp_backend import SYNCED_FIELDS, WarpBackend  # noqa: E402
from tests.sim.test_sim_env import handmade_reference  # noqa: E402

QPOS_TOL, QVEL_TOL, FORCE_TOL = 2e-3, 0.2, 2.5e-2
FORCE_REL_TOL = 0.02
STEPS, SUBSTEPS = 120, 6


@pytest.fixture(autouse=True)
def _in_tmp_dir(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # MuJoCo's warning log goes to the working directory


@pytest.fixture(scope="module")
def scene():
    return build_scene("bottle")


def free_reference(T: int = 200) -> np.ndarray:
    """The wrist circles 40 cm above the table with the fingers flexing (no contact with the object)."""
    from dsr import kernels
    from dsr.data.schema import FEATURE_DIM

    s = np.linspace(0.0, 2 * np.pi, T)[:, None]
    x = np.zeros((T, FEATURE_DIM))
    x[:, 0:3] = np.array([0.40, 0.0, 0.45]) + 0.08 * np.concatenate([np.cos(s), np.sin(s), 0 * s], axis=1)
    x[:, 3:9] = kernels.matrix_to_rot6d(np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]]))
    x[:, 9:12] = np.array([0.55, 0.0, 0.06])
    x[:, 12:18] = kernels.matrix_to_rot6d(np.eye(3))
    hand = kernels.HandKinematics.from_description()
    tips = hand.fk(hand.q_min + (0.3 + 0.2 * np.sin(3 * s)) * (hand.q_max - hand.q_min))
    kp = np.zeros((T, 25, 3))
    kp[:, 4:20:5] = tips  # the fingertip keypoint of each finger
    x[:, 18:] = kp.reshape(T, 75)
    return x


def push_reference(index, T: int, shift=(0.0, 0.0)) -> np.ndarray:
    """test_sim_env's handmade reference (the hand descends and closes onto the object) with the object at its
    rest pose on the table (lying, not in the table), so that the contact starts gently."""
    from dsr import kernels

    x = handmade_reference(T, shift)
    # palm down, fingers along +x: the wrist descends from 25 cm to 5 cm behind the bottle, so the fingers land on
    # it (the hand must touch the object itself: robot self-contacts are excluded pairs)
    x[:, 0:3] = np.array([0.42 + shift[0], shift[1], 0.0]) + np.linspace([0.0, 0.0, 0.25], [0.0, 0.0, 0.05], T)
    x[:, 9:12] = np.asarray(index.object_rest_pos) + np.array([0.55 + shift[0], shift[1], 0.0])
    # lying along the push (RotY(90): axis along world x), not at the bottle's rest pose across the reach
    # (RotX(90)): pushed across its axis the bottle rolls, and the backends' small contact differences grow
    # into different rolls (a 0.25 reward gap by step 34); pushed along it, it slides
    along_push = np.array([np.cos(np.pi / 4), 0.0, np.sin(np.pi / 4), 0.0])
    x[:, 12:18] = kernels.matrix_to_rot6d(kernels.quat_to_matrix(along_push[None]))
    return x


@pytest.fixture(scope="module")
def scenario(scene):
    """Initial states (3, nq), (3, nv) and controls (STEPS, 3, SUBSTEPS, nu) of three worlds: 0 free motion,
    1 the hand descends onto the lying bottle and pushes it (contacts from step ~23), 2 the bottle dropped from
    6 cm, tilted and spinning, onto the table while the hand holds still above. The controls are the ones the
    CPU DexEnv sends with zero residual actions."""
    model, index = scene
    n = 3
    cfg = load_sim_config(task="bottle", num_envs=n, seed=0, randomization={"enabled": False},
                          physics={"nthread": 0}, max_episode_steps=10_000)
    env = DexEnv(cfg, [free_reference(), push_reference(index, 60), push_reference(index, 60)], model=model, index=index)
    qpos0, qvel0 = env.backend.qpos().copy(), np.zeros((n, model.nv))
    obj_q, obj_v = index.object_qpos_adr, index.object_qvel_adr
    qpos0[2, obj_q[:3]] = index.object_rest_pos + np.array([0.55, 0.0, 0.06])  # lying, 6 cm above its rest
    tilt = np.asarray(index.object_rest_quat) + np.array([0.0, 0.06, 0.0, 0.03])
    qpos0[2, obj_q[3:]] = tilt / np.linalg.norm(tilt)
    qvel0[2, obj_v[3:]] = [0.5, 0.0, 2.0]
    ctrls = np.empty((STEPS, n, SUBSTEPS, model.nu))
    for k in range(STEPS):
        env.step(np.zeros((n, env.num_actions)))
        ctrls[k] = env.ctrl
    ctrls[:, 2] = ctrls[:1, 2, :1]  # world 2 keeps its first targets
    env.close()
    return qpos0, qvel0, ctrls


def test_trajectories_match_rollout_backend_free_push_and_drop(scene, scenario):
    model, index = scene
    qpos0, qvel0, ctrls = scenario
    n = qpos0.shape[0]
    cpu, gpu = RolloutBackend(model, n, nthread=0), WarpBackend(model, n, device="cpu")
    for b in (cpu, gpu):
        b.reset(np.arange(n), qpos0, qvel0)
    force_cols = (model.sensor_adr[:, None] + np.arange(1, 4)).ravel()  # every contact sensor's force
    count_cols = model.sensor_adr
    worst = np.zeros((3, n))
    max_force = np.zeros(n)
    count_mismatch = 0
    for k in range(STEPS):
        for b in (cpu, gpu):
            b.set_controls(ctrls[k])
            b.step(SUBSTEPS)
        worst[0] = np.maximum(worst[0], np.abs(cpu.qpos() - gpu.qpos()).max(axis=1))
        worst[1] = np.maximum(worst[1], np.abs(cpu.qvel() - gpu.qvel()).max(axis=1))
        s_cpu, s_gpu = cpu.sensordata(), gpu.sensordata()
        worst[2] = np.maximum(worst[2], np.abs(s_cpu[:, force_cols] - s_gpu[:, force_cols]).max(axis=1))
        max_force = np.maximum(max_force, np.abs(s_cpu[:, force_cols]).max(axis=1))
        # float32 against float64 contact detection: a contact at ~zero distance can be in one and not the other
        count_diff = np.abs(s_cpu[:, count_cols] - s_gpu[:, count_cols])
        assert count_diff.max() <= 1, f"contact counts, step {k}: {count_diff.max()}"
        count_mismatch += int((count_diff > 0).sum())
        assert not gpu.diverged().any()
    cpu.close()
    print(f"worst |dqpos| {worst[0]}, |dqvel| {worst[1]}, |dF| {worst[2]} N (max |F| {max_force} N)")
    assert max_force[1] > 1.0, "the push world must be in contact"
    assert count_mismatch <= 0.02 * STEPS * n * len(count_cols), count_mismatch
    # the dropped bottle must actually have fallen onto the table
    z = index.object_qpos_adr[2]
    assert qpos0[2, z] - cpu.qpos()[2, z] > 0.05
    assert abs(cpu.qpos()[2, z] - index.object_rest_pos[2]) < 5e-3  # lying on the table (it may still roll)
    assert np.all(worst[0] <= QPOS_TOL), worst[0]
    assert np.all(worst[1] <= QVEL_TOL), worst[1]
    # forces: absolute in free motion, relative to the largest contact force in contact (a contact present in
    # one precision and not the other moves ~1 % of the load to a neighbour)
    assert np.all(worst[2] <= np.maximum(FORCE_TOL, FORCE_REL_TOL * max_force)), (worst[2], max_force)


def test_dexenv_on_both_backends_gives_the_same_observations_rewards_and_dones(scene):
    model, index = scene
    n = 2
    refs = [push_reference(index, 40), push_reference(index, 30, (0.01, 0.0))]
    envs = []
    for backend in ("cpu", "warp"):
        # object_com_offset and object_mass pinned: the backends disagree on them (docs/warp_backend.md, "Known
        # differences"): the CPU backend ignores a changed body_ipos of the object (MuJoCo skips body_ipos for a
        # body compiled with body_sameframe = 1), and a changed object mass settles to different penetrations
        # restitution on every contact: the robot's sampled solrefs go through the same sync as the default
        # object_desk's e = 0 ones, and with the hand's contacts at e = 0 the float32 and float64 pushes drift
        # apart past these tolerances (a finger 0.014 rad at step 21)
        cfg = load_sim_config(task="bottle", num_envs=n, seed=3,
                              randomization={"enabled": True, "object_com_offset": [0.0, 0.0],
                                             "object_mass": [0.2, 0.2], "restitution_contacts": "all"}, physics={"nthread": 0})
        be = WarpBackend(model, n, device="cpu") if backend == "warp" else None
        envs.append(DexEnv(cfg, refs, model=model, index=index, backend=be))
    cpu_env, warp_env = envs
    assert [warp_env.backend.unsynced_changes(i) for i in range(n)] == [[], []], \
        "the randomizer wrote a model field the Warp backend does not sync"
    rng = np.random.default_rng(0)
    dones = 0
    for k in range(36):  # the 30-frame reference ends (time out, auto reset) at step 29
        a = rng.uniform(-0.5, 0.5, (n, cpu_env.num_actions))
        out_c, out_w = cpu_env.step(a), warp_env.step(a)
        (obs_c, r_c, d_c, info_c), (obs_w, r_w, d_w, info_w) = out_c, out_w
        np.testing.assert_array_equal(d_c, d_w, err_msg=f"dones at step {k}")
        np.testing.assert_array_equal(info_c["success"], info_w["success"])
        np.testing.assert_allclose(r_w, r_c, atol=2e-3, rtol=5e-3, err_msg=f"rewards at step {k}")
        for name in obs_c:
            # priv holds the object's and joints' velocities, which drift apart in float32 and float64 while the
            # hand pushes the object (the proprioception stays within 2e-3)
            tol = {"b": 0.0, "f": 5e-3, "priv": 3e-2}.get(name, 2e-3)
            np.testing.assert_allclose(obs_w[name], obs_c[name], atol=tol, rtol=2e-3, err_msg=f"obs {name} at step {k}")
        dones += int(d_c.sum())
    assert dones >= 1, "the test must cover an automatic reset"
    # a reset of a subset leaves the others alone, on both
    before = warp_env.backend.qpos()[0].copy()
    for env in envs:
        env.reset(env_ids=[1])
    np.testing.assert_array_equal(warp_env.backend.qpos()[0], before)
    np.testing.assert_allclose(warp_env.backend.qpos(), cpu_env.backend.qpos(), atol=QPOS_TOL)  # float32, after contact
    for env in envs:
        env.close()


def test_state_views_controls_and_per_instance_parameters(scene):
    import torch

    model, index = scene
    be = WarpBackend(model, 3, device="cpu")
    q = be.qpos_torch()
    assert q.dtype == torch.float32 and tuple(q.shape) == (3, model.nq)
    np.testing.assert_allclose(be.qpos(), np.repeat(np.asarray(model.qpos0)[None], 3, axis=0), atol=1e-7)
    with pytest.raises(ValueError, match="ctrl"):
        be.set_controls(np.zeros((2, 6, model.nu)))
    with pytest.raises(ValueError, match="substeps"):
        be.step(6)
    with pytest.raises(ValueError, match="env_id"):
        be.instance_model(3)
    # reset of one world writes only its row, through the shared torch memory
    new = np.asarray(model.qpos0) + 0.01
    be.reset([1], new[None], np.zeros((1, model.nv)))
    np.testing.assert_allclose(q[1].numpy(), new, atol=1e-6)
    np.testing.assert_allclose(q[0].numpy(), model.qpos0, atol=1e-7)
    # a synced field reaches the device for that world only; an unsynced one is reported
    m1 = be.instance_model(1)
    m1.opt.gravity[2] = -5.0
    m1.body_mass[index.object_body_id] *= 2.0
    m1.geom_rgba[0] = [1.0, 0.0, 0.0, 1.0]
    assert "geom_rgba" in be.unsynced_changes(1) and "body_mass" not in be.unsynced_changes(1)
    assert set(SYNCED_FIELDS) >= {"body_mass", "geom_friction", "geom_solref", "jnt_range", "dof_damping"}
    be.set_controls(np.zeros((3, 6, model.nu)))
    be.step(6)
    g = be.m.opt.gravity.numpy()
    assert g.shape == (3, 3) and g[1, 2] == -5.0 and g[0, 2] == pytest.approx(model.opt.gravity[2])
    mass = be.m.body_mass.numpy()
    assert mass[1, index.object_body_id] == pytest.approx(2.0 * mass[0, index.object_body_id], rel=1e-6)


def test_mean_reading_is_the_mean_of_the_substeps_last_readings(scene, scenario):
    """sensor_reading "mean": the sensors averaged on the device over a step's substeps equal the mean of the
    last-substep readings of the same worlds stepped one substep at a time; the state is the same."""
    model, _ = scene
    qpos0, qvel0, ctrls = scenario
    n = qpos0.shape[0]
    mean, last = WarpBackend(model, n, device="cpu", sensor_reading="mean"), WarpBackend(model, n, device="cpu")
    for b in (mean, last):
        b.reset(np.arange(n), qpos0, qvel0)
    touched = 0.0
    for k in range(30):
        mean.set_controls(ctrls[k])
        mean.step(SUBSTEPS)
        readings = []
        for j in range(SUBSTEPS):
            last.set_controls(ctrls[k][:, j:j + 1])
            last.step(1)
            readings.append(last.sensordata().copy())
        np.testing.assert_allclose(mean.qpos(), last.qpos(), atol=1e-6)
        np.testing.assert_allclose(mean.sensordata(), np.mean(readings, axis=0), rtol=1e-5, atol=1e-5)
        np.testing.assert_allclose(mean.sensordata_torch().cpu().numpy(), mean.sensordata(), atol=0.0)
        touched = max(touched, float(np.abs(mean.sensordata()).max()))
    assert touched > 0.0  # the push world's hand is in contact
    with pytest.raises(ValueError, match="sensor_reading"):
        WarpBackend(model, 1, device="cpu", sensor_reading="median")
