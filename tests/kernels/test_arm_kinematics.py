"""Arm kinematics: Jacobian vs finite differences, C++ vs NumPy parity, IK convergence and limits, bad input."""
import dataclasses

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from dsr import _core
from dsr.kernels import ArmIkSettings, ArmKinematics
from dsr.reference import arm as ref
from dsr.reference.rotation import matrix_to_axis_angle, quat_to_matrix
from dsr.robot.description import load_description

N = 1000


@pytest.fixture(scope="module")
def default_arm():
    return ArmKinematics.from_description()


@pytest.fixture(scope="module")
def placed_arm():
    """The arm on an arbitrary base, with an arbitrary tool: exercises both fixed transforms."""
    T_base = (np.array([0.3, -0.2, 0.75]), np.array([0.9, 0.1, -0.2, 0.35]))
    T_tool = (np.array([0.01, -0.02, 0.06]), np.array([0.3826834, 0.0, 0.0, 0.9238795]))
    return ArmKinematics.from_description(T_base_to_world=T_base, T_tool_to_flange=T_tool)


def uniform_q(arm, rng, n, margin=0.0):
    return rng.uniform(arm.q_min + margin, arm.q_max - margin, size=(n, 7))


def reachable_problem(arm, rng, n, perturbation=0.3):
    """Targets FK(q_true) for q_true uniform within the limits; warm starts q_true + U(-0.3, 0.3) clipped."""
    q_true = uniform_q(arm, rng, n)
    pos, quat = arm.fk(q_true)
    q_init = np.clip(q_true + rng.uniform(-perturbation, perturbation, size=(n, 7)), arm.q_min, arm.q_max)
    return pos, quat, q_init


def test_joint_limits_come_from_the_description(default_arm):
    desc = load_description().arm
    np.testing.assert_array_equal(default_arm.q_min, desc.q_min)
    np.testing.assert_array_equal(default_arm.q_max, desc.q_max)
    with pytest.raises(ValueError):
        default_arm.q_min[0] = 0.0


def test_settings_defaults_match_cpp():
    cpp = _core.ArmIkSettings()
    for f in dataclasses.fields(ArmIkSettings):
        assert getattr(cpp, f.name) == getattr(ArmIkSettings(), f.name), f.name


@pytest.mark.parametrize("impl", ["cpp", "numpy"])
def test_jacobian_matches_central_differences(placed_arm, rng, impl):
    if impl == "cpp":
        fk, jac = placed_arm.fk, placed_arm.jacobian
    else:
        fk = lambda q: ref.fk(placed_arm.geometry, q)  # noqa: E731
        jac = lambda q: ref.jacobian(placed_arm.geometry, q)  # noqa: E731
    q = uniform_q(placed_arm, rng, 200)
    J = jac(q)
    h = 1e-6
    for j in range(7):
        dq = np.zeros(7)
        dq[j] = h
        p_plus, quat_plus = fk(q + dq)
        p_minus, quat_minus = fk(q - dq)
        v = (p_plus - p_minus) / (2 * h)
        # World-frame angular velocity from the log map: log(R(q + h) R(q - h)^T) / 2h.
        w = matrix_to_axis_angle(quat_to_matrix(quat_plus) @ np.swapaxes(quat_to_matrix(quat_minus), 1, 2)) / (2 * h)
        np.testing.assert_allclose(J[:, 0:3, j], v, atol=1e-7)
        np.testing.assert_allclose(J[:, 3:6, j], w, atol=1e-7)


def test_fk_and_jacobian_parity(placed_arm, default_arm, rng):
    for arm in (default_arm, placed_arm):
        q = rng.uniform(-4.0, 4.0, size=(N, 7))  # FK and J are defined beyond the limits too
        for frame in ("tool", "flange"):
            pos, quat = arm.fk(q, frame=frame)
            pos_ref, quat_ref = ref.fk(arm.geometry, q, frame=frame)
            np.testing.assert_allclose(pos, pos_ref, atol=1e-9, rtol=0)
            np.testing.assert_allclose(quat, quat_ref, atol=1e-9, rtol=0)
        np.testing.assert_allclose(arm.jacobian(q), ref.jacobian(arm.geometry, q), atol=1e-9, rtol=0)


def test_ik_parity(placed_arm, rng):
    pos, quat, q_init = reachable_problem(placed_arm, rng, N)
    # Include rows that never converge (cap hit, limits active): their iterates must agree too.
    pos[:50] += rng.normal(size=(50, 3))
    got = placed_arm.ik(pos, quat, q_init)
    want = ref.ik(placed_arm.geometry, pos, quat, q_init)
    assert got.converged[:50].sum() < 50 and got.converged[50:].mean() > 0.99
    np.testing.assert_allclose(got.q, want.q, atol=1e-9, rtol=0)
    np.testing.assert_allclose(got.pos_err, want.pos_err, atol=1e-9, rtol=0)
    np.testing.assert_allclose(got.rot_err, want.rot_err, atol=1e-9, rtol=0)
    np.testing.assert_array_equal(got.iterations, want.iterations)
    np.testing.assert_array_equal(got.converged, want.converged)
    assert got.iterations.dtype == np.int32 and got.converged.dtype == np.uint8


def test_ik_converges_on_random_reachable_poses(default_arm):
    rng = np.random.default_rng(2024)
    n = 10_000
    pos, quat, q_init = reachable_problem(default_arm, rng, n)
    s = ArmIkSettings()
    res = default_arm.ik(pos, quat, q_init, s)
    rate = res.converged.mean()
    print(f"\nIK: {100 * rate:.2f}% of {n} converged, mean iterations {res.iterations.mean():.2f} "
          f"(converged rows {res.iterations[res.converged == 1].mean():.2f}), max {res.iterations.max()}")
    assert rate >= 0.995
    ok = res.converged == 1
    assert np.all(res.pos_err[ok] < s.tol_position) and np.all(res.rot_err[ok] < s.tol_rotation)
    assert np.all(res.iterations <= s.max_iterations)
    # The reported errors are those of the returned q.
    p, qq = default_arm.fk(res.q)
    np.testing.assert_allclose(np.linalg.norm(pos - p, axis=1), res.pos_err, atol=1e-12)
    R_err = quat_to_matrix(quat) @ np.swapaxes(quat_to_matrix(qq), 1, 2)
    np.testing.assert_allclose(np.linalg.norm(matrix_to_axis_angle(R_err), axis=1), res.rot_err, atol=1e-9)


def test_ik_at_the_solution_takes_no_step(placed_arm, rng):
    q = uniform_q(placed_arm, rng, 100, margin=0.05)
    pos, quat = placed_arm.fk(q)
    res = placed_arm.ik(pos, quat, q)
    assert np.all(res.converged == 1) and np.all(res.iterations == 0)
    np.testing.assert_array_equal(res.q, q)


def test_ik_keyword_overrides_and_single_item(default_arm, rng):
    pos, quat, q_init = reachable_problem(default_arm, rng, 1)
    capped = default_arm.ik(pos[0] + 3.0, quat[0], q_init[0], max_iterations=3)
    assert capped.q.shape == (7,) and capped.iterations == 3 and capped.converged == 0
    single = default_arm.ik(pos[0], quat[0], q_init[0])
    batch = default_arm.ik(pos, quat, q_init)
    np.testing.assert_array_equal(single.q, batch.q[0])
    p1, q1 = default_arm.fk(q_init[0])
    assert p1.shape == (3,) and q1.shape == (4,)
    assert default_arm.jacobian(q_init[0]).shape == (6, 7)


def test_fk_out_arguments(default_arm, rng):
    q = uniform_q(default_arm, rng, 5)
    pos, quat = np.empty((5, 3)), np.empty((5, 4))
    r_pos, r_quat = default_arm.fk(q, out=(pos, quat))
    assert r_pos is pos and r_quat is quat
    np.testing.assert_array_equal(pos, default_arm.fk(q)[0])
    J = np.empty((5, 6, 7))
    assert default_arm.jacobian(q, out=J) is J


joint_fractions = arrays(np.float64, (7,), elements=st.floats(-0.5, 1.5))  # beyond the limits on purpose
targets = arrays(np.float64, (3,), elements=st.floats(-1.5, 1.5))
quats = arrays(np.float64, (4,), elements=st.floats(-1, 1)).filter(lambda q: np.linalg.norm(q) > 1e-3)


@settings(max_examples=200, deadline=None)
@given(joint_fractions, targets, quats, st.integers(0, 30))
def test_ik_output_within_joint_limits(fraction, target, quat, max_iterations):
    arm = ArmKinematics.from_description()
    q_init = arm.q_min + fraction * (arm.q_max - arm.q_min)
    res = arm.ik(target, quat, q_init, max_iterations=max_iterations)
    assert np.all(res.q >= arm.q_min) and np.all(res.q <= arm.q_max)
    assert 0 <= res.iterations <= max_iterations
    assert np.isfinite(res.pos_err) and 0.0 <= res.rot_err <= np.pi + 1e-12


@settings(max_examples=200, deadline=None)
@given(arrays(np.float64, (7,), elements=st.floats(-10, 10)))
def test_fk_quaternion_is_unit_with_nonnegative_w(q):
    _, quat = ArmKinematics.from_description().fk(q)
    assert abs(np.linalg.norm(quat) - 1.0) < 1e-12 and quat[0] >= 0.0


# ---- bad input ---------------------------------------------------------------------------------------------

def _core_ik_args(n=4):
    return dict(target_pos=np.zeros((n, 3)), target_quat=np.tile([1.0, 0, 0, 0], (n, 1)), q_init=np.zeros((n, 7)),
                settings=_core.ArmIkSettings(), q=np.empty((n, 7)), pos_err=np.empty(n), rot_err=np.empty(n),
                iterations=np.empty(n, dtype=np.int32), converged=np.empty(n, dtype=np.uint8))


@pytest.mark.parametrize("name", ["target_pos", "target_quat", "q_init", "q", "pos_err", "rot_err", "iterations",
                                  "converged"])
@pytest.mark.parametrize("defect", ["shape", "dtype", "noncontiguous"])
def test_core_ik_rejects_bad_arrays(default_arm, name, defect):
    args = _core_ik_args()
    a = args[name]
    if defect == "shape":
        shape = a.shape[:-1] + (a.shape[-1] + 1,)  # for 1-D outputs: a batch size differing from the inputs'
        args[name] = np.zeros(shape, dtype=a.dtype)
    elif defect == "dtype":
        args[name] = a.astype(np.float32 if a.dtype == np.float64 else np.float64)
    else:
        args[name] = np.zeros((a.shape[0] * 2,) + a.shape[1:], dtype=a.dtype)[::2]
    with pytest.raises(ValueError, match=name):
        default_arm._model.ik(**args)


@pytest.mark.parametrize("name", ["target_pos", "target_quat", "q_init"])
def test_core_ik_rejects_nan(default_arm, name):
    args = _core_ik_args()
    args[name] = args[name].copy()
    args[name][2, 1] = np.nan
    with pytest.raises(ValueError, match=name):
        default_arm._model.ik(**args)


def test_core_fk_and_jacobian_reject_bad_arrays(default_arm):
    m = default_arm._model
    with pytest.raises(ValueError, match="q"):
        m.fk(np.zeros((4, 6)), np.empty((4, 3)), np.empty((4, 4)))
    with pytest.raises(ValueError, match="q"):
        m.fk(np.zeros((4, 7), dtype=np.float32), np.empty((4, 3)), np.empty((4, 4)))
    with pytest.raises(ValueError, match="q"):
        m.jacobian(np.zeros((4, 14))[:, ::2], np.empty((4, 6, 7)))
    with pytest.raises(ValueError, match="tool_quat"):
        m.fk(np.zeros((4, 7)), np.empty((4, 3)), np.empty((5, 4)))
    with pytest.raises(ValueError, match="flange_pos"):
        m.fk(np.zeros((4, 7)), np.empty((4, 3)), np.empty((4, 4)), np.empty((4, 4)))
    with pytest.raises(ValueError, match="out"):
        m.jacobian(np.zeros((4, 7)), np.empty((4, 7, 6)))


def test_wrapper_rejects_bad_input(default_arm):
    q = np.zeros((3, 7))
    bad_q = q.copy()
    bad_q[1, 3] = np.nan
    with pytest.raises(ValueError, match="q"):
        default_arm.fk(bad_q)
    with pytest.raises(ValueError, match="q"):
        default_arm.jacobian(np.zeros((3, 6)))
    with pytest.raises(ValueError, match="q"):
        default_arm.fk(np.array([["a"] * 7]))
    pos, quat = default_arm.fk(q)
    with pytest.raises(ValueError, match="target_quat"):
        default_arm.ik(pos, quat[:2], q)
    with pytest.raises(ValueError, match="q_init"):
        default_arm.ik(pos, quat, np.zeros((3, 6)))
    nan_pos = pos.copy()
    nan_pos[0, 0] = np.nan
    with pytest.raises(ValueError, match="target_pos"):
        default_arm.ik(nan_pos, quat, q)
    with pytest.raises(ValueError, match="target_quat"):
        default_arm.ik(pos, np.zeros((3, 4)), q)
    with pytest.raises(ValueError, match="max_iterations"):
        default_arm.ik(pos, quat, q, max_iterations=-1)
    with pytest.raises(ValueError, match="frame"):
        default_arm.fk(q, frame="elbow")
    with pytest.raises(ValueError, match="out"):
        default_arm.jacobian(q, out=np.empty((3, 6, 7), dtype=np.float32))


def test_constructor_rejects_bad_description():
    desc = load_description().arm
    good = dict(a=desc.a, d=desc.d, alpha=desc.alpha, q_min=desc.q_min, q_max=desc.q_max, flange_dh=desc.flange_dh,
                base_pos=np.zeros(3), base_quat=np.array([1.0, 0, 0, 0]), tool_pos=np.zeros(3),
                tool_quat=np.array([1.0, 0, 0, 0]))
    _core.ArmModel(**good)
    for name, value in [("a", np.zeros(6)), ("alpha", np.zeros((7, 1))), ("flange_dh", np.zeros(4)),
                        ("base_quat", np.zeros(3)), ("tool_pos", np.array([0.0, np.nan, 0.0])),
                        ("tool_quat", np.zeros(4)), ("d", np.zeros(7, dtype=np.float32))]:
        with pytest.raises(ValueError, match=name):
            _core.ArmModel(**{**good, name: value})
    with pytest.raises(ValueError, match="q_min"):
        _core.ArmModel(**{**good, "q_min": desc.q_max})
    with pytest.raises(ValueError, match="T_base_to_world"):
        ArmKinematics.from_description(T_base_to_world=np.eye(3))
    with pytest.raises(ValueError, match="T_tool_to_flange"):
        ArmKinematics.from_description(T_tool_to_flange=(np.zeros(3), np.zeros(4)))


def test_wrist_frame_is_flange_composed_with_the_hand_mount(rng):
    from dsr.robot.description import load_description

    mount = load_description().T_hand_to_flange
    wrist = ArmKinematics.wrist()
    flange = ArmKinematics.from_description()
    q = rng.uniform(flange.q_min, flange.q_max, size=(50, 7))
    p_f, q_f = flange.fk(q)
    p_w, q_w = wrist.fk(q)
    R_f = quat_to_matrix(q_f)
    np.testing.assert_allclose(p_w, p_f + R_f @ mount.pos, atol=1e-12)
    np.testing.assert_allclose(quat_to_matrix(q_w), R_f @ quat_to_matrix(mount.quat_wxyz), atol=1e-12)


def test_ik_writes_into_out(rng):
    arm = ArmKinematics.from_description()
    q_true = rng.uniform(arm.q_min + 0.1, arm.q_max - 0.1, size=(20, 7))
    pos, quat = arm.fk(q_true)
    n = len(q_true)
    out = ref.ArmIkResult(q=np.empty((n, 7)), pos_err=np.empty(n), rot_err=np.empty(n),
                          iterations=np.empty(n, np.int32), converged=np.empty(n, np.uint8))
    res = arm.ik(pos, quat, q_true, out=out)
    assert res is out
    np.testing.assert_array_equal(out.q, arm.ik(pos, quat, q_true).q)
    with pytest.raises(ValueError, match="out.iterations"):
        arm.ik(pos, quat, q_true, out=dataclasses.replace(out, iterations=np.empty(n, np.int64)))
