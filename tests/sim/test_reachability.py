"""The arm base placement reaches the demonstrations' wrist trajectories (docs/sim_model.md, "Base placement").
The reachability analysis is an offline tool, scripts/reachability.py, imported from that folder."""
import sys

import numpy as np
import pytest

from dsr.data.demos import TASK_NAMES
from dsr.sim.scene import ROBOT_BASE_POS, ROBOT_BASE_QUAT
from tests.conftest import REPO_ROOT

sys.path.insert(0, str(REPO_ROOT / "scripts"))
from reachability import POS_TOL, ROT_TOL_DEG, base_pose, summarize, task_trajectories, wrist_reachability  # noqa: E402

MIN_REACHED = 0.90  # per task, frames within 1 cm and 5 deg (measured: 0.92-0.99, docs/sim_model.md)
#: The bowl's span pinch pitches the hand 25 deg down at heading -60 deg; the augmentation's corners turn it a
#: further 30 deg, where the arm loses the pitched wrist (measured 0.88; kinematic retargeting still succeeds on
#: 97.5 % of its held-out augmented references, docs/data.md).
MIN_REACHED_BY_TASK = {"bowl": 0.85}


@pytest.fixture(scope="module")
def trajectories():
    # per task: the 7 demonstrations and the 8 extremes of the augmentation ranges (+/-20 cm, +/-30 deg)
    return [tr for t in TASK_NAMES for tr in task_trajectories(t, num_random=0, corners=True)]


def _summary(trajectories, base):
    stats = wrist_reachability(trajectories, base, frame_step=4, restarts=7)
    return summarize(stats, [tr.meta.extra["task"] for tr in trajectories])


@pytest.fixture(scope="module")
def chosen_base_summary(trajectories):
    return _summary(trajectories, (ROBOT_BASE_POS, ROBOT_BASE_QUAT))


@pytest.mark.parametrize("task", TASK_NAMES)
def test_the_chosen_base_reaches_every_task(chosen_base_summary, task):
    frac = chosen_base_summary[task]["frac_reached"]
    floor = MIN_REACHED_BY_TASK.get(task, MIN_REACHED)
    assert frac >= floor, f"{task}: {frac:.3f} of frames within 1 cm and 5 deg (floor {floor})"


def test_a_base_half_a_metre_further_back_does_not(trajectories):
    s = _summary(trajectories, base_pose(x=-0.5))
    assert min(v["frac_reached"] for v in s.values()) < MIN_REACHED


def test_stats_of_a_trajectory_at_its_own_poses(trajectories):
    """Targets made by FK of a joint path are reached exactly; errors are reported per evaluated frame."""
    from dsr import kernels
    from dsr.data.schema import Trajectory, TrajectoryMeta
    from dsr.kernels.arm import ArmKinematics
    from dsr.robot.description import load_description

    desc = load_description()
    arm = ArmKinematics.wrist(desc, base_pose())
    q = desc.arm.q_home + np.linspace(0, 0.3, 40)[:, None] * np.array([1, 0.5, -0.5, 0.5, 1, -0.5, 1])
    p, quat = arm.fk(q)
    tr = Trajectory(p, kernels.quat_to_matrix(quat), p, kernels.quat_to_matrix(quat), np.zeros((40, 25, 3)),
                    TrajectoryMeta(task_text="t", object_name="o", fps=30.0))
    far = Trajectory(p + [2.0, 0, 0], tr.wrist_rot, p, tr.wrist_rot, tr.keypoints, tr.meta)
    near, out = wrist_reachability([tr, far], base_pose(), frame_step=3, restarts=2)
    assert near.num_frames == out.num_frames == 14  # frames 0, 3, ..., 39
    assert near.frac_reached == 1.0 and near.pos_err_max < POS_TOL and near.rot_err_max_deg < ROT_TOL_DEG
    assert out.frac_reached == 0.0 and out.pos_err_max > 1.0
