"""
DexSynRefine C++ core: batched rotation, residual, interpolation, kinematics and reward kernels.
"""
from __future__ import annotations
import numpy
import numpy.typing
import typing
__all__: list[str] = ['ArmIkSettings', 'ArmModel', 'BatchedKinematics', 'HandModel', 'RESIDUAL_DIM', 'REWARD_CONTACT_THRESHOLD', 'REWARD_TERM_COUNT', 'ResidualIntegrator', 'ResidualParams', 'RewardParams', 'RotationComposition', 'SafetyFilterModel', 'SafetyFilterState', 'axis_angle_to_matrix', 'geodesic_angle', 'matrix_to_axis_angle', 'matrix_to_quat', 'matrix_to_rot6d', 'quat_slerp', 'quat_to_matrix', 'quintic_positions', 'quintic_rotations', 'rot6d_to_matrix', 'safety_filter_step', 'teacher_reward']
class RotationComposition:
    """
    How the wrist rotation residual dr composes with the reference R_ref.
    
    Members:
    
      WORLD : R = exp(dr) R_ref (dr in the world frame)
    
      LOCAL : R = R_ref exp(dr) (dr in the reference wrist frame)
    """
    LOCAL: typing.ClassVar[RotationComposition]
    WORLD: typing.ClassVar[RotationComposition]
    __members__: typing.ClassVar[dict[str, RotationComposition]]
    @typing.overload
    def __eq__(self, other: RotationComposition) -> bool:
        ...
    @typing.overload
    def __eq__(self, other: typing.Any) -> bool:
        ...
    def __getstate__(self) -> int:
        ...
    def __hash__(self) -> int:
        ...
    def __index__(self) -> int:
        ...
    def __init__(self, value: typing.SupportsInt | typing.SupportsIndex) -> None:
        ...
    def __int__(self) -> int:
        ...
    @typing.overload
    def __ne__(self, other: RotationComposition) -> bool:
        ...
    @typing.overload
    def __ne__(self, other: typing.Any) -> bool:
        ...
    def __repr__(self) -> str:
        ...
    def __setstate__(self, state: typing.SupportsInt | typing.SupportsIndex) -> None:
        ...
    def __str__(self) -> str:
        ...
    @property
    def name(self) -> str:
        ...
    @property
    def value(self) -> int:
        ...
class ResidualParams:
    """
    Constant residual integration parameters; defaults are the paper's (Table 6). scale, lower and upper are (18,) arrays in the residual layout.
    """
    rotation_composition: RotationComposition
    def __init__(self) -> None:
        ...
    def validate(self) -> None:
        """
        Raises ValueError naming the offending field.
        """
    @property
    def action_clip(self) -> float:
        """
        raw action clamp; <= 0 disables it
        """
    @action_clip.setter
    def action_clip(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None:
        ...
    @property
    def alpha(self) -> float:
        """
        EMA coefficient, 0 < alpha <= 1
        """
    @alpha.setter
    def alpha(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None:
        ...
    @property
    def dt(self) -> float:
        """
        policy time step, s
        """
    @dt.setter
    def dt(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None:
        ...
    @property
    def lower(self) -> numpy.typing.NDArray[numpy.float64]:
        ...
    @lower.setter
    def lower(self, arg1: typing.Any) -> None:
        ...
    @property
    def scale(self) -> numpy.typing.NDArray[numpy.float64]:
        ...
    @scale.setter
    def scale(self, arg1: typing.Any) -> None:
        ...
    @property
    def upper(self) -> numpy.typing.NDArray[numpy.float64]:
        ...
    @upper.setter
    def upper(self, arg1: typing.Any) -> None:
        ...
class ResidualIntegrator:
    """
    Batched residual integrator with const params; the caller owns the state.
    """
    @staticmethod
    def reset(u_filtered: numpy.ndarray, delta: numpy.ndarray, env_ids: numpy.ndarray) -> None:
        """
        Zeroes the rows env_ids (int64, in [0, N)) of u_filtered and delta (N, 18).
        """
    def __init__(self, params: ResidualParams) -> None:
        ...
    def apply(self, wrist_pos_ref: numpy.ndarray, wrist_quat_ref: numpy.ndarray, fingertips_ref: numpy.ndarray, delta: numpy.ndarray, wrist_pos: numpy.ndarray, wrist_quat: numpy.ndarray, fingertips: numpy.ndarray) -> None:
        """
        wrist_pos_ref (N, 3) world, wrist_quat_ref (N, 4) wxyz, fingertips_ref (N, 12) wrist frame, delta (N, 18) -> wrist_pos (N, 3), wrist_quat (N, 4) w >= 0, fingertips (N, 12).
        """
    def step(self, u: numpy.ndarray, u_filtered: numpy.ndarray, delta: numpy.ndarray, nonfinite: numpy.ndarray) -> None:
        """
        u (N, 18) raw action (non-finite components count as 0); u_filtered, delta (N, 18) state updated in place (must be finite); nonfinite (N,) uint8 output, 1 where the row of u was not finite.
        """
    @property
    def params(self) -> ResidualParams:
        ...
class ArmIkSettings:
    """
    Settings of ArmModel.ik (see dsr/arm_kinematics.hpp).
    """
    def __init__(self) -> None:
        ...
    @property
    def damping(self) -> float:
        """
        floor of the damping lambda
        """
    @damping.setter
    def damping(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None:
        ...
    @property
    def error_damping(self) -> float:
        """
        weight of |e|^2/2 in lambda^2
        """
    @error_damping.setter
    def error_damping(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None:
        ...
    @property
    def max_iterations(self) -> int:
        """
        cap on the updates per row
        """
    @max_iterations.setter
    def max_iterations(self, arg0: typing.SupportsInt | typing.SupportsIndex) -> None:
        ...
    @property
    def max_step(self) -> float:
        """
        largest joint step of one update [rad]
        """
    @max_step.setter
    def max_step(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None:
        ...
    @property
    def tol_position(self) -> float:
        """
        position tolerance [m]
        """
    @tol_position.setter
    def tol_position(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None:
        ...
    @property
    def tol_rotation(self) -> float:
        """
        rotation tolerance [rad]
        """
    @tol_rotation.setter
    def tol_rotation(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None:
        ...
class ArmModel:
    """
    Franka arm kinematics (modified DH). All outputs in the world frame; quaternions wxyz.
    """
    def __init__(self, a: numpy.ndarray, d: numpy.ndarray, alpha: numpy.ndarray, q_min: numpy.ndarray, q_max: numpy.ndarray, flange_dh: numpy.ndarray, base_pos: numpy.ndarray, base_quat: numpy.ndarray, tool_pos: numpy.ndarray, tool_quat: numpy.ndarray) -> None:
        """
        a, d, alpha, q_min, q_max (7,); flange_dh (3,) [a, d, alpha]; T_base_to_world as base_pos (3,), base_quat (4,); T_tool_to_flange as tool_pos (3,), tool_quat (4,).
        """
    def fk(self, q: numpy.ndarray, tool_pos: numpy.ndarray, tool_quat: numpy.ndarray, flange_pos: numpy.ndarray | None = None, flange_quat: numpy.ndarray | None = None) -> None:
        """
        q (N, 7) -> tool_pos (N, 3), tool_quat (N, 4) and optionally flange_pos (N, 3), flange_quat (N, 4).
        """
    def ik(self, target_pos: numpy.ndarray, target_quat: numpy.ndarray, q_init: numpy.ndarray, settings: ArmIkSettings, q: numpy.ndarray, pos_err: numpy.ndarray, rot_err: numpy.ndarray, iterations: numpy.ndarray, converged: numpy.ndarray) -> None:
        """
        Damped-least-squares IK of the tool frame. target_pos (N, 3), target_quat (N, 4) wxyz, q_init (N, 7) -> q (N, 7), pos_err (N,), rot_err (N,), iterations (N,) int32, converged (N,) uint8.
        """
    def jacobian(self, q: numpy.ndarray, out: numpy.ndarray) -> None:
        """
        q (N, 7) -> out (N, 6, 7), rows [linear; angular], world frame.
        """
    @property
    def q_max(self) -> numpy.typing.NDArray[numpy.float64]:
        ...
    @property
    def q_min(self) -> numpy.typing.NDArray[numpy.float64]:
        ...
class HandModel:
    """
    Const hand kinematic model (16 joints: thumb, index, middle, ring; wrist frame).
    
    Packing: base_pose (4, 7) = per finger the joint-0 body pose in the wrist frame
    [x, y, z, qw, qx, qy, qz]; joint_pos, joint_axis (16, 3) = per joint its body offset in
    the previous body's frame and its axis; q_min, q_max (16,); tip (4, 3) = fingertip point
    in the last body's frame; T_hand_to_flange (7,) = [x, y, z, qw, qx, qy, qz].
    """
    @staticmethod
    def compiled_default() -> HandModel:
        """
        The model of the description compiled in by CMake.
        """
    def __init__(self, base_pose: numpy.ndarray, joint_pos: numpy.ndarray, joint_axis: numpy.ndarray, q_min: numpy.ndarray, q_max: numpy.ndarray, tip: numpy.ndarray, T_hand_to_flange: numpy.ndarray) -> None:
        ...
    def description_arrays(self) -> dict:
        """
        The model's description in the constructor's packing.
        """
    def fk(self, q: numpy.ndarray, out: numpy.ndarray) -> None:
        """
        q (N, 16) [rad] -> out (N, 4, 3) fingertips in the wrist frame [m].
        """
    def ik(self, tips_wrist: numpy.ndarray, q_out: numpy.ndarray, reach_error_out: numpy.ndarray) -> None:
        """
        tips_wrist (N, 4, 3) [m] -> q_out (N, 16) within limits, reach_error_out (N, 4) = |FK(q) - target|.
        """
    @property
    def q_max(self) -> numpy.typing.NDArray[numpy.float64]:
        ...
    @property
    def q_min(self) -> numpy.typing.NDArray[numpy.float64]:
        ...
    @property
    def thumb_polar_angle(self) -> float:
        """
        psi0 [rad] of the thumb rule: atan2(z, y) of the tip in the thj0 link frame.
        """
class RewardParams:
    """
    Teacher reward weights and scales (paper Table 5 defaults); validated, read-only.
    """
    def __init__(self, *, w_obj: typing.SupportsFloat | typing.SupportsIndex = 20.0, w_hand: typing.SupportsFloat | typing.SupportsIndex = 5.0, w_wrist: typing.SupportsFloat | typing.SupportsIndex = 2.0, w_contact: typing.SupportsFloat | typing.SupportsIndex = 1.0, w_penalty: typing.SupportsFloat | typing.SupportsIndex = 0.1, a_p_obj: typing.SupportsFloat | typing.SupportsIndex = 40.0, a_r_obj: typing.SupportsFloat | typing.SupportsIndex = 0.5, a_p_hand: typing.SupportsFloat | typing.SupportsIndex = 10.0, a_p_wrist: typing.SupportsFloat | typing.SupportsIndex = 20.0, a_r_wrist: typing.SupportsFloat | typing.SupportsIndex = 2.0, a_v: typing.SupportsFloat | typing.SupportsIndex = 0.3, delta: typing.SupportsFloat | typing.SupportsIndex = 0.1) -> None:
        ...
    @property
    def a_p_hand(self) -> float:
        ...
    @property
    def a_p_obj(self) -> float:
        ...
    @property
    def a_p_wrist(self) -> float:
        ...
    @property
    def a_r_obj(self) -> float:
        ...
    @property
    def a_r_wrist(self) -> float:
        ...
    @property
    def a_v(self) -> float:
        ...
    @property
    def delta(self) -> float:
        ...
    @property
    def w_contact(self) -> float:
        ...
    @property
    def w_hand(self) -> float:
        ...
    @property
    def w_obj(self) -> float:
        ...
    @property
    def w_penalty(self) -> float:
        ...
    @property
    def w_wrist(self) -> float:
        ...
class BatchedKinematics:
    """
    Arm and hand kinematics split across a persistent thread pool (num_threads, the caller included), bit-identical to ArmModel / HandModel; and the task-space control kernel.
    """
    def __init__(self, arm: ArmModel, hand: HandModel, num_threads: typing.SupportsInt | typing.SupportsIndex) -> None:
        ...
    def arm_fk(self, q: numpy.ndarray, tool_pos: numpy.ndarray, tool_quat: numpy.ndarray) -> None:
        """
        q (N, 7) [rad] -> tool_pos (N, 3) [m], tool_quat (N, 4) wxyz, in the world.
        """
    def arm_ik(self, target_pos: numpy.ndarray, target_quat: numpy.ndarray, q_init: numpy.ndarray, settings: ArmIkSettings, q: numpy.ndarray, pos_err: numpy.ndarray, rot_err: numpy.ndarray, iterations: numpy.ndarray, converged: numpy.ndarray) -> None:
        """
        ArmModel.ik over the pool: target_pos (N, 3), target_quat (N, 4) wxyz, q_init (N, 7) -> q (N, 7), pos_err (N,), rot_err (N,), iterations (N,) int32, converged (N,) uint8.
        """
    def hand_fk(self, q: numpy.ndarray, out: numpy.ndarray) -> None:
        """
        q (N, 16) [rad] -> out (N, 4, 3) fingertips in the wrist frame [m].
        """
    def hand_ik(self, tips_wrist: numpy.ndarray, q_out: numpy.ndarray, reach_error_out: numpy.ndarray) -> None:
        """
        tips_wrist (N, 4, 3) [m] -> q_out (N, 16), reach_error_out (N, 4) [m].
        """
    def proprioception(self, qpos: numpy.ndarray, arm_qpos: numpy.ndarray, hand_qpos: numpy.ndarray, palm_in_wrist: numpy.ndarray, ref_wrist_quat: numpy.ndarray | None, q_arm: numpy.ndarray, q_hand: numpy.ndarray, wrist_pos: numpy.ndarray, wrist_quat: numpy.ndarray, R_wrist_to_world: numpy.ndarray, wrist_rot6d: numpy.ndarray, tips_world: numpy.ndarray, palm_world: numpy.ndarray, wrist_angle_error: numpy.ndarray | None = None) -> None:
        """
        qpos (N, nq) (rows may be strided), arm_qpos (7,), hand_qpos (16,) int64 addresses, palm_in_wrist (3,), ref_wrist_quat (N, 4) or None -> q_arm (N, 7), q_hand (N, 16), wrist_pos (N, 3), wrist_quat (N, 4), R_wrist_to_world (N, 3, 3), wrist_rot6d (N, 6), tips_world (N, 4, 3), palm_world (N, 3) in the world, optional wrist_angle_error (N,) to the reference [rad].
        """
    def task_space_controls(self, positions: numpy.ndarray, quats: numpy.ndarray, q_init: numpy.ndarray, settings: ArmIkSettings, solve_hand: bool, arm_cols: numpy.ndarray, hand_cols: numpy.ndarray, ctrl: numpy.ndarray, q_last: numpy.ndarray, max_pos_err: numpy.ndarray | None = None, max_rot_err: numpy.ndarray | None = None) -> None:
        """
        positions (N, S, 15) [wrist pos (world), 4 fingertips (wrist frame)], quats (N, S, 4) wxyz wrist targets, q_init (N, 7) warm start -> per substep arm IK (warm-started from the previous substep) and, with solve_hand, hand IK, written into ctrl (N, S, nu) at arm_cols (7,) / hand_cols (16,) int64; q_last (N, 7) the last substep's arm joints; optional max_pos_err, max_rot_err (N,) over the substeps.
        """
    @property
    def num_threads(self) -> int:
        ...
class SafetyFilterModel:
    """
    Const model of the safety layer's jerk-limited tracking filter: soft limits (enforced), hard limits (checked
    on every emitted command), the tracking gains and dt [s]. Limit arrays (n,) [rad, rad/s, rad/s^2, rad/s^3].
    """
    def __init__(self, q_min: numpy.ndarray, q_max: numpy.ndarray, v_max: numpy.ndarray, a_max: numpy.ndarray, j_max: numpy.ndarray, hard_q_min: numpy.ndarray, hard_q_max: numpy.ndarray, hard_v_max: numpy.ndarray, hard_a_max: numpy.ndarray, dt: typing.SupportsFloat | typing.SupportsIndex = 0.001, kq: typing.SupportsFloat | typing.SupportsIndex = 20.0, kv: typing.SupportsFloat | typing.SupportsIndex = 100.0, sqrt_acc_fraction: typing.SupportsFloat | typing.SupportsIndex = 0.5, stop_kv: typing.SupportsFloat | typing.SupportsIndex = 50.0, stop_fraction: typing.SupportsFloat | typing.SupportsIndex = 0.5, bisection_steps: typing.SupportsInt | typing.SupportsIndex = 6) -> None:
        ...
    @property
    def dt(self) -> float:
        ...
    @property
    def num_joints(self) -> int:
        ...
class SafetyFilterState:
    """
    Preallocated filter state of B robots (arrays (B, n), read-only views into it) and the last tick's hit counts:
    row_hits (1, 2) [nonfinite_command, stop_ticks] robots; joint_hits (7, n) robots per joint of
    [position_target_clipped, acceleration_limited, jerk_limited, velocity_braking, position_braking,
    braking_conflict, limit_violation].
    """
    def __init__(self, model: SafetyFilterModel, batch: typing.SupportsInt | typing.SupportsIndex) -> None:
        ...
    def reset(self, model: SafetyFilterModel, q0: numpy.ndarray) -> None:
        """
        At rest at q0 (B, n) [rad]; each row's position limits = the soft ones widened to include q0.
        """
    @property
    def a(self) -> numpy.ndarray:
        ...
    @property
    def ar_prev(self) -> numpy.ndarray:
        ...
    @property
    def batch(self) -> int:
        ...
    @property
    def joint_hits(self) -> numpy.ndarray:
        ...
    @property
    def num_joints(self) -> int:
        ...
    @property
    def q(self) -> numpy.ndarray:
        ...
    @property
    def q_max(self) -> numpy.ndarray:
        ...
    @property
    def q_min(self) -> numpy.ndarray:
        ...
    @property
    def qd_prev(self) -> numpy.ndarray:
        ...
    @property
    def row_hits(self) -> numpy.ndarray:
        ...
    @property
    def v(self) -> numpy.ndarray:
        ...
    @property
    def vr_prev(self) -> numpy.ndarray:
        ...
def axis_angle_to_matrix(rotvec: numpy.ndarray, out: numpy.ndarray) -> None:
    """
    rotvec (N, 3) -> out (N, 3, 3), exponential map.
    """
def geodesic_angle(R0: numpy.ndarray, R1: numpy.ndarray, out: numpy.ndarray) -> None:
    """
    R0, R1 (N, 3, 3) -> out (N,), angle of R0^T R1 in [0, pi].
    """
def matrix_to_axis_angle(R: numpy.ndarray, out: numpy.ndarray) -> None:
    """
    R (N, 3, 3) -> out (N, 3), logarithm map.
    """
def matrix_to_quat(R: numpy.ndarray, out: numpy.ndarray) -> None:
    """
    R (N, 3, 3) -> out (N, 4) wxyz with w >= 0.
    """
def matrix_to_rot6d(R: numpy.ndarray, out: numpy.ndarray) -> None:
    """
    R (N, 3, 3) -> out (N, 6): the first two columns.
    """
def quat_slerp(q0_wxyz: numpy.ndarray, q1_wxyz: numpy.ndarray, t: numpy.ndarray, out: numpy.ndarray) -> None:
    """
    q0_wxyz, q1_wxyz (N, 4), t (N,) -> out (N, 4), shortest-arc slerp.
    """
def quat_to_matrix(quat_wxyz: numpy.ndarray, out: numpy.ndarray) -> None:
    """
    quat_wxyz (N, 4), normalized first -> out (N, 3, 3).
    """
def quintic_positions(p0: numpy.ndarray, v0: numpy.ndarray, p1: numpy.ndarray, duration: typing.SupportsFloat | typing.SupportsIndex, substeps: typing.SupportsInt | typing.SupportsIndex, pos: numpy.ndarray, vel: numpy.ndarray, v1: numpy.ndarray, acc: numpy.ndarray | None = None) -> None:
    """
    p0, v0, p1 (N, D) -> pos, vel, [acc] (N, S, D) at t_k = k T / S, k = 1..S, and v1 = (p1 - p0) / T (N, D). Boundary rule: p(0) = p0, p'(0) = v0, p''(0) = 0, p(T) = p1, p'(T) = v1, p''(T) = 0.
    """
def quintic_rotations(q0_wxyz: numpy.ndarray, w0: numpy.ndarray, q1_wxyz: numpy.ndarray, duration: typing.SupportsFloat | typing.SupportsIndex, substeps: typing.SupportsInt | typing.SupportsIndex, quat_wxyz: numpy.ndarray, ang_vel: numpy.ndarray, w1: numpy.ndarray) -> None:
    """
    q0_wxyz (N, 4), w0 (N, 3) body angular velocity, q1_wxyz (N, 4) -> quat_wxyz (N, S, 4) of R0 exp(phi(t_k)), ang_vel (N, S, 3) body frame, w1 = log(R0^T R1) / T (N, 3) in frame R1.
    """
def rot6d_to_matrix(rot6d: numpy.ndarray, out: numpy.ndarray) -> None:
    """
    rot6d (N, 6) -> out (N, 3, 3), Gram-Schmidt.
    """
def safety_filter_step(model: SafetyFilterModel, state: SafetyFilterState, q_cmd: typing.Any, stop: typing.Any, q_out: numpy.ndarray) -> int:
    """
    One 1 kHz tick: q_cmd (B, n) [rad] (or (n,) when B = 1; NaN/Inf allowed: that robot holds and stops; None:
    hold), stop (B,) bool or None (smooth stop) -> q_out (B, n) the safe command. Returns the bitmask of this
    tick's events (bit 0 nonfinite_command, 1 stop_ticks, 2 + k joint event k of state.joint_hits).
    """
def teacher_reward(params: RewardParams, object_pos: numpy.ndarray, object_quat_wxyz: numpy.ndarray, ref_object_pos: numpy.ndarray, ref_object_quat_wxyz: numpy.ndarray, fingertip_pos: numpy.ndarray, ref_fingertip_pos: numpy.ndarray, wrist_pos: numpy.ndarray, wrist_quat_wxyz: numpy.ndarray, ref_wrist_pos: numpy.ndarray, ref_wrist_quat_wxyz: numpy.ndarray, palm_pos: numpy.ndarray, object_center: numpy.ndarray, object_radius: numpy.ndarray, contact: numpy.ndarray, hand_contact_forces: numpy.ndarray, arm_contact_forces: numpy.ndarray, joint_vel: numpy.ndarray, latch: numpy.ndarray, total: numpy.ndarray, terms: numpy.ndarray) -> None:
    """
    Teacher reward of N environments (world frame; see dsr/reward.hpp). Inputs: object_pos (N, 3), object_quat_wxyz (N, 4), ref_object_pos (N, 3), ref_object_quat_wxyz (N, 4), fingertip_pos (N, 4, 3), ref_fingertip_pos (N, 4, 3), wrist_pos (N, 3), wrist_quat_wxyz (N, 4), ref_wrist_pos (N, 3), ref_wrist_quat_wxyz (N, 4), palm_pos (N, 3), object_center (N, 3), object_radius (N,), contact (N, 11), hand_contact_forces (N, Kh, 3), arm_contact_forces (N, Ka, 3), joint_vel (N, J). In/out: latch (N,) uint8. Outputs: total (N,), terms (N, 6) = [r_obj, r_hand, r_wrist, r_contact, p_col, p_reg], unweighted.
    """
RESIDUAL_DIM: int = 18
REWARD_CONTACT_THRESHOLD: float = 0.5
REWARD_TERM_COUNT: int = 6
