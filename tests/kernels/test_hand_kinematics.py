"""Hand kinematics: FK against the MuJoCo Menagerie Allegro model, closed-form IK round trips, unreachable
targets, C++/NumPy parity, compiled-in vs run-time description, and bad-input errors."""
import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from dsr import _core
from dsr.kernels import HandKinematics
from dsr.reference.hand import HandReference
from dsr.robot.description import load_description
from tests.conftest import menagerie_model

TOL = 1e-9
TIP_BODIES = ("th_tip", "ff_tip", "mf_tip", "rf_tip")


@pytest.fixture(scope="module")
def hk():
    return HandKinematics.from_description()


@pytest.fixture(scope="module")
def ref():
    return HandReference()


def test_fk_matches_menagerie(hk, rng):
    mujoco = pytest.importorskip("mujoco", reason="the mujoco package is needed for the Menagerie cross-check")
    model = mujoco.MjModel.from_xml_path(str(menagerie_model("wonik_allegro/right_hand.xml")))
    data = mujoco.MjData(model)
    desc = load_description().hand
    qpos_adr = np.array([model.joint(name).qposadr[0] for name in desc.joint_names])
    jnt_ids = [model.joint(name).id for name in desc.joint_names]
    np.testing.assert_array_equal(model.jnt_range[jnt_ids], np.stack([desc.q_min, desc.q_max], 1))
    palm = desc.T_menagerie_palm_to_root
    R_palm_to_root = _core_quat_to_matrix(palm.quat_wxyz)
    n = 300
    q = rng.uniform(hk.q_min, hk.q_max, size=(n, 16))
    ours = hk.fk(q)
    theirs = np.empty_like(ours)
    palm_id = model.body("palm").id
    capsules = []
    for name in TIP_BODIES:  # the fingertip point: centre of the end hemisphere of the tip capsule
        bid = model.body(name).id
        g = [g for g in range(model.ngeom) if model.geom_bodyid[g] == bid and model.geom_type[g] == mujoco.mjtGeom.mjGEOM_CAPSULE]
        assert len(g) == 1, name
        capsules.append(g[0])
    for i in range(n):
        data.qpos[qpos_adr] = q[i]
        mujoco.mj_kinematics(model, data)
        R_palm = data.xmat[palm_id].reshape(3, 3)
        for f, g in enumerate(capsules):
            p_world = data.geom_xpos[g] + data.geom_xmat[g].reshape(3, 3)[:, 2] * model.geom_size[g, 1]
            p_palm = R_palm.T @ (p_world - data.xpos[palm_id])
            theirs[i, f] = R_palm_to_root @ p_palm + palm.pos
    np.testing.assert_allclose(ours, theirs, atol=TOL, rtol=0)


def _core_quat_to_matrix(q):
    out = np.empty((1, 3, 3))
    _core.quat_to_matrix(np.ascontiguousarray(q[None], dtype=np.float64), out)
    return out[0]


def test_ik_round_trip_batch(hk, ref, rng):
    """10,000 FK targets of joints within limits that satisfy the redundancy rule: IK recovers all of them."""
    q = ref.sample_rule_joints(rng, 10_000)
    tips = hk.fk(q)
    q_back, err = hk.ik(tips)
    joint_ok = np.abs(q_back - q).max(axis=1) <= TOL
    tip_ok = np.abs(hk.fk(q_back) - tips).max(axis=(1, 2)) <= TOL
    rate = np.mean(joint_ok & tip_ok)
    print(f"IK round-trip success rate {rate:.2%}, max joint error {np.abs(q_back - q).max():.3g} rad, "
          f"max reach error {err.max():.3g} m")
    assert rate == 1.0
    assert err.max() <= TOL


def _rule_joints(ref, unit):
    q, valid = ref.rule_joints_from_unit(np.asarray(unit)[None])
    return q[0], bool(valid[0])


@settings(max_examples=300, deadline=None)
@given(arrays(np.float64, (16,), elements=st.floats(0.0, 1.0)))
def test_ik_round_trip_property(unit):
    ref = HandReference()
    hk = HandKinematics.from_description()
    q, valid = _rule_joints(ref, unit)
    assume(valid)
    tips = hk.fk(q)
    q_back, err = hk.ik(tips)
    assert np.all(q_back >= hk.q_min) and np.all(q_back <= hk.q_max)
    np.testing.assert_allclose(hk.fk(q_back), tips, atol=TOL, rtol=0)
    assert err.max() <= TOL
    # Joints are recovered where they are identifiable and well conditioned: away from the straight finger
    # (q2 = 0, thumb q3 = 0: a fold of the FK map where d tip / d q vanishes) and, for a finger's q0, away from a
    # tip on the joint-0 axis, where the bearing is undefined.
    conditioned = np.ones(16, bool)
    for f in range(1, 4):
        if q[4 * f + 2] < 1e-6:
            conditioned[4 * f:4 * f + 4] = False
        t_base = (tips[f] - ref.t_base[f]) @ ref.R_base[f]
        if np.hypot(t_base[0], t_base[1]) < 1e-6:
            conditioned[4 * f] = False
    if q[3] < 1e-6:
        conditioned[0:4] = False
    np.testing.assert_allclose(q_back[conditioned], q[conditioned], atol=TOL, rtol=0)


NEAR_FOLD = [6e-8, 3e-8, 1e-8, 1e-7, 2e-7, 0.0]


@pytest.mark.parametrize("others", [1.0, 0.0])
@pytest.mark.parametrize("j", NEAR_FOLD)
def test_ik_near_fold_with_clamped_previous_joint(hk, ref, others, j):
    """Deterministic reproducer of the near-fold miss: row k has all finger joints at one limit (others = 1:
    upper, 0: lower) and the thumb's at the upper one, but joint k at unit value j; for k = a finger's q2 or the
    thumb's q3 that is an almost straight chain (q2 ~ 1e-8 .. 2e-7 rad) with the previous joint at its limit,
    where the radial equation alone missed by 2-9e-9 m. (A thumb with thj2 at its lower limit and thj3 near 0
    cannot satisfy the polar-angle rule, so the thumb stays at the upper limits.)"""
    units = np.full((16, 16), others)
    units[:, :4] = 1.0
    units[np.arange(16), np.arange(16)] = j
    q, valid = ref.rule_joints_from_unit(units)
    assert valid[3:].all()  # rows 0-2 (thumb thj0..thj2 off the upper limit) may break the thumb rule
    q = q[valid]
    tips = hk.fk(q)
    for ik in (hk.ik, ref.ik):
        q_back, err = ik(tips)
        assert np.all(q_back >= hk.q_min) and np.all(q_back <= hk.q_max)
        np.testing.assert_allclose(hk.fk(q_back), tips, atol=TOL, rtol=0)
        assert err.max() <= TOL


def test_ik_boundary_units_round_trip(hk, ref):
    """Random rule configurations with about a third of the unit values at 0, 1 or just off them (straight
    chains, joints at limits, near-fold flexion): every tip is reached by both implementations."""
    rng = np.random.default_rng(11)
    units = rng.uniform(size=(6000, 16))
    boundary = rng.uniform(size=units.shape) < 0.3
    units[boundary] = rng.choice([0.0, 1.0, 1e-9, 1e-8, 3e-8, 1e-7, 2e-7, 1.0 - 1e-8], size=boundary.sum())
    q, valid = ref.rule_joints_from_unit(units)
    q = q[valid]
    assert len(q) > 1000
    tips = hk.fk(q)
    for ik in (hk.ik, ref.ik):
        q_back, err = ik(tips)
        np.testing.assert_allclose(hk.fk(q_back), tips, atol=TOL, rtol=0)
        assert err.max() <= TOL


@pytest.mark.parametrize("proximal", [0.0, 0.5, 1.0])
def test_ik_straight_fingers_reach_exactly(hk, ref, proximal):
    """At the fold of the FK map (straight distal joints: finger q2 = q3 = 0, thumb q3 = 0), also with q1 at a
    limit, the tips are reached; q2 (thumb q3) is snapped to 0 there instead of sqrt-amplified rounding."""
    unit = np.full(16, 0.5)
    unit[[2, 6, 10, 14]] = 0.0  # finger q2 = q3 = 0
    unit[[5, 9, 13]] = proximal  # finger q1 at its lower limit, mid-range, upper limit
    unit[3] = 0.0  # thumb q3 = 0
    unit[2] = 0.7  # thumb q2 where thj1 can satisfy the rule with a straight thj3
    q, valid = ref.rule_joints_from_unit(unit[None])
    assert valid[0]
    q_back, err = hk.ik(hk.fk(q))
    assert err.max() <= TOL
    np.testing.assert_allclose(q_back, q, atol=TOL)


def test_ik_unreachable_targets(hk, ref, rng):
    n = 2000
    centre = hk.fk(0.5 * (hk.q_min + hk.q_max))
    tips = centre + rng.normal(scale=0.1, size=(n, 4, 3))  # mostly far outside the workspace
    tips[:50] = 0.0  # the wrist origin
    tips[50:100] = ref.t_base[None] + 1e-14 * rng.normal(size=(50, 4, 3))  # on joint-0 origins: bearing undefined
    tips[100:150] = centre * 10.0
    q, err = hk.ik(tips)
    assert np.all(np.isfinite(q)) and np.all(np.isfinite(err))
    assert np.all(q >= hk.q_min) and np.all(q <= hk.q_max)
    np.testing.assert_allclose(err, np.linalg.norm(hk.fk(q) - tips, axis=-1), atol=1e-15)
    assert np.all(err[:150] > 1e-3)
    assert np.mean(err > 1e-6) > 0.9
    q_ref, err_ref = ref.ik(tips)
    regular = np.r_[0:50, 100:n]  # on the joint-0 origins the bearing is rounding noise: no parity there
    np.testing.assert_allclose(q[regular], q_ref[regular], atol=TOL, rtol=0)
    np.testing.assert_allclose(err, err_ref, atol=TOL, rtol=0)


def test_parity_with_reference(hk, ref, rng):
    n = 2000
    q = rng.uniform(hk.q_min - 0.3, hk.q_max + 0.3, size=(n, 16))  # FK is defined outside the limits too
    np.testing.assert_allclose(hk.fk(q), ref.fk(q), atol=TOL, rtol=0)
    tips = ref.fk(rng.uniform(hk.q_min, hk.q_max, size=(n, 16))) + rng.normal(scale=0.01, size=(n, 4, 3))
    q_c, err_c = hk.ik(tips)
    q_r, err_r = ref.ik(tips)
    np.testing.assert_allclose(q_c, q_r, atol=TOL, rtol=0)
    np.testing.assert_allclose(err_c, err_r, atol=TOL, rtol=0)
    assert hk.thumb_polar_angle == pytest.approx(ref.psi0, abs=1e-15)


def test_compiled_default_equals_runtime_description(hk, rng):
    compiled = HandKinematics.compiled_default()
    q = rng.uniform(hk.q_min, hk.q_max, size=(500, 16))
    np.testing.assert_allclose(compiled.fk(q), hk.fk(q), atol=1e-15, rtol=0)
    tips = hk.fk(q) + rng.normal(scale=0.005, size=(500, 4, 3))
    np.testing.assert_allclose(compiled.ik(tips)[0], hk.ik(tips)[0], atol=1e-15, rtol=0)
    desc = load_description()
    arrays_c = _core.HandModel.compiled_default().description_arrays()
    np.testing.assert_array_equal(arrays_c["joint_pos"], desc.hand.joint_pos)
    np.testing.assert_array_equal(arrays_c["q_min"], desc.hand.q_min)
    np.testing.assert_allclose(arrays_c["T_hand_to_flange"], desc.T_hand_to_flange.as_array(), atol=1e-15)


def test_ik_reach_error_is_fk_distance_and_ik_is_idempotent(hk, rng):
    tips = hk.fk(rng.uniform(hk.q_min, hk.q_max, size=(1000, 16))) + rng.normal(scale=0.02, size=(1000, 4, 3))
    q, err = hk.ik(tips)
    np.testing.assert_allclose(err, np.linalg.norm(hk.fk(q) - tips, axis=-1), atol=1e-15)
    # IK's own solutions satisfy the rule; where they reach their target they are fixed points of IK o FK.
    reached = err.max(axis=1) < 1e-12
    assert reached.mean() > 0.0
    q2, err2 = hk.ik(hk.fk(q[reached]))
    assert err2.max() <= TOL
    np.testing.assert_allclose(hk.fk(q2), hk.fk(q[reached]), atol=TOL)


def test_single_item_and_out(hk, rng):
    q = rng.uniform(hk.q_min, hk.q_max, size=(3, 16))
    out = np.empty((3, 4, 3))
    assert hk.fk(q, out=out) is out
    np.testing.assert_array_equal(hk.fk(q[1]), out[1])
    q_out, e_out = np.empty((3, 16)), np.empty((3, 4))
    q_res, e_res = hk.ik(out, out=(q_out, e_out))
    assert q_res is q_out and e_res is e_out
    q1, e1 = hk.ik(out[2])
    assert q1.shape == (16,) and e1.shape == (4,)
    np.testing.assert_array_equal(q1, q_out[2])


@pytest.mark.parametrize("bad, name", [
    (np.zeros((5, 15)), "q"),
    (np.zeros((5, 16), dtype=complex), "q"),
    (np.full((5, 16), np.nan), "q"),
    (np.array([["a"] * 16]), "q"),
])
def test_fk_bad_input(hk, bad, name):
    with pytest.raises(ValueError, match=name):
        hk.fk(bad)


@pytest.mark.parametrize("bad", [np.zeros((5, 4, 2)), np.zeros((5, 3, 3)), np.full((2, 4, 3), np.inf)])
def test_ik_bad_input(hk, bad):
    with pytest.raises(ValueError, match="tips_wrist"):
        hk.ik(bad)


def test_core_bad_input():
    model = _core.HandModel.compiled_default()
    with pytest.raises(ValueError, match="q"):
        model.fk(np.zeros((16, 4))[:, :16].T.copy()[:, :4].T, np.empty((4, 4, 3)))  # wrong shape
    with pytest.raises(ValueError, match="q"):
        model.fk(np.zeros((4, 32))[:, ::2], np.empty((4, 4, 3)))  # non-contiguous
    with pytest.raises(ValueError, match="out"):
        model.fk(np.zeros((4, 16)), np.empty((5, 4, 3)))
    with pytest.raises(ValueError, match="reach_error_out"):
        model.ik(np.zeros((4, 4, 3)), np.empty((4, 16)), np.empty((4, 3)))
    with pytest.raises(ValueError, match="q_out"):
        model.ik(np.zeros((4, 4, 3)), np.empty((4, 16), dtype=np.float32), np.empty((4, 4)))
    with pytest.raises(ValueError, match="out\\[0\\]"):
        HandKinematics(model).ik(np.zeros((4, 4, 3)), out=(np.empty((4, 15)), np.empty((4, 4))))


def test_constructor_bad_input():
    a = _core.HandModel.compiled_default().description_arrays()
    args = [a[k] for k in ("base_pose", "joint_pos", "joint_axis", "q_min", "q_max", "tip", "T_hand_to_flange")]
    _core.HandModel(*args)
    bad = list(args)
    bad[0] = a["base_pose"][:3].copy()
    with pytest.raises(ValueError, match="base_pose"):
        _core.HandModel(*bad)
    bad = list(args)
    bad[3] = np.full(16, np.nan)
    with pytest.raises(ValueError, match="q_min"):
        _core.HandModel(*bad)
    bad = list(args)
    axis = a["joint_axis"].copy()
    axis[1] = [1.0, 0.0, 0.0]  # thj1 about x: not the structure the analytic IK solves
    bad[2] = axis
    with pytest.raises(ValueError, match="thumb"):
        _core.HandModel(*bad)
    bad = list(args)
    lo = a["q_min"].copy()
    lo[5] = a["q_max"][5]
    bad[3] = lo
    with pytest.raises(ValueError, match="q_min must be < q_max"):
        _core.HandModel(*bad)
