"""Test helpers: a tiny stand-in scene (a 7 + 16 joint chain robot, a table, a box object, 11 contact sensors)
with a SceneIndex-like namespace, and a hand-made (T, 93) reference. The stand-in exercises the environment's
plumbing; it is not a robot model (its links do not follow the Panda/Allegro kinematics)."""
from __future__ import annotations

from types import SimpleNamespace

import mujoco
import numpy as np

from dsr import kernels
from dsr.data.schema import FEATURE_DIM
from dsr.robot.description import load_description

FINGERS = ("thumb", "index", "middle", "ring")


def standin_xml() -> str:
    desc = load_description()
    arm_lo, arm_hi = desc.arm.q_min, desc.arm.q_max
    h_lo, h_hi = desc.hand.q_min, desc.hand.q_max
    body = []
    axes = ["0 0 1", "0 1 0", "0 0 1", "0 -1 0", "0 0 1", "0 -1 0", "0 0 1"]
    indent = ""
    for j in range(7):
        body.append(f'<body name="link{j + 1}" pos="0 0 {0.15 if j else 0.1}">'
                    f'<joint name="arm{j}" axis="{axes[j]}" range="{arm_lo[j]} {arm_hi[j]}" damping="5" armature="0.1"/>'
                    f'<geom type="capsule" fromto="0 0 0 0 0 0.12" size="0.04" mass="1"/>')
    body.append('<body name="hand" pos="0 0 0.14"><site name="wrist"/><site name="palm" pos="0.03 0 0.06"/>'
                '<geom name="palm_g" type="box" size="0.02 0.05 0.06" pos="0 0 0.06" mass="0.3"/>')
    sensors = []
    for f, name in enumerate(FINGERS):
        y = 0.045 - 0.03 * f
        chain = f'<body name="{name}0" pos="0 {y} 0.12">'
        for k in range(4):
            j = 4 * f + k
            axis = "1 0 0" if k == 0 else "0 1 0"
            if k:
                chain += f'<body name="{name}{k}" pos="0 0 0.03">'
            chain += (f'<joint name="h{j}" axis="{axis}" range="{h_lo[j]} {h_hi[j]}" damping="0.1" armature="0.01"/>'
                      f'<geom name="{name}_g{k}" type="capsule" fromto="0 0 0 0 0 0.03" size="0.01" mass="0.02"/>')
        chain += f'<site name="{name}_tip" pos="0 0 0.03"/>' + "</body>" * 4
        body.append(chain)
    for name in FINGERS:  # distal zones
        sensors.append(f'<contact name="distal_{name}" geom1="{name}_g3" data="force" reduce="netforce" num="1"/>')
    for name in FINGERS:  # medial
        sensors.append(f'<contact name="medial_{name}" geom1="{name}_g2" data="force" reduce="netforce" num="1"/>')
    for name in FINGERS[1:]:  # proximal
        sensors.append(f'<contact name="proximal_{name}" geom1="{name}_g1" data="found force" reduce="netforce" num="1"/>')
    robot = "".join(body) + "</body>" + "</body>" * 7
    acts = "".join(f'<position joint="arm{j}" kp="400" kv="20"/>' for j in range(7))
    acts += "".join(f'<position joint="h{j}" kp="3" kv="0.1"/>' for j in range(16))
    return f"""<mujoco model="standin"><option timestep="0.008333333333" cone="pyramidal"/>
<worldbody><geom name="table" type="box" size="0.6 0.6 0.02" pos="0.3 0 -0.02"/>
<body name="base" pos="-0.3 0 0">{robot}</body>
<body name="object" pos="0.3 -0.1 0.05"><freejoint name="object"/>
<geom name="object_g" type="box" size="0.03 0.03 0.05" mass="0.2"/></body>
</worldbody><actuator>{acts}</actuator><sensor>{''.join(sensors)}</sensor></mujoco>"""


def standin_scene():
    """(model, index) of the stand-in scene."""
    model = mujoco.MjModel.from_xml_string(standin_xml())
    jid = lambda n: mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, n)  # noqa: E731
    arm_j = [jid(f"arm{j}") for j in range(7)]
    hand_j = [jid(f"h{j}") for j in range(16)]
    obj_j = jid("object")
    sid = lambda n: mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, n)  # noqa: E731
    sens = lambda n: mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SENSOR, n)  # noqa: E731
    zones = [sens(f"distal_{f}") for f in FINGERS] + [sens(f"medial_{f}") for f in FINGERS] + \
        [sens(f"proximal_{f}") for f in FINGERS[1:]]
    index = SimpleNamespace(
        arm_qpos_adr=model.jnt_qposadr[arm_j], hand_qpos_adr=model.jnt_qposadr[hand_j],
        arm_qvel_adr=model.jnt_dofadr[arm_j], hand_qvel_adr=model.jnt_dofadr[hand_j],
        actuator_ids=np.arange(23), object_qpos_adr=model.jnt_qposadr[obj_j] + np.arange(7),
        object_qvel_adr=model.jnt_dofadr[obj_j] + np.arange(6),
        object_body_id=mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "object"),
        wrist_site_id=sid("wrist"), palm_site_id=sid("palm"),
        fingertip_site_ids=np.array([sid(f"{f}_tip") for f in FINGERS]),
        contact_zone_ids=np.array(zones), object_radius=0.065,
        base_pos=np.array([-0.3, 0.0, 0.0]), base_quat_wxyz=np.array([1.0, 0.0, 0.0, 0.0]))
    return model, index


def handmade_reference(num_frames: int = 40, shift=(0.0, 0.0), seed: int = 0) -> np.ndarray:
    """A (T, 93) reference: the wrist descends toward the object from a reachable pose in front of the robot,
    the fingertips close from an open to a curled pose (FK of the hand model), the object rests on the table."""
    from dsr.kernels import HandKinematics

    rng = np.random.default_rng(seed)
    T = num_frames
    s = np.linspace(0.0, 1.0, T)[:, None]
    x = np.zeros((T, FEATURE_DIM))
    start, end = np.array([0.25, -0.10, 0.30]), np.array([0.30, -0.10, 0.16])
    x[:, 0:3] = start + s * (end - start) + np.array([shift[0], shift[1], 0.0])
    # palm down (+x of the wrist frame = world -z), fingers forward (+z of the wrist frame = world +x)
    R = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]])
    R = kernels.axis_angle_to_matrix(np.array([0.0, 0.0, 0.1 * rng.standard_normal()])) @ R
    x[:, 3:9] = kernels.matrix_to_rot6d(R)
    x[:, 9:12] = np.array([0.30 + shift[0], -0.10 + shift[1], 0.05])
    x[:, 12:18] = kernels.matrix_to_rot6d(np.eye(3))
    hand = HandKinematics.from_description()
    q_open = 0.5 * (hand.q_min + hand.q_max) * 0.3
    q_closed = hand.q_min + 0.6 * (hand.q_max - hand.q_min)
    q = q_open + s * (q_closed - q_open)
    tips = hand.fk(q)  # (T, 4, 3) wrist frame
    kp = np.zeros((T, 25, 3))
    for f in range(4):
        for k in range(5):  # base to tip along the wrist -> tip line
            kp[:, 5 * f + k] = tips[:, f] * (k + 1) / 5.0
    kp[:, 20:] = kp[:, 15:20] * 0.9
    x[:, 18:] = kp.reshape(T, 75)
    return x
