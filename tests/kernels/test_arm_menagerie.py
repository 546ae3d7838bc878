"""Cross-check of our DH forward kinematics against MuJoCo Menagerie's Franka Panda (panda_nohand.xml).

The Menagerie model is only read here, never copied into the project. Its site ``attachment_site`` sits at the
flange origin, but its body ``attachment`` is the flange frame turned by the quaternion (wxyz)
(0.3826834, 0, 0, 0.9238795), i.e. 135 degrees about the flange z axis, the mounting angle of Franka's hand:
R_site_to_world = R_flange_to_world @ R_z(135 deg). We compare with that known offset applied.

Model location: the env var DSR_MENAGERIE_DIR (the folder holding ``franka_emika_panda/``), default
``<repository root>/../shared/robots/menagerie`` (tests/conftest.py: menagerie_model).
"""
import numpy as np
import pytest

from dsr.kernels import ArmKinematics
from dsr.reference.rotation import geodesic_angle, quat_to_matrix
from tests.conftest import menagerie_model

ATTACHMENT_QUAT_IN_FLANGE = np.array([0.3826834, 0.0, 0.0, 0.9238795])  # wxyz, from panda_nohand.xml


@pytest.fixture(scope="module")
def menagerie_panda():
    mujoco = pytest.importorskip("mujoco", reason="the `mujoco` Python package is needed for the Menagerie check")
    path = menagerie_model("franka_emika_panda/panda_nohand.xml")
    model = mujoco.MjModel.from_xml_path(str(path))
    return mujoco, model, mujoco.MjData(model)


def test_flange_matches_menagerie_attachment_site(menagerie_panda):
    mujoco, model, data = menagerie_panda
    arm = ArmKinematics.from_description()
    joint_ids = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, f"joint{i}") for i in range(1, 8)]
    qpos_adr = np.array([model.jnt_qposadr[j] for j in joint_ids])
    # Our limits are Franka's published ones; Menagerie must agree, or the comparison would be on another robot.
    np.testing.assert_allclose(model.jnt_range[joint_ids], np.stack([arm.q_min, arm.q_max], 1), atol=1e-4)
    site = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, "attachment_site")

    rng = np.random.default_rng(7)
    q = rng.uniform(arm.q_min, arm.q_max, size=(1000, 7))
    site_pos = np.empty((len(q), 3))
    site_R = np.empty((len(q), 3, 3))
    for i, qi in enumerate(q):
        data.qpos[qpos_adr] = qi
        mujoco.mj_kinematics(model, data)
        site_pos[i] = data.site_xpos[site]
        site_R[i] = data.site_xmat[site].reshape(3, 3)

    pos, quat = arm.fk(q, frame="flange")
    R_site_pred = quat_to_matrix(quat) @ quat_to_matrix(ATTACHMENT_QUAT_IN_FLANGE)
    pos_err = np.linalg.norm(pos - site_pos, axis=1)
    rot_err = geodesic_angle(R_site_pred, site_R)
    print(f"\nMenagerie: max position error {pos_err.max():.2e} m, max rotation error {rot_err.max():.2e} rad")
    assert pos_err.max() < 1e-3
    assert rot_err.max() < 1e-3  # 1 mrad, i.e. 1 mm at 1 m
    # Without the known offset the frames differ by 135 degrees: the offset is needed, not an artifact.
    assert np.all(geodesic_angle(quat_to_matrix(quat), site_R) > 2.0)
