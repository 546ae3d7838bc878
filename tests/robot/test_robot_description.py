"""Robot description loading: the shipped file parses (arm and hand), and malformed files raise
DescriptionError naming the file and the field."""
import copy
import json

import numpy as np
import pytest

from dsr.robot.description import DEFAULT_DESCRIPTION_PATH, DescriptionError, load_description


@pytest.fixture
def raw():
    return json.loads(DEFAULT_DESCRIPTION_PATH.read_text())


def write(tmp_path, raw, name="robot.json"):
    path = tmp_path / name
    path.write_text(json.dumps(raw))
    return path


def test_default_description_parses():
    desc = load_description()
    assert desc.arm.a.shape == (7,)
    hand = desc.hand
    assert hand.finger_names == ("th", "ff", "mf", "rf")
    assert len(hand.joint_names) == 16 and hand.joint_names[0] == "thj0" and hand.joint_names[4] == "ffj0"
    assert hand.joint_pos.shape == (16, 3) and hand.joint_axis.shape == (16, 3) and hand.tip.shape == (4, 3)
    assert np.all(hand.q_min < hand.q_max)
    np.testing.assert_allclose(np.linalg.norm(hand.joint_axis, axis=1), 1.0, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(hand.base_quat_wxyz, axis=1), 1.0, atol=1e-12)


def test_wrist_frame_conventions():
    """Middle finger's base on +z from the wrist origin, index/thumb bases on +y (docs/conventions.md)."""
    hand = load_description().hand
    mf = hand.base_pos[2]
    assert mf[2] > 0 and np.hypot(mf[0], mf[1]) < 1e-12
    assert hand.base_pos[1, 1] > 0 and hand.base_pos[0, 1] > 0 and hand.base_pos[3, 1] < 0


def test_mount_rotates_about_flange_z_only():
    from dsr.reference.rotation import quat_to_matrix

    T = load_description().T_hand_to_flange
    R = quat_to_matrix(T.quat_wxyz[None])[0]
    np.testing.assert_allclose(R[:, 2], [0.0, 0.0, 1.0], atol=1e-15)
    assert T.pos[2] > 0 and np.allclose(T.pos[:2], 0.0)


def test_description_without_hand_keeps_arm(tmp_path, raw):
    del raw["hand"]
    desc = load_description(write(tmp_path, raw))
    assert desc.hand is None and desc.T_hand_to_flange is None
    np.testing.assert_array_equal(desc.arm.d, load_description().arm.d)


def _expect_error(tmp_path, raw, *fragments):
    path = write(tmp_path, raw)
    with pytest.raises(DescriptionError) as info:
        load_description(path)
    msg = str(info.value)
    assert str(path) in msg
    for fragment in fragments:
        assert fragment in msg, msg


def test_missing_key(tmp_path, raw):
    del raw["hand"]["fingers"][1]["joints"][2]["axis"]
    _expect_error(tmp_path, raw, "hand.fingers[1].joints[2]", "'axis'")
    raw2 = copy.deepcopy(json.loads(DEFAULT_DESCRIPTION_PATH.read_text()))
    del raw2["hand"]["mount"]["T_hand_to_flange"]
    _expect_error(tmp_path, raw2, "hand.mount", "'T_hand_to_flange'")
    raw3 = json.loads(DEFAULT_DESCRIPTION_PATH.read_text())
    del raw3["arm"]["flange"]
    _expect_error(tmp_path, raw3, "arm", "'flange'")


def test_wrong_joint_count(tmp_path, raw):
    raw["hand"]["fingers"][3]["joints"].pop()
    _expect_error(tmp_path, raw, "hand.fingers[3].joints", "4 joints")
    raw2 = json.loads(DEFAULT_DESCRIPTION_PATH.read_text())
    raw2["hand"]["fingers"].pop()
    _expect_error(tmp_path, raw2, "hand.fingers", "4 fingers")
    raw3 = json.loads(DEFAULT_DESCRIPTION_PATH.read_text())
    raw3["arm"]["joints"].pop()
    _expect_error(tmp_path, raw3, "arm.joints", "7 joints")


def test_q_min_not_below_q_max(tmp_path, raw):
    joint = raw["hand"]["fingers"][0]["joints"][1]
    joint["q_min"] = joint["q_max"]
    _expect_error(tmp_path, raw, "hand.fingers[0].joints[1]", "q_min must be < q_max")


@pytest.mark.parametrize("value", ["0.1", None, True, float("nan")])
def test_non_numeric(tmp_path, raw, value):
    raw["hand"]["fingers"][2]["joints"][0]["pos"][2] = value
    _expect_error(tmp_path, raw, "hand.fingers[2].joints[0].pos[2]", "finite number")


def test_bad_vectors(tmp_path, raw):
    raw["hand"]["fingers"][1]["joints"][1]["axis"] = [0.0, 2.0, 0.0]
    _expect_error(tmp_path, raw, "hand.fingers[1].joints[1].axis", "unit vector")
    raw2 = json.loads(DEFAULT_DESCRIPTION_PATH.read_text())
    raw2["hand"]["fingers"][1]["tip"] = [0.0, 0.0]
    _expect_error(tmp_path, raw2, "hand.fingers[1].tip", "3 numbers")


def test_missing_file_and_bad_json(tmp_path):
    with pytest.raises(DescriptionError, match="not found"):
        load_description(tmp_path / "nope.json")
    path = tmp_path / "bad.json"
    path.write_text("{")
    with pytest.raises(DescriptionError, match="not valid JSON"):
        load_description(path)
