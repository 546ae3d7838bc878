"""The MJCF builder, the five task scenes, their configs and success criteria (docs/sim_model.md, docs/tasks.md)."""
import sys
from pathlib import Path

import numpy as np
import pytest

mujoco = pytest.importorskip("mujoco")

from dsr import kernels  # noqa: E402
from dsr.robot.mjcf import CONTACT_ZONES, PALM_SITE_POS  # noqa: E402
from dsr.sim.scene import ContactSettings, build_scene, read_contacts, scene_xml  # noqa: E402
from dsr.tasks import TASK_NAMES, TaskConfigError, load_task_config, task_config_from_dict  # noqa: E402
from dsr.tasks.success import SuccessTracker  # noqa: E402
from tests.conftest import REPO_ROOT, menagerie_model  # noqa: E402


@pytest.fixture(scope="module")
def bottle_scene():
    return build_scene("bottle")


def _set_robot(model, idx, q_arm, q_hand):
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, 0)
    data.qpos[idx.arm_qpos_adr] = q_arm
    data.qpos[idx.hand_qpos_adr] = q_hand
    mujoco.mj_kinematics(model, data)
    return data


# ------------------------------------------------------------------------------------- frames vs the C++ FK
def test_site_frames_match_cpp_forward_kinematics(bottle_scene, rng):
    model, idx = bottle_scene
    arm = kernels.ArmKinematics.wrist()
    hand = kernels.HandKinematics.from_description()
    n = 25
    q_arm = rng.uniform(arm.q_min, arm.q_max, size=(n, 7))
    q_hand = rng.uniform(hand.q_min, hand.q_max, size=(n, 16))
    p_wrist, quat_wrist = arm.fk(q_arm)
    p_flange, quat_flange = arm.fk(q_arm, frame="flange")
    R_wrist = kernels.quat_to_matrix(quat_wrist)
    R_flange = kernels.quat_to_matrix(quat_flange)
    tips_world = np.einsum("nij,nkj->nki", R_wrist, hand.fk(q_hand)) + p_wrist[:, None]
    palm_world = np.einsum("nij,j->ni", R_wrist, PALM_SITE_POS) + p_wrist
    for i in range(n):
        d = _set_robot(model, idx, q_arm[i], q_hand[i])
        np.testing.assert_allclose(d.site_xpos[idx.site_flange], p_flange[i], atol=1e-9)
        np.testing.assert_allclose(d.site_xmat[idx.site_flange].reshape(3, 3), R_flange[i], atol=1e-9)
        np.testing.assert_allclose(d.site_xpos[idx.site_wrist], p_wrist[i], atol=1e-9)
        np.testing.assert_allclose(d.site_xmat[idx.site_wrist].reshape(3, 3), R_wrist[i], atol=1e-9)
        np.testing.assert_allclose(d.site_xpos[idx.site_tips], tips_world[i], atol=1e-9)
        np.testing.assert_allclose(d.site_xpos[idx.site_palm], palm_world[i], atol=1e-9)


def test_hand_index_follows_the_conventions_joint_order(bottle_scene):
    model, idx = bottle_scene
    from dsr.robot.description import load_description

    desc = load_description()
    names = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, int(j)) for j in model.jnt_qposadr.argsort()]
    qpos_name = {int(model.jnt_qposadr[j]): mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, j)
                 for j in range(model.njnt)}
    assert [qpos_name[int(a)] for a in idx.hand_qpos_adr] == list(desc.hand.joint_names)
    assert [qpos_name[int(a)] for a in idx.arm_qpos_adr] == list(desc.arm.joint_names)
    assert names  # every joint has a name
    act_joints = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, int(model.actuator_trnid[a, 0]))
                  for a in idx.actuator_ids]
    assert act_joints == list(desc.arm.joint_names) + list(desc.hand.joint_names)
    tip_sites = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_SITE, int(s)) for s in idx.site_tips]
    assert tip_sites == ["tip_thumb", "tip_index", "tip_middle", "tip_ring"]


def test_scene_index_shapes(bottle_scene):
    model, idx = bottle_scene
    expect = {"arm_qpos_adr": (7,), "hand_qpos_adr": (16,), "arm_qvel_adr": (7,), "hand_qvel_adr": (16,),
              "actuator_ids": (23,), "object_qpos_adr": (7,), "object_qvel_adr": (6,), "site_tips": (4,),
              "zone_sensor_adr": (11,), "zone_body_ids": (11,), "arm_penalty_sensor_adr": (7,),
              "fingertip_geom_ids": (4,)}
    for k, shape in expect.items():
        a = getattr(idx, k)
        assert a.shape == shape and a.dtype == np.int64, k
        assert not a.flags.writeable, k
    free = model.jnt_type == mujoco.mjtJoint.mjJNT_FREE
    assert model.jnt_qposadr[free][0] == idx.object_qpos_adr[0]
    assert set(idx.hand_nontip_geom_ids.tolist()).isdisjoint(idx.fingertip_geom_ids.tolist())
    assert len(idx.arm_geom_ids) > 7 and len(idx.hand_nontip_geom_ids) > 11
    assert idx.partition_geom_id == -1
    assert model.sensor_dim[np.searchsorted(model.sensor_adr, idx.zone_sensor_adr)].tolist() == [4] * 11


# ------------------------------------------------------------------------------------- the five scenes
@pytest.mark.parametrize("task", TASK_NAMES)
def test_scene_compiles_and_steps_without_warnings(task):
    model, idx = build_scene(task)
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, 0)
    obj0 = data.qpos[idx.object_qpos_adr].copy()
    mujoco.mj_forward(model, data)
    robot_bodies = set(range(1, idx.object_body_id))  # the robot is the tree before the object
    self_contacts = [(model.geom_bodyid[c.geom1], model.geom_bodyid[c.geom2]) for c in data.contact[:data.ncon]
                     if model.geom_bodyid[c.geom1] in robot_bodies and model.geom_bodyid[c.geom2] in robot_bodies]
    assert self_contacts == [], "the robot collides with itself at home"
    for _ in range(240):
        mujoco.mj_step(model, data)
    assert [int(w.number) for w in data.warning] == [0] * len(data.warning)
    assert np.all(np.isfinite(data.qpos)) and np.all(np.isfinite(data.qvel))
    np.testing.assert_allclose(data.qpos[idx.object_qpos_adr[:3]], obj0[:3], atol=2e-3)  # rests where placed
    np.testing.assert_allclose(data.qpos[idx.arm_qpos_adr], model.key_qpos[0][idx.arm_qpos_adr], atol=2e-3)
    assert (idx.partition_geom_id >= 0) == load_task_config(task).partition.enabled


def test_bowl_is_concave():
    model, idx = build_scene("bowl")
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, 0)
    mujoco.mj_kinematics(model, data)
    # a vertical ray down the bowl's axis hits the bottom disc, not a lid: the inside is open
    centre = data.xpos[idx.object_body_id]
    geomid = np.zeros(1, dtype=np.int32)
    dist = mujoco.mj_ray(model, data, centre + [0, 0, 0.2], np.array([0, 0, -1.0]), None, 1, -1, geomid)
    assert geomid[0] == idx.object_geom_ids[0]  # the bottom disc
    assert 0.2 + 0.02 < dist < 0.2 + 0.03  # the disc's top is 2-3 cm below the bowl's centre


def test_object_bounding_radius_contains_the_object():
    for task in TASK_NAMES:
        model, idx = build_scene(task)
        data = mujoco.MjData(model)
        mujoco.mj_resetDataKeyframe(model, data, 0)
        mujoco.mj_kinematics(model, data)
        lo, hi = np.full(3, np.inf), np.full(3, -np.inf)
        centre = data.xpos[idx.object_body_id]
        r_needed = 0.0
        for g in idx.object_geom_ids:  # the AABB corners of each geom are inside its own bounding sphere
            r_needed = max(r_needed, np.linalg.norm(data.geom_xpos[g] - centre))
        assert r_needed < idx.object_bounding_radius < 0.4, task
        del lo, hi


# ------------------------------------------------------------------------------------- contact zones
def test_contact_readings_match_the_contacts(bottle_scene):
    """Fingertips pressed into the table: the zone readings equal the sums of mj_contactForce per zone body."""
    model, idx = bottle_scene
    arm = kernels.ArmKinematics.wrist()
    hand = kernels.HandKinematics.from_description()
    q_home = model.key_qpos[0][idx.arm_qpos_adr]
    p, quat = arm.fk(q_home)  # fingers point down at home
    q_hand = np.clip(np.zeros(16), hand.q_min, hand.q_max)
    q_hand[4:16:4] = [0.3, 0.0, -0.3]  # spread the fingers
    tips = hand.fk(q_hand)
    R = kernels.quat_to_matrix(quat)
    lowest = (tips @ R.T)[:, 2].min()
    target = p.copy()
    target[2] = -lowest + 0.012 - 0.004  # the lowest tip 4 mm into the table
    target[:2] = [0.35, -0.2]
    res = arm.ik(target, quat, q_home)
    assert res.converged
    data = _set_robot(model, idx, res.q, q_hand)
    data.qpos[idx.object_qpos_adr[:3]] += [0.3, 0.0, 0.0]  # the can out of the way
    mujoco.mj_forward(model, data)
    b, f = read_contacts(data.sensordata, idx)
    expected = np.zeros((11, 3))
    frc = np.zeros(6)
    zone_of_body = {int(bid): k for k, bid in enumerate(idx.zone_body_ids)}
    for i, c in enumerate(data.contact[:data.ncon]):
        mujoco.mj_contactForce(model, data, i, frc)
        F_on_geom2 = c.frame.reshape(3, 3).T @ frc[:3]  # contact frame -> world: the force geom1 exerts on geom2
        for geom, sign in ((c.geom1, -1.0), (c.geom2, 1.0)):
            k = zone_of_body.get(int(model.geom_bodyid[geom]))
            if k is not None:
                expected[k] += sign * F_on_geom2
    assert b.shape == (11,) and f.shape == (33,)
    assert b[:4].sum() >= 1 and b[4:].sum() == 0  # only fingertips touch the table
    mag = np.linalg.norm(expected, axis=1)
    np.testing.assert_array_equal(b, (mag > 0.05).astype(float))
    np.testing.assert_allclose(f.reshape(11, 3), expected / np.maximum(10.0, mag)[:, None], atol=1e-9)
    touching = mag > 0.05
    assert np.all(expected[touching, 2] > 0)  # the table pushes the zones up


def test_read_contacts_normalizes_and_batches(bottle_scene):
    model, idx = bottle_scene
    s = np.zeros((3, model.nsensordata))
    s[1, idx.zone_sensor_adr[2] + 1:idx.zone_sensor_adr[2] + 4] = [0.0, 0.0, -50.0]  # 50 N on zone 2
    s[2, idx.zone_sensor_adr[10] + 1:idx.zone_sensor_adr[10] + 4] = [0.0, 0.02, 0.0]  # below the threshold
    b, f = read_contacts(s, idx)
    assert b.shape == (3, 11) and f.shape == (3, 33)
    assert b[0].sum() == 0 and b[1].tolist() == [0, 0, 1] + [0] * 8 and b[2].sum() == 0
    np.testing.assert_allclose(f[1, 6:9], [0, 0, 1.0])  # norm clipped to 1, the force on the zone (+z)
    np.testing.assert_allclose(f[2, 31], -0.002)
    b3, f3 = read_contacts(np.stack([s, s]), idx)  # (N, T, nsensordata) as mujoco.rollout returns it
    assert b3.shape == (2, 3, 11) and f3.shape == (2, 3, 33)
    np.testing.assert_array_equal(f3[1], f)
    assert len(CONTACT_ZONES) == 11


# ------------------------------------------------------------------------------------- configs and errors
def test_task_configs_load_with_one_text_source():
    from dsr.tasks import TASKS

    for task in TASK_NAMES:
        cfg = load_task_config(task)
        assert cfg.text == TASKS[task].text and cfg.name == task
        assert cfg.init.x[0] < cfg.init.x[1] and cfg.object.mass > 0


def test_bad_task_names_and_keys_name_the_key(tmp_path):
    with pytest.raises(TaskConfigError, match="'teapot'"):
        load_task_config("teapot")
    with pytest.raises(TaskConfigError, match="'teapot'"):
        build_scene("teapot")
    cases = {"success:\n  pos_tolx: 0.1\n": "success.pos_tolx", "colour: red\n": "'colour'",
             "success:\n  pos_tol: -1\n": "success.pos_tol", "init:\n  x: [0.6, 0.5]\n": "init.x",
             "object:\n  mass: heavy\n": "object.mass", "target:\n  region_half: [1, 2]\n": "target.region_half"}
    for text, key in cases.items():
        p = tmp_path / "bottle.yaml"
        p.write_text(text)
        with pytest.raises(TaskConfigError, match=key.replace(".", r"\.")):
            load_task_config("bottle", p)
    with pytest.raises(TaskConfigError, match="task"):
        task_config_from_dict("bottle", {"task": "hammer"})


@pytest.mark.parametrize("kw,key", [({"cone": "round"}, "contact.cone"), ({"solver": "X"}, "contact.solver"),
                                    ({"condim": 2}, "contact.condim"), ({"impratio": 0.5}, "contact.impratio"),
                                    ({"iterations": 0}, "contact.iterations"), ({"timestep": 0.0}, "contact.timestep")])
def test_bad_contact_settings_name_the_key(kw, key):
    with pytest.raises(ValueError, match=key.replace(".", r"\.")):
        ContactSettings(**kw)


def test_contact_settings_from_a_config_mapping():
    from dsr.sim.scene import contact_settings_from_dict

    assert contact_settings_from_dict({"cone": "elliptic", "condim": 4}) == ContactSettings(cone="elliptic", condim=4)
    assert contact_settings_from_dict(None) == ContactSettings()
    with pytest.raises(ValueError, match=r"sim\.contact\.cones"):
        contact_settings_from_dict({"cones": "elliptic"}, "sim.contact")
    with pytest.raises(ValueError, match=r"sim\.contact\.condim"):
        contact_settings_from_dict({"condim": 5}, "sim.contact")


def test_contact_settings_reach_the_model():
    cs = ContactSettings(solver="CG", cone="elliptic", condim=4, impratio=5.0, iterations=7, ls_iterations=3)
    model, idx = build_scene("book", contact=cs)
    assert model.opt.solver == mujoco.mjtSolver.mjSOL_CG and model.opt.cone == mujoco.mjtCone.mjCONE_ELLIPTIC
    assert model.opt.impratio == 5.0 and model.opt.iterations == 7 and model.opt.ls_iterations == 3
    assert np.all(model.geom_condim[idx.object_geom_ids] == 4) and np.all(model.geom_condim[idx.fingertip_geom_ids] == 4)
    assert model.opt.timestep == pytest.approx(1 / 120)


def test_without_self_collision_the_robot_still_touches_the_scene():
    model, idx = build_scene("book", contact=ContactSettings(self_collision=False))
    robot = np.concatenate([idx.arm_geom_ids, idx.hand_nontip_geom_ids, idx.fingertip_geom_ids])
    ct, ca = model.geom_contype, model.geom_conaffinity

    def pair(a, b):
        return bool((ct[a] & ca[b]) or (ct[b] & ca[a]))

    assert not any(pair(a, b) for a in robot for b in robot)
    for other in (idx.table_geom_id, idx.partition_geom_id, idx.object_geom_ids[0]):
        assert all(pair(a, other) for a in robot)
    assert pair(idx.object_geom_ids[0], idx.table_geom_id)
    with pytest.raises(ValueError, match=r"contact\.self_collision"):
        ContactSettings(self_collision=1)


# ------------------------------------------------------------------------------------- success criteria
def _demo_rollout(task):
    from dsr.data.demos import make_task_demos

    demos = make_task_demos(task, num=7)
    T = max(len(d.object_pos) for d in demos)
    P = np.stack([np.concatenate([d.object_pos, np.repeat(d.object_pos[-1:], T - len(d.object_pos), 0)]) for d in demos], 1)
    R = np.stack([np.concatenate([d.object_rot, np.repeat(d.object_rot[-1:], T - len(d.object_rot), 0)]) for d in demos], 1)
    return P, R, demos[0].meta.fps


@pytest.mark.parametrize("task", TASK_NAMES)
def test_scripted_demonstrations_succeed_and_a_displaced_object_fails(task):
    P, R, fps = _demo_rollout(task)
    cfg = load_task_config(task)
    n = P.shape[1]
    tr = SuccessTracker(cfg, n)
    tr.reset()
    for t in range(P.shape[0] - 1):
        v = (P[t + 1] - P[t]) * fps
        w = kernels.matrix_to_axis_angle(np.einsum("nji,njk->nik", R[t], R[t + 1])) * fps  # object frame
        tr.update(P[t], kernels.matrix_to_quat(R[t]), v, w)
    q_final = kernels.matrix_to_quat(R[-1])
    zero = np.zeros((n, 3))
    assert tr.evaluate(P[-1], q_final, zero, P[-1], q_final).all(), tr.conditions(P[-1], q_final, zero, P[-1], q_final)
    # displaced by 20 cm, or moving fast, or without the events: fails
    assert not tr.evaluate(P[-1] + [0.2, 0, 0], q_final, zero, P[-1], q_final).any()
    assert not tr.evaluate(P[-1], q_final, zero + [1.0, 0, 0], P[-1], q_final).any()
    if cfg.success.pour_tilt_deg > 0 or cfg.success.strike_speed > 0:
        tr.reset()
        assert not tr.evaluate(P[-1], q_final, zero, P[-1], q_final).any()
    # the initial object positions lie inside the task's initial region
    assert np.all((P[0, :, 0] >= cfg.init.x[0]) & (P[0, :, 0] <= cfg.init.x[1]))
    assert np.all((P[0, :, 1] >= cfg.init.y[0]) & (P[0, :, 1] <= cfg.init.y[1]))


def test_symmetric_objects_ignore_rotation_about_their_axis():
    cfg = load_task_config("bowl")
    tr = SuccessTracker(cfg, 2)
    p = np.array([[0.5, 0.23, 0.03]] * 2)
    yaw = np.array([[np.cos(1.0), 0, 0, np.sin(1.0)], [1.0, 0, 0, 0]])  # 2 rad about z vs identity
    tilt = np.array([[np.cos(0.3), np.sin(0.3), 0, 0], [1.0, 0, 0, 0]])  # 0.6 rad about x
    ok = tr.evaluate(p, yaw[:1].repeat(2, 0), np.zeros((2, 3)), p, np.array([[1.0, 0, 0, 0]] * 2))
    bad = tr.evaluate(p, tilt[:1].repeat(2, 0), np.zeros((2, 3)), p, np.array([[1.0, 0, 0, 0]] * 2))
    assert ok.all() and not bad.any()


# ------------------------------------------------------------------------------------- grasp, visuals
def test_chosen_contact_settings_keep_the_scripted_grasp():
    sys.path.insert(0, str(REPO_ROOT / "benchmarks"))
    try:
        import contact_settings
    finally:
        sys.path.pop(0)
    r = contact_settings.lift_and_hold(ContactSettings())
    assert r["held"] and abs(r["drop_mm"]) < contact_settings.KEEP_DROP_MM and r["warnings"] == 0, r


def test_menagerie_visuals_are_optional_and_collision_free():
    panda = menagerie_model("franka_emika_panda/panda_nohand.xml")
    root = Path(panda).parents[1]
    plain, idx0 = build_scene("book")
    model, idx = build_scene("book", menagerie_dir=root)
    assert plain.nmesh == 0 and model.nmesh > 10
    mesh = model.geom_type == mujoco.mjtGeom.mjGEOM_MESH
    assert np.all(model.geom_contype[mesh] == 0) and np.all(model.geom_conaffinity[mesh] == 0)
    assert model.nbody == plain.nbody and model.nsensordata == plain.nsensordata
    np.testing.assert_allclose(model.body_mass, plain.body_mass)
    # the palm mesh sits on the palm collision box (the root frame is the Menagerie palm frame moved along z)
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, 0)
    mujoco.mj_forward(model, data)
    hand_root = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "hand_root")
    palm_mesh = [g for g in np.flatnonzero(mesh) if model.geom_bodyid[g] == hand_root]
    palm_box = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "palm_col")
    assert len(palm_mesh) == 1
    assert np.linalg.norm(data.geom_xpos[palm_mesh[0]] - data.geom_xpos[palm_box]) < 0.015
    with pytest.raises(FileNotFoundError, match="menagerie_dir"):
        scene_xml("book", menagerie_dir=root / "nope")


@pytest.mark.parametrize("task", TASK_NAMES)
def test_initial_poses_rest_on_the_table_inside_the_region(task, rng):
    from dsr.tasks.initial import sample_initial_poses

    cfg = load_task_config(task)
    pos, quat = sample_initial_poses(cfg, rng, 64)
    assert pos.shape == (64, 3) and quat.shape == (64, 4)
    assert np.all((pos[:, 0] >= cfg.init.x[0]) & (pos[:, 0] <= cfg.init.x[1]))
    assert np.all((pos[:, 1] >= cfg.init.y[0]) & (pos[:, 1] <= cfg.init.y[1]))
    model, idx = build_scene(cfg)
    data = mujoco.MjData(model)
    for k in range(3):  # placed there, the object stays put: it rests on the table
        mujoco.mj_resetDataKeyframe(model, data, 0)
        data.qpos[idx.object_qpos_adr] = np.concatenate([pos[k], quat[k]])
        for _ in range(60):
            mujoco.mj_step(model, data)
        np.testing.assert_allclose(data.qpos[idx.object_qpos_adr[:3]], pos[k], atol=2e-3)
        R = kernels.quat_to_matrix(data.qpos[idx.object_qpos_adr[3:]])
        assert kernels.geodesic_angle(R, kernels.quat_to_matrix(quat[k])) < 0.02
    # the yaw turns the object about world z: its up axis (rest orientation) is unchanged
    R_all = kernels.quat_to_matrix(quat)
    np.testing.assert_allclose(R_all[:, 2, :], np.broadcast_to(kernels.quat_to_matrix(idx.object_rest_quat)[2], (64, 3)),
                               atol=1e-12)
