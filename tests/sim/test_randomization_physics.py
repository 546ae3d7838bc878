"""Each Table 9 term changes the physics it names (dsr.sim.randomization.DomainRandomizer).

For every term the randomizer samples, one instance is randomized through the randomizer itself, with every range
pinned to its nominal value except that term, pinned to the low and then to the high end of its Table 9 range. A
short deterministic probe that the term should move (the object's weight on the desk, a slide, a drop's rebound,
a joint's step response, ...) must move the expected way by far more than numerical noise. Every case runs under
both contact rules (``randomization.contact_combine``). A term that does nothing under a rule is a strict xfail
naming the cause, so that the table "Which Table 9 term acts on what" in docs/sim_env.md stays true: a fix that
makes such a term act turns its xfail into a failure until the table and the mark are updated.

The randomizer has no observation-noise term (neither has Table 9): an observation is a deterministic function of
the simulated state, so there is nothing to probe across seeds.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import mujoco
import numpy as np
import pytest

from dsr.evaluation.sensitivity import randomize_only
from dsr.sim.backend import RolloutBackend
from dsr.sim.config import CONTACT_COMBINE_RULES, PARAM_NAMES, RandomizationConfig, load_sim_config
from dsr.sim.layout import SceneLayout
from dsr.sim.randomization import DomainRandomizer
from tests.sim.test_sim_env import drop_rebound, scene


@pytest.fixture(autouse=True)
def _in_tmp_dir(tmp_path, monkeypatch):
    """MuJoCo appends any warning to MUJOCO_LOG.TXT in the working directory."""
    monkeypatch.chdir(tmp_path)


# ------------------------------------------------------------------------------------------ the randomizer
def nominal_values(task: str) -> dict:
    """name -> the randomizer's nominal value of every Table 9 term in the task's scene (the COM offset's per-axis
    value), as ``dsr.evaluation.sensitivity.nominal_parameters`` reads it from a checkpoint."""
    model, index = scene(task)
    nominal = DomainRandomizer(RandomizationConfig(), model, SceneLayout.from_index(model, index), 1).nominal
    return {k: float(np.mean(v)) for k, v in nominal.items()}


def randomized_instance(task: str, rule: str, term: str, value: float,
                        extra: dict | None = None) -> tuple[mujoco.MjModel, SceneLayout]:
    """The model of one instance randomized by DomainRandomizer.randomize with ``term`` pinned to ``value`` (all
    three axes for the COM offset) and every other range pinned to its nominal value, under contact rule
    ``rule`` (``extra``: further randomization keys, e.g. other pinned terms); and the scene's layout. The config
    goes through load_sim_config's checks, as a YAML profile would."""
    model, index = scene(task)
    ranges = {**randomize_only((), nominal_values(task)), term: [value, value], "contact_combine": rule,
              **(extra or {})}
    cfg = load_sim_config(task=task, num_envs=1, randomization=ranges)
    layout = SceneLayout.from_index(model, index)
    backend = RolloutBackend(model, 1, nthread=0)
    DomainRandomizer(cfg.randomization, model, layout, 1).randomize(backend, np.array([0]), np.random.default_rng(0))
    instance = backend.instance_model(0)
    backend.close()
    return instance, layout


# ------------------------------------------------------------------------------------------------ probes
def at_home(m: mujoco.MjModel) -> mujoco.MjData:
    """Data at the scene's keyframe: the robot at home with its servo targets there, the object at rest on the
    desk (the keyframe's ctrl is the home pose)."""
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, 0)
    mujoco.mj_forward(m, d)
    return d


def advance(m: mujoco.MjModel, d: mujoco.MjData, seconds: float) -> None:
    for _ in range(int(round(seconds / m.opt.timestep))):
        mujoco.mj_step(m, d)


def geom(m: mujoco.MjModel, name: str) -> int:
    return mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, name)


def joint_qpos(m: mujoco.MjModel, name: str) -> int:
    return int(m.jnt_qposadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, name)])


def object_desk_contacts(m, d, lay) -> list:
    """(normal force [N], world position (3,)) of every object-desk contact."""
    obj, desk = set(lay.object_geom_ids.tolist()), set(lay.desk_geom_ids.tolist())
    f6, out = np.zeros(6), []
    for i, c in enumerate(d.contact[:d.ncon]):
        pair = {int(c.geom1), int(c.geom2)}
        if pair & obj and pair & desk:
            mujoco.mj_contactForce(m, d, i, f6)
            out.append((float(f6[0]), c.pos.copy()))
    return out


def settled_on_desk(m: mujoco.MjModel) -> mujoco.MjData:
    """The keyframe's object left on the desk for 0.5 s (the robot holds its home pose above it)."""
    d = at_home(m)
    advance(m, d, 0.5)
    return d


def desk_weight(m, lay) -> float:
    """Sum of the object-desk normal forces of the settled object [N]: its weight m |g|."""
    return sum(f for f, _ in object_desk_contacts(m, settled_on_desk(m), lay))


def desk_centre_of_pressure_x(m, lay) -> float:
    """x of the settled object's centre of pressure on the desk relative to its body origin [m]: the static torque
    balance puts it under the centre of mass."""
    d = settled_on_desk(m)
    contacts = object_desk_contacts(m, d, lay)
    cop = sum(f * p for f, p in contacts) / sum(f for f, _ in contacts)
    return float(cop[0] - d.xpos[lay.object_body_id][0])


def rest_height(m, lay) -> float:
    """z of the settled object's body origin [m] (the book: its half thickness)."""
    return float(settled_on_desk(m).xpos[lay.object_body_id][2])


def desk_slide(m, lay, speed: float = 0.5) -> float:
    """Distance the object slides on the desk in 0.4 s after a push to ``speed`` [m/s] along -y (away from the
    book scene's partition): v^2 / (2 mu g) once it stops."""
    d = at_home(m)
    pos, vel = lay.object_qpos_adr[:2], lay.object_qvel_adr
    d.qvel[vel[1]] = -speed
    start = d.qpos[pos].copy()
    advance(m, d, 0.4)
    return float(np.linalg.norm(d.qpos[pos] - start))


def desk_drop_rebound(m, lay) -> float:
    """Rebound coefficient of the object dropped 15 cm onto the table (tests.test_sim_env.drop_rebound)."""
    return drop_rebound(m, lay.object_qpos_adr)


def bowl_at_palm_back(m, lay, gap: float) -> tuple[mujoco.MjData, np.ndarray]:
    """Data at home with the bowl's flat base facing the back of the palm (the palm box's -x face; the fingers are
    on its +x side) from ``gap`` [m], and the face's inward normal (world, (3,)). Bowl scene only."""
    d = at_home(m)
    palm = geom(m, "palm_col")
    normal = d.geom_xmat[palm].reshape(3, 3)[:, 0].copy()  # the palm box's x axis: from its back into the palm
    base = int(lay.object_geom_ids[0])  # the bowl's base disk (a cylinder along the body z)
    depth = m.geom_size[base, 1] - m.geom_pos[base, 2]  # body origin to the base's underside
    a = lay.object_qpos_adr
    d.qpos[a[:3]] = d.geom_xpos[palm] - normal * (m.geom_size[palm, 0] + depth + gap)
    d.qpos[a[3:]] = [np.cos(-np.pi / 4), 0.0, np.sin(-np.pi / 4), 0.0]  # body -z (the base) along world +x
    mujoco.mj_forward(m, d)
    return d, normal


def palm_slip(m, lay, push: float = 4.0) -> float:
    """How far the bowl, pressed onto the back of the palm by ``push`` [N] through its centre, slides down the
    palm between 0.1 s (contact established) and 0.3 s [m]: it holds when mu push > m g (0.25 kg: mu > 0.61)."""
    d, normal = bowl_at_palm_back(m, lay, gap=0.0005)
    d.xfrc_applied[lay.object_body_id, :3] = normal * push
    palm, body = geom(m, "palm_col"), lay.object_body_id
    advance(m, d, 0.1)
    z0 = d.xpos[body][2] - d.geom_xpos[palm][2]
    advance(m, d, 0.2)
    return float(z0 - (d.xpos[body][2] - d.geom_xpos[palm][2]))


def palm_rebound(m, lay, speed: float = 0.5) -> float:
    """Rebound coefficient of the bowl thrown at ``speed`` [m/s] against the back of the palm: its speed away
    from the palm after the impact over its speed before (the servoed arm's recoil adds its own part)."""
    d, normal = bowl_at_palm_back(m, lay, gap=0.01)
    vel = lay.object_qvel_adr[:3]
    d.qvel[vel] = normal * speed
    along = []
    for _ in range(30):
        mujoco.mj_step(m, d)
        along.append(float(d.qvel[vel] @ normal))
    return -min(along) / speed


def arm_lag(m, lay, step: float = -0.1, seconds: float = 0.1) -> float:
    """Tracking error [rad] of the shoulder (joint2; the joint that moves the most mass) ``seconds`` after its
    servo target steps by ``step`` (upward); the arm is gravity-compensated, so only its inertia and the servo's
    gains shape the response."""
    d = at_home(m)
    j = joint_qpos(m, "joint2")
    target = d.qpos[j] + step
    d.ctrl[j] = target  # actuator i drives joint i (SceneIndex.actuator_ids: the robot's 23 joints in order)
    advance(m, d, seconds)
    return float(abs(target - d.qpos[j]))


def hand_step(m, seconds: float = 0.5, step: float = 0.3) -> np.ndarray:
    """Positions of the index finger's flexion joint (ffj1) every physics step for ``seconds`` after its servo
    target steps by ``step`` [rad], relative to the start (the finger flexes into free space)."""
    d = at_home(m)
    j = joint_qpos(m, "ffj1")
    q0 = d.qpos[j]
    d.ctrl[j] = q0 + step
    out = []
    for _ in range(int(round(seconds / m.opt.timestep))):
        mujoco.mj_step(m, d)
        out.append(d.qpos[j] - q0)
    return np.asarray(out)


def hand_overshoot(m, lay, step: float = 0.3) -> float:
    """How far the finger's step response passes its target [rad] (damping takes it away)."""
    return float(hand_step(m, step=step).max() - step)


def hand_rise(m, lay) -> float:
    """The finger's travel in the first 25 ms of its step response [rad] (more inertia: less)."""
    return float(hand_step(m, seconds=0.025)[-1])


def hand_dead_band(m, lay, step: float = 0.3) -> float:
    """The finger's distance from its target 0.5 s after the step [rad]: dry joint friction stalls it short."""
    return float(abs(step - hand_step(m, step=step)[-1]))


def finger_stop(m, lay, torque: float = 0.5) -> float:
    """Where the finger's flexion joint stops [rad] when its servo targets the top of its control range and
    ``torque`` [N m] more pushes it on: at the joint's upper limit."""
    d = at_home(m)
    j = joint_qpos(m, "ffj1")
    d.ctrl[j] = m.actuator_ctrlrange[j, 1]
    d.qfrc_applied[j] = torque  # dof j: the hand's joints are hinges, qpos and qvel addresses coincide
    advance(m, d, 0.5)
    return float(d.qpos[j])


# ----------------------------------------------------------------------------------------- the Table 9 terms
#: why a term does nothing under a contact rule (MuJoCo's combination of a contact's two geoms)
LARGER_FRICTION = ("MuJoCo gives a contact the larger friction of its two geoms: the desk's nominal 0.8 and the "
                   "hand's 1.0 lie above the whole object range [0.2, 0.6]")
ONE_COULOMB = "MuJoCo has one Coulomb coefficient: the dynamic friction is sampled and observed, never applied"
MORE_DAMPED = ("MuJoCo gives a contact the elementwise smaller direct solref of its two geoms, the more damped "
               "side: the other side's nominal e = 0 wins")
ZERO_FRICTIONLOSS = "the robot's nominal dof_frictionloss is 0, and a scale of 0 is 0"
HAND_DAMPED = ("restitution_contacts: object_desk (the default) keeps the hand's contacts at the nominal damping; "
               "with 'all' the robot's restitution acts (test_restitution_on_the_object_desk_contacts_only...)")


@dataclass(frozen=True)
class Term:
    """A Table 9 term and its probe: ``probe(model, layout)`` at the low and the high end of the term's range
    must differ by at least ``min_effect`` in the direction ``sign`` (+1: high > low); ``fails`` maps a contact
    rule to the reason the term does nothing under it."""

    name: str
    task: str
    probe: Callable
    sign: int
    min_effect: float
    fails: dict = field(default_factory=dict)


TERMS = (
    Term("robot_mass_scale", "book", arm_lag, +1, 0.004),
    Term("robot_static_friction", "bowl", palm_slip, -1, 0.02),
    Term("robot_dynamic_friction", "bowl", palm_slip, -1, 0.02, {r: ONE_COULOMB for r in CONTACT_COMBINE_RULES}),
    Term("robot_restitution", "bowl", palm_rebound, +1, 0.05, {r: HAND_DAMPED for r in CONTACT_COMBINE_RULES}),
    Term("joint_stiffness_scale", "book", arm_lag, -1, 0.02),
    Term("joint_damping_scale", "book", hand_overshoot, -1, 0.02),
    Term("joint_limit_scale", "book", finger_stop, +1, 0.04),
    Term("joint_friction_scale", "book", hand_dead_band, +1, 1e-3,
         {r: ZERO_FRICTIONLOSS for r in CONTACT_COMBINE_RULES}),
    Term("armature_scale", "book", hand_rise, -1, 0.005),
    Term("object_mass", "book", desk_weight, +1, 4.0),
    Term("object_static_friction", "book", desk_slide, -1, 0.003, {"mujoco": LARGER_FRICTION}),
    Term("object_dynamic_friction", "book", desk_slide, -1, 0.003, {r: ONE_COULOMB for r in CONTACT_COMBINE_RULES}),
    Term("object_restitution", "bowl", desk_drop_rebound, +1, 0.1, {"mujoco": MORE_DAMPED}),
    Term("object_com_offset", "book", desk_centre_of_pressure_x, +1, 0.02),
    Term("object_scale", "book", rest_height, +1, 7e-4),
    Term("desk_static_friction", "book", desk_slide, -1, 0.003),
    Term("desk_dynamic_friction", "book", desk_slide, -1, 0.003, {r: ONE_COULOMB for r in CONTACT_COMBINE_RULES}),
    Term("desk_restitution", "bowl", desk_drop_rebound, +1, 0.1, {"mujoco": MORE_DAMPED}),
    Term("gravity_z_offset", "book", desk_weight, -1, 0.1),
)


def test_every_sampled_term_has_a_probe():
    assert [t.name for t in TERMS] == list(PARAM_NAMES)


def _cases() -> list:
    """(term, rule) for every term under every contact rule, the ones that do nothing marked strict xfail."""
    return [pytest.param(term, rule, id=f"{term.name}-{rule}",
                         marks=[pytest.mark.xfail(strict=True, reason=term.fails[rule])] if rule in term.fails else [])
            for term in TERMS for rule in CONTACT_COMBINE_RULES]


@pytest.mark.parametrize("term, rule", _cases())
def test_each_table9_term_changes_the_physics_it_names(term, rule):
    lo, hi = getattr(RandomizationConfig(), term.name)  # Table 9 (the config's defaults)
    low, high = (term.probe(*randomized_instance(term.task, rule, term.name, v)) for v in (lo, hi))
    assert np.isfinite([low, high]).all()
    assert term.sign * (high - low) >= term.min_effect, \
        f"{term.name} ({rule}): {term.probe.__name__} {low:.6g} at {lo}, {high:.6g} at {hi}"


@pytest.mark.parametrize("rule", CONTACT_COMBINE_RULES)
def test_the_probes_measure_the_values_the_terms_set(rule):
    """Where the physics gives the probe's value in closed form, the randomized instance shows it: the weight
    m (|g| - offset), the centre of pressure under the COM offset, the rest height scale x the book's half
    thickness, the finger stopped at the scaled limit."""
    g = 9.81
    for mass in (0.1, 1.0):
        assert desk_weight(*randomized_instance("book", rule, "object_mass", mass)) == pytest.approx(mass * g, rel=1e-3)
    for offset in (0.0, 0.5):
        weight = desk_weight(*randomized_instance("book", rule, "gravity_z_offset", offset))
        assert weight == pytest.approx(nominal_values("book")["object_mass"] * (g - offset), rel=1e-3)
    for com in (-0.02, 0.02):
        assert desk_centre_of_pressure_x(*randomized_instance("book", rule, "object_com_offset", com)) == \
            pytest.approx(com, abs=5e-4)
    model, index = scene("book")
    half = model.geom_size[index.object_geom_ids[0], 2]
    for s in (0.95, 1.05):
        assert rest_height(*randomized_instance("book", rule, "object_scale", s)) == pytest.approx(s * half, abs=2e-4)
    j = joint_qpos(model, "ffj1")
    mid, half_width = model.jnt_range[j].mean(), 0.5 * np.diff(model.jnt_range[j])[0]
    for s in (0.95, 1.05):  # the limit is a soft constraint: the joint presses a few mrad into it
        assert finger_stop(*randomized_instance("book", rule, "joint_limit_scale", s)) == \
            pytest.approx(mid + s * half_width, abs=0.01)


@pytest.mark.parametrize("rule", CONTACT_COMBINE_RULES)
def test_restitution_on_the_object_desk_contacts_only_leaves_the_hands_contacts_damped(rule):
    """restitution_contacts "object_desk": the object rebounds from the desk by the restitution as under "all",
    and the hand's contacts keep the nominal damping whatever the robot's and the object's restitution (a grasp's
    contacts stay below PhysX's bounce threshold)."""
    bouncy = {f"{side}_restitution": [0.4, 0.4] for side in ("robot", "object", "desk")}

    def probe(fn, contacts, ranges):
        return fn(*randomized_instance("bowl", rule, "object_mass", nominal_values("bowl")["object_mass"],
                                       {**ranges, "restitution_contacts": contacts}))

    nominal_palm = probe(palm_rebound, "all", {})
    assert probe(palm_rebound, "all", bouncy) - nominal_palm >= 0.05
    assert probe(palm_rebound, "object_desk", bouncy) == pytest.approx(nominal_palm, abs=1e-9)
    drop = {contacts: probe(desk_drop_rebound, contacts, bouncy) for contacts in ("all", "object_desk")}
    assert drop["object_desk"] - probe(desk_drop_rebound, "object_desk", {}) >= 0.1
    assert drop["object_desk"] == pytest.approx(drop["all"], abs=1e-9)
    with pytest.raises(ValueError, match="restitution_contacts.*object_desk"):
        load_sim_config(task="bowl", num_envs=1, randomization={"restitution_contacts": "hand"})
