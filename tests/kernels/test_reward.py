"""Teacher reward: parity with the NumPy reference, reward properties, latch semantics, bad-input errors."""
import dataclasses

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from dsr import _core
from dsr.kernels import TERM_NAMES, RewardParams, TeacherReward
from dsr.reference import reward as ref

J = 23  # arm 7 + hand 16
R_OBJ, R_HAND, R_WRIST, R_CONTACT, P_COL, P_REG = range(6)


def random_batch(rng, n, kh=3, ka=5, nj=J):
    """Random world-frame inputs; about half the palms are within R + delta of the object centre."""
    center = rng.normal(size=(n, 3)) * 0.3
    radius = rng.uniform(0.02, 0.15, size=n)
    direction = rng.normal(size=(n, 3))
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    palm = center + direction * (radius + rng.uniform(-0.02, 0.2, size=n))[:, None]
    ref_tips = rng.normal(size=(n, 4, 3)) * 0.1
    return dict(
        object_pos=rng.normal(size=(n, 3)) * 0.3,
        object_quat_wxyz=rng.normal(size=(n, 4)),
        ref_object_pos=rng.normal(size=(n, 3)) * 0.3,
        ref_object_quat_wxyz=rng.normal(size=(n, 4)),
        fingertip_pos=ref_tips + rng.normal(size=(n, 4, 3)) * 0.03,
        ref_fingertip_pos=ref_tips,
        wrist_pos=rng.normal(size=(n, 3)) * 0.1,
        wrist_quat_wxyz=rng.normal(size=(n, 4)),
        ref_wrist_pos=rng.normal(size=(n, 3)) * 0.1,
        ref_wrist_quat_wxyz=rng.normal(size=(n, 4)),
        palm_pos=palm,
        object_center=center,
        object_radius=radius,
        contact=(rng.uniform(size=(n, 11)) > 0.5).astype(np.float64),
        hand_contact_forces=rng.normal(size=(n, kh, 3)),
        arm_contact_forces=rng.normal(size=(n, ka, 3)),
        joint_vel=rng.normal(size=(n, nj)),
    )


def perfect_batch(n=1, kh=2, ka=2, nj=J):
    """Every tracked quantity equals its reference, palm at the object centre, no contact, no force, at rest."""
    q = np.tile([1.0, 0.0, 0.0, 0.0], (n, 1))
    z3, tips = np.zeros((n, 3)), np.zeros((n, 4, 3))
    return dict(
        object_pos=z3.copy(), object_quat_wxyz=q.copy(), ref_object_pos=z3.copy(), ref_object_quat_wxyz=q.copy(),
        fingertip_pos=tips.copy(), ref_fingertip_pos=tips.copy(), wrist_pos=z3.copy(), wrist_quat_wxyz=q.copy(),
        ref_wrist_pos=z3.copy(), ref_wrist_quat_wxyz=q.copy(), palm_pos=z3.copy(), object_center=z3.copy(),
        object_radius=np.full(n, 0.05), contact=np.zeros((n, 11)), hand_contact_forces=np.zeros((n, kh, 3)),
        arm_contact_forces=np.zeros((n, ka, 3)), joint_vel=np.zeros((n, nj)),
    )


def quat_about_axis(axis, angle):
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    return np.concatenate([[np.cos(angle / 2)], np.sin(angle / 2) * axis])


# ---- parity -------------------------------------------------------------------------------------------------

@pytest.mark.parametrize("kh, ka, nj", [(3, 5, J), (0, 5, J), (3, 0, J), (0, 0, J), (2, 2, 0)])
def test_parity_with_reference(rng, kh, ka, nj):
    n = 2000
    batch = random_batch(rng, n, kh, ka, nj)
    latch_in = (rng.uniform(size=n) < 0.3).astype(np.uint8)
    params = RewardParams(w_obj=3.0, a_r_obj=1.5, delta=0.05, w_penalty=0.7)
    want_total, want_terms, want_latch = ref.teacher_reward(params, **batch, latch=latch_in)
    latch = latch_in.copy()
    total, terms, latch_out = TeacherReward(params).compute(**batch, latch=latch)
    assert latch_out is latch
    np.testing.assert_array_equal(latch, want_latch)
    assert 0 < latch.sum() < n  # both branches exercised
    np.testing.assert_allclose(terms, want_terms, atol=1e-9, rtol=0)
    np.testing.assert_allclose(total, want_total, atol=1e-9, rtol=0)


def test_parity_with_default_params_and_fresh_latch(rng):
    batch = random_batch(rng, 500)
    want_total, want_terms, want_latch = ref.teacher_reward(RewardParams(), **batch, latch=np.zeros(500, np.uint8))
    total, terms, latch = TeacherReward().compute(**batch)
    np.testing.assert_allclose(terms, want_terms, atol=1e-9, rtol=0)
    np.testing.assert_allclose(total, want_total, atol=1e-9, rtol=0)
    np.testing.assert_array_equal(latch, want_latch)


def test_out_arrays_are_filled(rng):
    batch = random_batch(rng, 10)
    out_total, out_terms = np.empty(10), np.empty((10, 6))
    total, terms, _ = TeacherReward().compute(**batch, out_total=out_total, out_terms=out_terms)
    assert total is out_total and terms is out_terms
    np.testing.assert_allclose(terms, ref.teacher_reward(RewardParams(), **batch, latch=np.zeros(10))[1], atol=1e-9)


def test_defaults_are_table_5():
    p = RewardParams()
    assert (p.w_obj, p.w_hand, p.w_wrist, p.w_contact, p.w_penalty) == (20.0, 5.0, 2.0, 1.0, 0.1)
    assert (p.a_p_obj, p.a_r_obj, p.a_p_hand, p.a_p_wrist, p.a_r_wrist, p.a_v, p.delta) == (
        40.0, 0.5, 10.0, 20.0, 2.0, 0.3, 0.10)
    core = _core.RewardParams()
    for field in dataclasses.fields(p):
        assert getattr(core, field.name) == getattr(p, field.name), field.name
    assert TERM_NAMES == ("r_obj", "r_hand", "r_wrist", "r_contact", "p_col", "p_reg")


# ---- properties ---------------------------------------------------------------------------------------------

finite = dict(allow_nan=False, allow_infinity=False)
positions = arrays(np.float64, (3,), elements=st.floats(-2, 2, **finite))
quats = arrays(np.float64, (4,), elements=st.floats(-1, 1, **finite)).filter(lambda q: np.linalg.norm(q) > 1e-3)
axes = arrays(np.float64, (3,), elements=st.floats(-1, 1, **finite)).filter(lambda v: np.linalg.norm(v) > 1e-3)


@settings(max_examples=200, deadline=None)
@given(positions, quats, positions, quats, arrays(np.float64, (4, 3), elements=st.floats(-2, 2, **finite)))
def test_perfect_tracking_is_maximal(obj_p, obj_q, wrist_p, wrist_q, tips):
    b = perfect_batch()
    b.update(object_pos=obj_p[None], ref_object_pos=obj_p[None].copy(), object_quat_wxyz=obj_q[None],
             ref_object_quat_wxyz=-obj_q[None] * 2.0,  # q and -2q are the same rotation
             wrist_pos=wrist_p[None], ref_wrist_pos=wrist_p[None].copy(), wrist_quat_wxyz=wrist_q[None],
             ref_wrist_quat_wxyz=wrist_q[None].copy(), fingertip_pos=tips[None], ref_fingertip_pos=tips[None].copy(),
             palm_pos=obj_p[None], object_center=obj_p[None].copy())
    _, terms, latch = TeacherReward().compute(**b)
    assert latch[0] == 1
    assert terms[0, R_HAND] == pytest.approx(1.0, abs=1e-12)
    assert terms[0, R_WRIST] == pytest.approx(2.0, abs=1e-7)
    assert terms[0, R_OBJ] == pytest.approx(2.0, abs=1e-7)


def _isolated_exp_terms(d_small, d_large, angle_small, angle_large, axis, direction):
    """Each exponential term at a small and a large error, the other errors zero (so each is term - 1 or term)."""
    direction = direction / np.linalg.norm(direction)
    out = []
    for d, angle in ((d_small, angle_small), (d_large, angle_large)):
        # Position errors only.
        b = perfect_batch()
        b["object_pos"] = d * direction[None]
        b["wrist_pos"] = d * direction[None]
        b["fingertip_pos"] = np.tile(d * direction, (1, 4, 1))
        _, t_pos, _ = TeacherReward().compute(**b)
        # Rotation errors only.
        b = perfect_batch()
        q = quat_about_axis(axis, angle)[None]
        b["object_quat_wxyz"] = q
        b["wrist_quat_wxyz"] = q.copy()
        _, t_rot, _ = TeacherReward().compute(**b)
        out.append(np.array([t_pos[0, R_OBJ] - 1.0, t_pos[0, R_HAND], t_pos[0, R_WRIST] - 1.0,
                             t_rot[0, R_OBJ] - 1.0, t_rot[0, R_WRIST] - 1.0]))
    return out


@settings(max_examples=150, deadline=None)
@given(st.floats(0, 0.3), st.floats(0, 0.3), st.floats(0, np.pi), st.floats(0, np.pi), axes, axes)
def test_exp_terms_in_unit_interval_and_decreasing(d0, d1, a0, a1, axis, direction):
    d_small, d_large = sorted((d0, d1))
    a_small, a_large = sorted((a0, a1))
    near, far = _isolated_exp_terms(d_small, d_large, a_small, a_large, axis, direction)
    for values in (near, far):
        assert np.all(values > 0.0) and np.all(values <= 1.0 + 1e-15)
    assert np.all(far <= near + 1e-12)
    p = RewardParams()
    if d_large - d_small > 1e-3:
        assert np.all(far[:3] < near[:3])
    if a_large - a_small > 1e-3:
        assert np.all(far[3:] < near[3:])
    # The values themselves: exp(-a d) with d the position error / mean tip error / geodesic angle.
    np.testing.assert_allclose(far, [np.exp(-p.a_p_obj * d_large), np.exp(-p.a_p_hand * d_large),
                                     np.exp(-p.a_p_wrist * d_large), np.exp(-p.a_r_obj * a_large),
                                     np.exp(-p.a_r_wrist * a_large)], atol=1e-7)


@settings(max_examples=100, deadline=None)
@given(arrays(np.float64, (4,), elements=st.floats(0, 0.5)), axes)
def test_hand_distance_is_the_mean_tip_distance(tip_errors, direction):
    b = perfect_batch()
    b["fingertip_pos"] = (tip_errors[:, None] * direction / np.linalg.norm(direction))[None]
    _, terms, _ = TeacherReward().compute(**b)
    assert terms[0, R_HAND] == pytest.approx(np.exp(-RewardParams().a_p_hand * tip_errors.mean()), rel=1e-9)


@settings(max_examples=150, deadline=None)
@given(st.lists(st.floats(0.0, 0.6), min_size=1, max_size=12), st.floats(0.0, 0.2), axes)
def test_object_term_latches_across_calls(palm_distances, radius, direction):
    """Off until the palm first comes within R + delta, then on for the rest of the episode; reset by the caller."""
    p = RewardParams()
    kernel = TeacherReward(p)
    direction = direction / np.linalg.norm(direction)
    b = perfect_batch()
    b["object_radius"] = np.array([radius])
    latch = np.zeros(1, np.uint8)
    reached = False
    for distance in palm_distances:
        b["palm_pos"] = (distance * direction)[None]
        _, terms, _ = kernel.compute(**b, latch=latch)
        reached = reached or np.linalg.norm(distance * direction) <= radius + p.delta
        assert latch[0] == int(reached)
        assert terms[0, R_OBJ] == (pytest.approx(2.0) if reached else 0.0)
    latch[:] = 0  # episode start
    b["palm_pos"] = np.array([[10.0, 0.0, 0.0]])
    _, terms, _ = kernel.compute(**b, latch=latch)
    assert latch[0] == 0 and terms[0, R_OBJ] == 0.0


@settings(max_examples=150, deadline=None)
@given(st.integers(0, 4), st.integers(0, 4), st.integers(0, 30), st.data())
def test_penalties_are_non_positive(kh, ka, nj, data):
    b = perfect_batch(kh=kh, ka=ka, nj=nj)
    b["hand_contact_forces"] = data.draw(arrays(np.float64, (1, kh, 3), elements=st.floats(-1e3, 1e3)))
    b["arm_contact_forces"] = data.draw(arrays(np.float64, (1, ka, 3), elements=st.floats(-1e3, 1e3)))
    b["joint_vel"] = data.draw(arrays(np.float64, (1, nj), elements=st.floats(-1e2, 1e2)))
    _, terms, _ = TeacherReward().compute(**b)
    assert terms[0, P_COL] <= 0.0 and terms[0, P_REG] <= 0.0
    want_col = -(np.linalg.norm(b["hand_contact_forces"], axis=-1).sum() + np.linalg.norm(b["arm_contact_forces"], axis=-1).sum())
    assert terms[0, P_COL] == pytest.approx(want_col, rel=1e-12, abs=1e-12)
    assert terms[0, P_REG] == pytest.approx(-0.3 * np.linalg.norm(b["joint_vel"]), rel=1e-12, abs=1e-12)


@settings(max_examples=200, deadline=None)
@given(arrays(np.float64, (5, 11), elements=st.sampled_from([0.0, 0.49, 0.5, 0.5000001, 1.0]) | st.floats(0, 1)))
def test_contact_count_is_the_number_above_one_half(contact):
    b = perfect_batch(n=5)
    b["contact"] = contact
    _, terms, _ = TeacherReward().compute(**b)
    np.testing.assert_array_equal(terms[:, R_CONTACT], np.sum(contact > 0.5, axis=1))


param_values = st.floats(0, 50, **finite)


@settings(max_examples=100, deadline=None)
@given(st.tuples(*[param_values] * 12), st.integers(0, 2**32 - 1))
def test_total_is_the_weighted_sum_of_the_terms(values, seed):
    p = RewardParams(*values)
    b = random_batch(np.random.default_rng(seed), 16)
    total, terms, _ = TeacherReward(p).compute(**b)
    want = (p.w_obj * terms[:, R_OBJ] + p.w_hand * terms[:, R_HAND] + p.w_wrist * terms[:, R_WRIST]
            + p.w_contact * terms[:, R_CONTACT] + p.w_penalty * (terms[:, P_COL] + terms[:, P_REG]))
    np.testing.assert_allclose(total, want, rtol=1e-12, atol=1e-12)
    assert np.all((terms[:, R_OBJ] >= 0) & (terms[:, R_OBJ] <= 2) & (terms[:, R_HAND] > 0) & (terms[:, R_HAND] <= 1))


# ---- bad input ----------------------------------------------------------------------------------------------

ARG_NAMES = list(perfect_batch().keys())


def core_call(batch, latch=None, total=None, terms=None, params=None):
    n = batch["object_pos"].shape[0]
    _core.teacher_reward(
        _core.RewardParams() if params is None else params, **batch,
        latch=np.zeros(n, np.uint8) if latch is None else latch,
        total=np.empty(n) if total is None else total, terms=np.empty((n, 6)) if terms is None else terms)


def _wrong_shape(name, x):
    if name == "object_radius":
        return x[:, None]
    if name == "joint_vel":  # J is a runtime width: only a wrong rank is wrong
        return x[..., None]
    return x[..., :1]


def _non_contiguous(x):
    return np.stack([x, x], axis=-1)[..., 0]


@pytest.mark.parametrize("name", ARG_NAMES)
@pytest.mark.parametrize("defect, match", [
    ("shape", "expected shape"), ("dtype", "expected a float64"), ("layout", "C-contiguous"),
    ("nan", "non-finite"), ("batch", "with N = 3"),
])
def test_bad_array_raises_value_error_naming_it(rng, name, defect, match):
    b = random_batch(rng, 3, kh=2, ka=2)
    x = b[name]
    if defect == "shape":
        b[name] = _wrong_shape(name, x)
    elif defect == "dtype":
        b[name] = x.astype(np.float32)
    elif defect == "layout":
        b[name] = _non_contiguous(x)
    elif defect == "nan":
        x = x.copy()
        x.reshape(-1)[-1] = np.nan
        b[name] = x
    elif defect == "batch":
        if name == "object_pos":  # N is taken from the first argument; shorten every other one instead
            b = {k: (v if k == name else v[:2]) for k, v in b.items()}
            with pytest.raises(ValueError, match=r"^object_quat_wxyz: expected shape .* with N = 3"):
                core_call(b, latch=np.zeros(3, np.uint8), total=np.empty(3), terms=np.empty((3, 6)))
            return
        b[name] = x[:2]
    with pytest.raises(ValueError, match=rf"^{name}: .*{match}"):
        core_call(b, latch=np.zeros(3, np.uint8), total=np.empty(3), terms=np.empty((3, 6)))


@pytest.mark.parametrize("name", ARG_NAMES)
def test_wrapper_rejects_wrong_shape_and_batch_size(rng, name):
    b = random_batch(rng, 4, kh=2, ka=2)
    wrong = dict(b)
    wrong[name] = _wrong_shape(name, b[name])
    with pytest.raises(ValueError, match=rf"^{name}: expected shape"):
        TeacherReward().compute(**wrong)
    if name != "object_pos":
        wrong = dict(b)
        wrong[name] = b[name][:3]
        with pytest.raises(ValueError, match=rf"^{name}: expected batch size N = 4"):
            TeacherReward().compute(**wrong)
    wrong = dict(b)
    wrong[name] = b[name].astype(str)
    with pytest.raises(ValueError, match=rf"^{name}: expected a real numeric"):
        TeacherReward().compute(**wrong)


def test_wrapper_passes_nan_to_the_checked_core(rng):
    b = random_batch(rng, 4)
    b["joint_vel"][2, 5] = np.nan
    with pytest.raises(ValueError, match=r"^joint_vel: contains a non-finite"):
        TeacherReward().compute(**b)


@pytest.mark.parametrize("call, match", [
    (lambda b: core_call(b, latch=np.zeros(3, np.int32)), r"^latch: expected an array of dtype uint8"),
    (lambda b: core_call(b, latch=np.zeros(2, np.uint8)), r"^latch: expected shape"),
    (lambda b: core_call(b, latch=np.zeros(6, np.uint8)[::2]), r"^latch: expected a C-contiguous"),
    (lambda b: core_call(b, total=np.empty(4)), r"^total: expected shape \(N,\) with N = 3"),
    (lambda b: core_call(b, terms=np.empty((3, 5))), r"^terms: expected shape \(N, 6\)"),
    (lambda b: core_call(b, terms=np.empty((3, 6), np.float32)), r"^terms: expected a float64"),
    (lambda b: core_call({**b, "wrist_quat_wxyz": np.zeros((3, 4))}), r"^wrist_quat_wxyz: zero-norm quaternion at row 0"),
    (lambda b: core_call({**b, "object_radius": np.array([0.1, -0.1, 0.1])}), r"^object_radius: must be non-neg"),
    (lambda b: core_call({**b, "hand_contact_forces": np.zeros((3, 6))}), r"^hand_contact_forces: expected shape \(N, Kh, 3\)"),
    (lambda b: core_call({**b, "joint_vel": np.zeros(3)}), r"^joint_vel: expected shape \(N, J\)"),
    (lambda b: TeacherReward().compute(**b, latch=np.zeros(3, bool)), r"^latch: expected a writable C-contiguous uint8"),
    (lambda b: TeacherReward().compute(**b, latch=[0, 0, 0]), r"^latch: expected a writable"),
    (lambda b: TeacherReward().compute(**b, out_terms=np.empty((3, 7))), r"^out_terms: expected a writable"),
])
def test_bad_outputs_and_special_inputs_raise_value_error(rng, call, match):
    with pytest.raises(ValueError, match=match):
        call(random_batch(rng, 3))


def test_aliasing_output_is_rejected(rng):
    b = random_batch(rng, 3)
    with pytest.raises(ValueError, match="^total: output must not share memory with input object_pos"):
        core_call(b, total=b["object_pos"].reshape(-1)[:3])  # a view into object_pos


@pytest.mark.parametrize("field", [f.name for f in dataclasses.fields(RewardParams)])
@pytest.mark.parametrize("value", [-0.1, float("nan"), float("inf")])
def test_bad_params_raise_value_error_naming_the_field(field, value):
    with pytest.raises(ValueError, match=rf"RewardParams\.{field}: must be finite and non-negative"):
        RewardParams(**{field: value})
    with pytest.raises(ValueError, match=rf"RewardParams\.{field}: must be finite and non-negative"):
        _core.RewardParams(**{field: value})


def test_params_are_validated_types():
    with pytest.raises(ValueError, match=r"RewardParams\.w_obj: expected a real number"):
        RewardParams(w_obj="high")
    with pytest.raises(ValueError, match="params: expected a dsr.kernels.RewardParams"):
        TeacherReward(params={"w_obj": 1.0})
