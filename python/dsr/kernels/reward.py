"""Batched teacher reward (C++), paper App. C.1 with the Table 5 defaults. Formulas and open choices: docs/reward.md.

    r = w_obj r_obj + w_hand r_hand + w_wrist r_wrist + w_contact r_contact + w_penalty (p_col + p_reg)

All inputs are world-frame (N, ...) arrays; quaternions are [w, x, y, z]. The object term is gated by a per-env
uint8 latch that the caller keeps between steps and clears at episode start.
"""
from __future__ import annotations

import dataclasses
import math
from typing import Sequence

import numpy as np

from dsr import _core
from dsr.kernels._common import as_batch, prepare_out

__all__ = ["RewardParams", "TeacherReward", "TERM_NAMES"]

#: Column names of the (N, 6) ``terms`` output, unweighted.
TERM_NAMES: tuple[str, ...] = ("r_obj", "r_hand", "r_wrist", "r_contact", "p_col", "p_reg")


@dataclasses.dataclass(frozen=True)
class RewardParams:
    """Teacher reward weights and scales; the defaults are the paper's Table 5. All finite and non-negative."""

    w_obj: float = 20.0
    w_hand: float = 5.0
    w_wrist: float = 2.0
    w_contact: float = 1.0
    w_penalty: float = 0.1
    a_p_obj: float = 40.0  # 1/m
    a_r_obj: float = 0.5  # 1/rad
    a_p_hand: float = 10.0  # 1/m
    a_p_wrist: float = 20.0  # 1/m
    a_r_wrist: float = 2.0  # 1/rad
    a_v: float = 0.3  # s/rad
    delta: float = 0.10  # m, palm proximity margin beyond the bounding-sphere radius

    def __post_init__(self):
        for field in dataclasses.fields(self):
            value = getattr(self, field.name)
            try:
                value = float(value)
            except (TypeError, ValueError):
                raise ValueError(f"RewardParams.{field.name}: expected a real number, got {value!r}") from None
            if not math.isfinite(value) or value < 0.0:
                raise ValueError(f"RewardParams.{field.name}: must be finite and non-negative, got {value!r}")
            object.__setattr__(self, field.name, value)

    def to_core(self) -> "_core.RewardParams":
        return _core.RewardParams(**dataclasses.asdict(self))


def _batch(x, name: str, tail: Sequence[int | None], n: int | None) -> np.ndarray:
    return as_batch(x, name, tail, n, allow_single=False)[0]


class TeacherReward:
    """The teacher reward kernel with fixed parameters.

    Args:
        params: a RewardParams (default: Table 5).
    """

    def __init__(self, params: RewardParams | None = None):
        self.params = RewardParams() if params is None else params
        if not isinstance(self.params, RewardParams):
            raise ValueError(f"params: expected a dsr.kernels.RewardParams, got {type(self.params).__name__}")
        self._core_params = self.params.to_core()

    def compute(
        self,
        *,
        object_pos,
        object_quat_wxyz,
        ref_object_pos,
        ref_object_quat_wxyz,
        fingertip_pos,
        ref_fingertip_pos,
        wrist_pos,
        wrist_quat_wxyz,
        ref_wrist_pos,
        ref_wrist_quat_wxyz,
        palm_pos,
        object_center,
        object_radius,
        contact,
        hand_contact_forces,
        arm_contact_forces,
        joint_vel,
        latch: np.ndarray | None = None,
        out_total: np.ndarray | None = None,
        out_terms: np.ndarray | None = None,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Reward of N environments at one step; every array is in the world frame.

        Args:
            object_pos, ref_object_pos: (N, 3) object position and its reference, m.
            object_quat_wxyz, ref_object_quat_wxyz: (N, 4) object orientation and its reference.
            fingertip_pos, ref_fingertip_pos: (N, 4, 3) thumb, index, middle, ring tips and references, m.
            wrist_pos, ref_wrist_pos: (N, 3); wrist_quat_wxyz, ref_wrist_quat_wxyz: (N, 4).
            palm_pos: (N, 3) palm position, m.
            object_center: (N, 3) bounding-sphere centre, m; object_radius: (N,) its radius, m (>= 0).
            contact: (N, 11) binary hand contact sensors as 0/1 (a reading > 0.5 is active).
            hand_contact_forces: (N, Kh, 3) forces on non-fingertip hand links, N (Kh may be 0).
            arm_contact_forces: (N, Ka, 3) forces on arm body segments, N (Ka may be 0).
            joint_vel: (N, J) joint velocities, rad/s.
            latch: (N,) uint8, writable, C-contiguous: the object-term latch, updated IN PLACE (nonzero = the
                palm already reached the object in this episode). None: a fresh all-zero latch (episode start).
            out_total, out_terms: optional preallocated (N,) and (N, 6) float64 outputs.

        Returns:
            (total (N,), terms (N, 6) unweighted in TERM_NAMES order, latch (N,) uint8 -- the same array as
            ``latch`` when one was given).
        """
        obj = _batch(object_pos, "object_pos", (3,), None)
        n = obj.shape[0]
        arrays = dict(
            object_pos=obj,
            object_quat_wxyz=_batch(object_quat_wxyz, "object_quat_wxyz", (4,), n),
            ref_object_pos=_batch(ref_object_pos, "ref_object_pos", (3,), n),
            ref_object_quat_wxyz=_batch(ref_object_quat_wxyz, "ref_object_quat_wxyz", (4,), n),
            fingertip_pos=_batch(fingertip_pos, "fingertip_pos", (4, 3), n),
            ref_fingertip_pos=_batch(ref_fingertip_pos, "ref_fingertip_pos", (4, 3), n),
            wrist_pos=_batch(wrist_pos, "wrist_pos", (3,), n),
            wrist_quat_wxyz=_batch(wrist_quat_wxyz, "wrist_quat_wxyz", (4,), n),
            ref_wrist_pos=_batch(ref_wrist_pos, "ref_wrist_pos", (3,), n),
            ref_wrist_quat_wxyz=_batch(ref_wrist_quat_wxyz, "ref_wrist_quat_wxyz", (4,), n),
            palm_pos=_batch(palm_pos, "palm_pos", (3,), n),
            object_center=_batch(object_center, "object_center", (3,), n),
            object_radius=_batch(object_radius, "object_radius", (), n),
            contact=_batch(contact, "contact", (11,), n),
            hand_contact_forces=_batch(hand_contact_forces, "hand_contact_forces", (None, 3), n),
            arm_contact_forces=_batch(arm_contact_forces, "arm_contact_forces", (None, 3), n),
            joint_vel=_batch(joint_vel, "joint_vel", (None,), n),
        )
        if latch is None:
            latch = np.zeros(n, dtype=np.uint8)
        elif not (isinstance(latch, np.ndarray) and latch.dtype == np.uint8 and latch.shape == (n,)
                  and latch.flags.c_contiguous and latch.flags.writeable):
            got = f"{latch.dtype} {latch.shape}" if isinstance(latch, np.ndarray) else type(latch).__name__
            raise ValueError(f"latch: expected a writable C-contiguous uint8 array of shape ({n},) "
                             f"(it is updated in place), got {got}")
        total = prepare_out(out_total, "out_total", (n,))
        terms = prepare_out(out_terms, "out_terms", (n, len(TERM_NAMES)))
        _core.teacher_reward(self._core_params, **arrays, latch=latch, total=total, terms=terms)
        return total, terms, latch

    def __repr__(self) -> str:
        return f"TeacherReward({self.params!r})"


assert len(TERM_NAMES) == _core.REWARD_TERM_COUNT, "TERM_NAMES out of sync with dsr/reward.hpp"
