"""The grip diagnostic (dsr.evaluation.grip): the demand is MuJoCo's own actuator force where it is not clamped,
and the limit where it is; the rollout's output is well formed and bad input is refused."""
from __future__ import annotations

import mujoco
import numpy as np
import pytest


def test_the_demand_is_mujocos_actuator_force_over_its_limit_and_above_one_where_clamped():
    from dsr.evaluation.grip import actuator_demand
    from dsr.sim.layout import SceneLayout
    from dsr.sim.scene import build_scene

    model, index = build_scene("hammer")
    lay = SceneLayout.from_index(model, index)
    data = mujoco.MjData(model)
    rng = np.random.default_rng(0)
    hand = lay.actuator_ids[7:]
    seen = []
    for _ in range(5):
        data.qpos[lay.hand_qpos_adr] = rng.uniform(-0.2, 1.0, 16)
        data.qvel[lay.hand_qvel_adr] = rng.normal(0.0, 2.0, 16)
        lo, hi = model.actuator_ctrlrange[hand].T
        data.ctrl[hand] = rng.uniform(lo - 0.3, hi + 0.3)  # some beyond the range, which MuJoCo clamps first
        mujoco.mj_forward(model, data)
        demand = actuator_demand(model, hand, data.ctrl[hand], data.qpos[lay.hand_qpos_adr],
                                 data.qvel[lay.hand_qvel_adr])
        force = np.abs(data.actuator_force[hand]) / model.actuator_forcerange[hand, 1]
        np.testing.assert_allclose(force, np.minimum(demand, 1.0), rtol=1e-9, atol=1e-12)
        seen.append(demand)
    assert (np.stack(seen) > 1.0).any() and (np.stack(seen) < 1.0).any()  # both regimes are exercised


def test_grip_demand_of_a_teacher_is_well_formed_and_bad_input_is_refused(tiny_full_teacher, tmp_path):
    from dsr.evaluation.grip import grip_torque_demand, write_grip_table

    rows = grip_torque_demand(tiny_full_teacher, {}, frictions=(1.0, 0.5), num_envs=2)
    assert [r.robot_friction for r in rows] == [1.0, 0.5]
    for r in rows:
        assert 0.0 <= r.lifted_share <= 1.0 and len(r.saturated_share) == 16 and len(r.median_demand) == 16
        assert all(0.0 <= s <= 1.0 for s in r.saturated_share) and r.episodes == 2
    md = write_grip_table(rows, [f"j{i}" for i in range(16)], tmp_path / "grip.md")
    assert "\n| 1 | " in md and "\n| 0.5 | " in md and (tmp_path / "grip.md").read_text() == md
    with pytest.raises(ValueError, match="frictions must be positive"):
        grip_torque_demand(tiny_full_teacher, {}, frictions=(0.0,), num_envs=2)
    with pytest.raises(ValueError, match="lift_m must be > 0"):
        grip_torque_demand(tiny_full_teacher, {}, lift_m=0.0, num_envs=2)
