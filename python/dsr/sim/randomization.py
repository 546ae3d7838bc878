"""Domain randomization (Table 9), sampled per instance at reset and written into that instance's model.

Mapping onto MuJoCo (whose contact model has one Coulomb coefficient and no restitution coefficient):
- static friction -> the sliding friction ``geom_friction[:, 0]``; the dynamic friction is sampled and reported
  (intrinsics, privileged state) but has no separate effect in MuJoCo;
- restitution e: sampled and reported; with ``restitution_via_damping: true`` mapped onto the contact's
  spring-damper through a direct (negative) ``geom_solref = (-k, -b)``: the stiffness k = 1 / timeconst^2 of the
  nominal solref is kept and only the damping is lowered, b = 2 zeta(e) sqrt(k) with the damping ratio of a
  linear spring-damper that rebounds with coefficient e, zeta = -ln e / sqrt(pi^2 + ln^2 e) (restitution_solref).
  Lowering MuJoCo's positive dampratio instead also raises the stiffness (k ~ 1 / dampratio^2), which
  destabilized grasps at this time step;
  ``restitution_contacts: object_desk`` (the default) maps it onto the object's contacts with the desk and
  partition only, the robot side kept at e = 0 so that the hand's contacts keep the nominal damping (PhysX
  applies restitution only above a bounce-threshold speed that a grasp's contacts never reach); ``all`` onto
  every contact;
- joint stiffness -> the position actuators' kp (``gainprm[0]``, ``biasprm[1]``); damping -> ``dof_damping``;
  joint friction -> ``dof_frictionloss``; armature -> ``dof_armature``; joint limits -> the range's half width
  about its middle;
- robot mass -> every robot body's mass and inertia; object mass -> the object body (inertia scaled alike);
- COM offset -> ``body_ipos`` of the object; uniform scale -> size, position and bounding radius of the object's
  primitive geoms, and the vertices of its mesh geoms (a mesh task's object; the Warp backend shares one set of
  mesh vertices among its worlds, so there a mesh keeps its size);
- gravity perturbation -> added to ``opt.gravity[2]``.

Combining a contact's two sides (``contact_combine``): MuJoCo gives a contact the larger sliding friction of its
two geoms and, for direct solrefs, their elementwise minimum (the more damped side, the smaller restitution).
With ``"mujoco"`` each class's geoms carry their own sampled values, so Table 9's object friction [0.2, 0.6] acts
only where the robot or desk side is below it, and an object restitution only where the other side rebounds
more. ``"average"`` gives the hand-object and object-desk contacts the mean of their two sides (PhysX's default
combine rule, which Table 9's ranges were written for) by writing side values that MuJoCo's own rules turn into
those means (averaged_friction_sides, averaged_solref_sides); robot-desk contacts get the larger friction and
restitution of the two pairs.
"""
from __future__ import annotations

import mujoco
import numpy as np

from dsr.sim.config import PARAM_NAMES, RandomizationConfig
from dsr.sim.layout import SceneLayout

#: Nominal contact time constant [s] when a geom's solref is already in direct (negative) form.
NOMINAL_TIMECONST = 0.02


def restitution_damping_ratio(e: np.ndarray) -> np.ndarray:
    """Damping ratio zeta of a linear spring-damper whose rebound coefficient is e in [0, 1) (zeta = 1 at e = 0)."""
    e = np.asarray(e, dtype=np.float64)
    log_e = np.log(np.clip(e, 1e-12, 1.0))
    return np.where(e <= 0.0, 1.0, -log_e / np.sqrt(np.pi**2 + log_e**2))


def restitution_solref(e, timeconst=NOMINAL_TIMECONST) -> np.ndarray:
    """Direct solref (-k, -b) (..., 2) for restitution e (broadcast with timeconst): the nominal stiffness
    k = 1 / timeconst^2 is kept and the damping lowered to b = 2 zeta(e) sqrt(k)."""
    k = 1.0 / np.asarray(timeconst, dtype=np.float64) ** 2
    b = 2.0 * restitution_damping_ratio(e) * np.sqrt(k)
    return np.stack(np.broadcast_arrays(-k, -b), axis=-1)

def averaged_friction_sides(robot, obj, desk) -> tuple:
    """Per-geom sliding frictions (robot, object, desk sides; broadcast arrays) for which MuJoCo's rule (a
    contact takes the larger friction of its two geoms) gives the hand-object contact (robot + obj) / 2 and the
    object-desk contact (obj + desk) / 2: max(a, min(a, b)) = a and max(min(a, b), b) = b."""
    hand_object, object_desk = 0.5 * (np.asarray(robot) + obj), 0.5 * (np.asarray(obj) + desk)
    return hand_object, np.minimum(hand_object, object_desk), object_desk


def averaged_solref_sides(e_robot, e_obj, e_desk, timeconst=NOMINAL_TIMECONST) -> tuple:
    """Per-geom direct solrefs (robot, object, desk sides; (..., 2) each) for which MuJoCo's rule (a contact
    of two direct solrefs takes their elementwise minimum) gives the hand-object contact restitution
    (e_robot + e_obj) / 2 and the object-desk contact (e_obj + e_desk) / 2: min(a, max(a, b)) = a and
    min(max(a, b), b) = b, elementwise."""
    hand_object = restitution_solref(0.5 * (np.asarray(e_robot) + e_obj), timeconst)
    object_desk = restitution_solref(0.5 * (np.asarray(e_obj) + e_desk), timeconst)
    return hand_object, np.maximum(hand_object, object_desk), object_desk


__all__ = ["DomainRandomizer", "restitution_solref", "restitution_damping_ratio", "averaged_friction_sides",
           "averaged_solref_sides", "PARAM_NAMES", "INTRINSIC_NAMES", "ROBOT_PARAM_NAMES",
           "intrinsics_of", "object_com_in_body", "turn_com_below_axis"]

#: The object intrinsics e (8): mass, static/dynamic friction, restitution, COM offset (3), scale.
INTRINSIC_NAMES = ("object_mass", "object_static_friction", "object_dynamic_friction", "object_restitution",
                   "object_com_offset_x", "object_com_offset_y", "object_com_offset_z", "object_scale")
#: The other parameters (13), part of the critic's privileged state.
ROBOT_PARAM_NAMES = ("robot_mass_scale", "robot_static_friction", "robot_dynamic_friction", "robot_restitution",
                     "joint_stiffness_scale", "joint_damping_scale", "joint_limit_scale", "joint_friction_scale",
                     "armature_scale", "desk_static_friction", "desk_dynamic_friction", "desk_restitution",
                     "gravity_z_offset")


def turn_com_below_axis(quat_wxyz, com, axis) -> np.ndarray:
    """(M, 4) wxyz: object orientations ``quat_wxyz`` (M, 4) each turned about the object's symmetry axis
    ``axis`` (3,) (object frame, through its origin) so that the part of its COM ``com`` (M, 3) (object frame)
    off the axis points as far down (world -z) as the axis allows: the pose in which a lying cylinder rests.

    An object symmetric about the axis looks the same after the turn; only its mass moves. An object whose axis
    is within 60 deg of vertical stands on its base (an upright bowl or can), where no turn lowers the COM by more
    than a fraction of the offset and the drawn offset keeps its direction: its orientation is kept, as it is
    where the COM lies on the axis."""
    from dsr import kernels

    q = np.asarray(quat_wxyz, dtype=np.float64).reshape(-1, 4)
    c = np.asarray(com, dtype=np.float64).reshape(-1, 3)
    a = np.asarray(axis, dtype=np.float64)
    a = a / np.linalg.norm(a)
    R = kernels.quat_to_matrix(q).reshape(-1, 3, 3)
    down = -R[:, 2, :]  # world -z in the object frame: R^T (0, 0, -1)
    perp = lambda v: v - (v @ a)[:, None] * a  # noqa: E731
    c_off, d_off = perp(c), perp(down)
    angle = np.arctan2(np.cross(c_off, d_off) @ a, np.einsum("ij,ij->i", c_off, d_off))
    still = (np.linalg.norm(c_off, axis=1) < 1e-9) | (np.linalg.norm(d_off, axis=1) < np.sin(np.deg2rad(60.0)))
    angle[still] = 0.0
    turn = kernels.axis_angle_to_matrix(angle[:, None] * a).reshape(-1, 3, 3)
    return np.asarray(kernels.matrix_to_quat(R @ turn)).reshape(-1, 4)


def object_com_in_body(nominal_ipos, scale, com_offset) -> np.ndarray:
    """The object's COM in its body frame [m]: the nominal one (3,) scaled by ``scale`` (scalar or (M, 1)), plus
    the drawn offset ((3,) or (M, 3)); what DomainRandomizer writes into body_ipos."""
    return np.asarray(nominal_ipos) * scale + com_offset


def intrinsics_of(params: dict, friction: str = "object", contact_combine: str = "mujoco") -> np.ndarray:
    """(..., 8) object intrinsics e in INTRINSIC_NAMES order from parameter values (name -> (...,) array, or
    (..., 3) for object_com_offset), e.g. ``DomainRandomizer.params`` (N instances) or ``.nominal`` (one).
    ``friction``: "object" reports the object's own frictions; "hand_contact" the hand-object contact's under
    ``contact_combine`` (RandomizationConfig.intrinsics_friction), which needs the robot's frictions too."""
    names = ("object_mass", "object_static_friction", "object_dynamic_friction", "object_restitution")
    parts = [np.asarray(params[name], dtype=np.float64) for name in names]
    if friction == "hand_contact":
        for k, side in ((1, "static"), (2, "dynamic")):
            robot = np.asarray(params[f"robot_{side}_friction"], dtype=np.float64)
            parts[k] = np.maximum(robot, parts[k]) if contact_combine == "mujoco" else 0.5 * (robot + parts[k])
    elif friction != "object":
        raise ValueError(f"intrinsics_of: friction must be 'object' or 'hand_contact', got {friction!r}")
    parts = [v[..., None] for v in parts] + [np.asarray(params["object_com_offset"], dtype=np.float64),
                                             np.asarray(params["object_scale"], dtype=np.float64)[..., None]]
    return np.concatenate(parts, axis=-1)


class DomainRandomizer:
    """Samples Table 9 parameters and applies them to per-instance models.

    ``params`` holds the current values of every instance: a dict name -> (N,) array ((N, 3) for the COM
    offset); with randomization off they are the nominal values (scales 1, the model's own frictions, ...).
    """

    def __init__(self, cfg: RandomizationConfig, model: mujoco.MjModel, layout: SceneLayout, num_envs: int):
        self._setconst_data = None
        self.cfg = cfg
        self.model = model
        self.layout = layout
        self.num_envs = int(num_envs)
        lay = layout
        robot_geoms = np.flatnonzero(np.isin(model.geom_bodyid, lay.robot_body_ids))
        self.robot_geoms, self.object_geoms, self.desk_geoms = robot_geoms, lay.object_geom_ids, lay.desk_geom_ids
        self.robot_bodies = lay.robot_body_ids
        self.nominal = self._nominal_params()
        self.strength = 1.0  #: fraction of the Table 9 range widths sampled (see ranges())
        self.params = {k: np.repeat(v[None], self.num_envs, axis=0) for k, v in self.nominal.items()}
        self._refresh()

    def object_com(self, ids) -> np.ndarray:
        """(M, 3) the COM of instances ``ids`` in the object frame [m]: the nominal one scaled, plus the drawn
        offset (as written into body_ipos)."""
        ids = np.asarray(ids, dtype=np.int64).reshape(-1)
        p, ob = self.params, self.layout.object_body_id
        return object_com_in_body(self.model.body_ipos[ob], p["object_scale"][ids, None],
                                  p["object_com_offset"][ids])

    def _refresh(self) -> None:
        p = self.params
        self._intrinsics = self.intrinsics_of(p)
        self._robot = np.stack([p[k] for k in ROBOT_PARAM_NAMES], axis=1)

    def _nominal_params(self) -> dict:
        m, lay = self.model, self.layout
        fr = lambda g: float(m.geom_friction[g, 0].mean()) if len(g) else 1.0  # noqa: E731
        rest = lambda g: 0.0  # noqa: E731  (MuJoCo's nominal contacts are critically damped: no rebound)
        return {
            "robot_mass_scale": np.array(1.0), "robot_static_friction": np.array(fr(self.robot_geoms)),
            "robot_dynamic_friction": np.array(fr(self.robot_geoms)), "robot_restitution": np.array(rest(self.robot_geoms)),
            "joint_stiffness_scale": np.array(1.0), "joint_damping_scale": np.array(1.0),
            "joint_limit_scale": np.array(1.0), "joint_friction_scale": np.array(1.0), "armature_scale": np.array(1.0),
            "object_mass": np.array(float(m.body_mass[lay.object_body_id])),
            "object_static_friction": np.array(fr(self.object_geoms)),
            "object_dynamic_friction": np.array(fr(self.object_geoms)),
            "object_restitution": np.array(rest(self.object_geoms)), "object_com_offset": np.zeros(3),
            "object_scale": np.array(1.0), "desk_static_friction": np.array(fr(self.desk_geoms)),
            "desk_dynamic_friction": np.array(fr(self.desk_geoms)), "desk_restitution": np.array(rest(self.desk_geoms)),
            "gravity_z_offset": np.array(0.0),
        }

    def sample(self, rng: np.random.Generator, count: int) -> dict:
        """Uniform samples of every Table 9 parameter for ``count`` instances (name -> (count,) or (count, 3)),
        in the ranges shrunk by ``strength`` (``ranges()``)."""
        out = {}
        for name, (lo, hi) in self.ranges().items():
            shape = (count, 3) if name == "object_com_offset" else (count,)
            out[name] = rng.uniform(lo, hi, size=shape)
        return out

    def ranges(self) -> dict:
        """name -> (lo, hi) sampled now: each Table 9 range [a, b] shrunk toward its nominal value c (clipped
        into [a, b]) to [c + s (a - c), c + s (b - c)] with s = ``strength`` in [0, 1] (1: the configured
        ranges, the default; 0: the nominal model; a curriculum raises it during training)."""
        s = float(np.clip(self.strength, 0.0, 1.0))
        out = {}
        for name in PARAM_NAMES:
            lo, hi = (np.asarray(v, dtype=np.float64) for v in getattr(self.cfg, name))
            c = np.clip(self.nominal[name], lo, hi)
            out[name] = (c + s * (lo - c), c + s * (hi - c))
        return out

    def randomize(self, backend, env_ids: np.ndarray, rng: np.random.Generator) -> None:
        """Samples (when enabled) and applies new parameters to instances env_ids of ``backend``."""
        ids = np.asarray(env_ids, dtype=np.int64).reshape(-1)
        if not self.cfg.enabled or ids.size == 0:
            return
        sampled = self.sample(rng, ids.size)
        for k, v in sampled.items():
            self.params[k][ids] = v
        for j, i in enumerate(ids):  # per reset instance (not on the stepping path)
            self._apply(backend.instance_model(int(i)), {k: v[j] for k, v in sampled.items()})
        self._refresh()

    def _apply(self, m: mujoco.MjModel, p: dict) -> None:
        nom, lay = self.model, self.layout
        rb, ob = self.robot_bodies, lay.object_body_id
        m.body_mass[rb] = nom.body_mass[rb] * p["robot_mass_scale"]
        m.body_inertia[rb] = nom.body_inertia[rb] * p["robot_mass_scale"]
        sides = ("robot", "object", "desk")
        friction = [p[f"{pre}_static_friction"] for pre in sides]
        solref = [None] * 3
        restitution = [p[f"{pre}_restitution"] for pre in sides]
        if self.cfg.restitution_contacts == "object_desk":
            # the robot side at e = 0, the most damped: both rules then give the hand-object contact the nominal
            # damping, and the object-desk contact its own restitution
            restitution[0] = np.zeros_like(np.asarray(restitution[0], dtype=np.float64))
        if self.cfg.contact_combine == "average":
            friction = averaged_friction_sides(*friction)
            tc = nom.geom_solref[self.object_geoms[:1], 0]
            timeconst = float(tc[0]) if tc.size and tc[0] > 0.0 else NOMINAL_TIMECONST
            solref = averaged_solref_sides(*restitution, timeconst)
            if self.cfg.restitution_contacts == "object_desk":
                # the mean would give the hand-object contact e_obj / 2; the robot side at e = 0 and the object
                # side at the object-desk value keep it at e = 0 under the elementwise minimum
                solref = (restitution_solref(0.0, timeconst), solref[2], solref[2])
        for geoms, e, mu, ref in zip((self.robot_geoms, self.object_geoms, self.desk_geoms), restitution, friction,
                                     solref):
            if len(geoms):
                m.geom_friction[geoms, 0] = mu
                if self.cfg.restitution_via_damping:
                    if ref is None:
                        tc = nom.geom_solref[geoms, 0]
                        ref = restitution_solref(e, np.where(tc > 0.0, tc, NOMINAL_TIMECONST))
                    m.geom_solref[geoms] = ref
        act = lay.actuator_ids
        m.actuator_gainprm[act, 0] = nom.actuator_gainprm[act, 0] * p["joint_stiffness_scale"]
        m.actuator_biasprm[act, 1] = nom.actuator_biasprm[act, 1] * p["joint_stiffness_scale"]
        dofs, jnts = lay.robot_dof_ids, lay.robot_joint_ids
        m.dof_damping[dofs] = nom.dof_damping[dofs] * p["joint_damping_scale"]
        m.dof_frictionloss[dofs] = nom.dof_frictionloss[dofs] * p["joint_friction_scale"]
        m.dof_armature[dofs] = nom.dof_armature[dofs] * p["armature_scale"]
        mid = nom.jnt_range[jnts].mean(axis=1)
        half = 0.5 * (nom.jnt_range[jnts, 1] - nom.jnt_range[jnts, 0]) * p["joint_limit_scale"]
        m.jnt_range[jnts, 0], m.jnt_range[jnts, 1] = mid - half, mid + half
        scale = p["object_scale"]
        mass_ratio = p["object_mass"] / max(nom.body_mass[ob], 1e-12)
        m.body_mass[ob] = p["object_mass"]
        m.body_inertia[ob] = nom.body_inertia[ob] * mass_ratio * scale ** 2
        m.body_ipos[ob] = object_com_in_body(nom.body_ipos[ob], scale, p["object_com_offset"])
        # the compiler marked the object's inertial frame as its body frame (body_sameframe) and MuJoCo then skips
        # body_ipos: clear the flags, or the CoM offset has no effect (found by the Warp backend's parity test)
        m.body_sameframe[ob] = 0
        m.body_simple[ob] = 0
        og = self.object_geoms
        prim = og[nom.geom_type[og] != mujoco.mjtGeom.mjGEOM_MESH]
        m.geom_size[prim] = nom.geom_size[prim] * scale
        m.geom_pos[og] = nom.geom_pos[og] * scale
        m.geom_rbound[og] = nom.geom_rbound[og] * scale
        m.geom_aabb[og] = nom.geom_aabb[og] * scale  # the broadphase boxes (centre, half sizes) in the geom frame
        for g in og[nom.geom_type[og] == mujoco.mjtGeom.mjGEOM_MESH]:
            # a mesh object: its vertices (drawn, and their hull collides) scale about the mesh's own centre, which
            # sits at the scaled geom_pos, so the whole object scales about its frame origin
            mesh = nom.geom_dataid[g]
            a, n = nom.mesh_vertadr[mesh], nom.mesh_vertnum[mesh]
            m.mesh_vert[a:a + n] = nom.mesh_vert[a:a + n] * scale
        m.opt.gravity[2] = nom.opt.gravity[2] + p["gravity_z_offset"]
        # the constraint solver's impedance uses the compile-time inverse weights (body/dof_invweight0): with new
        # masses and inertias they must be recomputed, or contacts on a heavier/lighter object are mis-scaled and
        # blow up (seen: 10 of 16 bowl episodes diverged with the object mass randomized)
        if self._setconst_data is None:  # scratch data: every instance model has the nominal model's sizes
            self._setconst_data = mujoco.MjData(nom)
        mujoco.mj_setConst(m, self._setconst_data)

    def intrinsics_of(self, params: dict) -> np.ndarray:
        """(..., 8) e of parameter values (e.g. ``nominal``) as this randomizer reports it (intrinsics_of with
        the config's ``intrinsics_friction`` and ``contact_combine``)."""
        return intrinsics_of(params, self.cfg.intrinsics_friction, self.cfg.contact_combine)

    def intrinsics(self) -> np.ndarray:
        """(N, 8) object intrinsics e in INTRINSIC_NAMES order (a cached array: do not write)."""
        return self._intrinsics

    def robot_params(self) -> np.ndarray:
        """(N, 13) in ROBOT_PARAM_NAMES order (a cached array: do not write)."""
        return self._robot
