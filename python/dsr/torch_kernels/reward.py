"""Teacher reward in torch (mirror of ``cpp/src/reward.cpp``; formulas, latch rule and open choices in
docs/reward.md), paper App. C.1 with the Table 5 defaults:

    r = w_obj r_obj + w_hand r_hand + w_wrist r_wrist + w_contact r_contact + w_penalty (p_col + p_reg)

All inputs are world-frame (N, ...) tensors on one device with one floating dtype; quaternions are [w, x, y, z]
and need not be unit. The object term is gated by a per-env latch that the caller keeps between steps and clears
at episode start; it is updated in place, as the C++ kernel's.
"""
from __future__ import annotations

import torch

from dsr.kernels.reward import TERM_NAMES, RewardParams
from dsr.torch_kernels._common import check
from dsr.torch_kernels.rotation import geodesic_angle, quat_to_matrix

__all__ = ["RewardParams", "TERM_NAMES", "TorchTeacherReward"]

_CONTACT_THRESHOLD = 0.5
_NUM_CONTACT_SENSORS = 11


def _norm(v: torch.Tensor) -> torch.Tensor:
    return torch.sqrt(torch.sum(v * v, dim=-1))


class TorchTeacherReward:
    """The teacher reward with fixed parameters (a ``dsr.kernels.RewardParams``, default Table 5)."""

    def __init__(self, params: RewardParams | None = None):
        self.params = RewardParams() if params is None else params
        if not isinstance(self.params, RewardParams):
            raise ValueError(f"params: expected a dsr.kernels.RewardParams, got {type(self.params).__name__}")

    def compute(self, *, object_pos, object_quat_wxyz, ref_object_pos, ref_object_quat_wxyz, fingertip_pos,
                ref_fingertip_pos, wrist_pos, wrist_quat_wxyz, ref_wrist_pos, ref_wrist_quat_wxyz, palm_pos,
                object_center, object_radius, contact, hand_contact_forces, arm_contact_forces, joint_vel,
                latch: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Reward of N environments at one step; the arguments of ``dsr.kernels.TeacherReward.compute``.

        Args:
            object_pos, ref_object_pos: (N, 3) m; object_quat_wxyz, ref_object_quat_wxyz: (N, 4).
            fingertip_pos, ref_fingertip_pos: (N, 4, 3) thumb, index, middle, ring, m.
            wrist_pos, ref_wrist_pos: (N, 3); wrist_quat_wxyz, ref_wrist_quat_wxyz: (N, 4).
            palm_pos: (N, 3); object_center: (N, 3); object_radius: (N,) m.
            contact: (N, 11) binary sensors as 0/1 (> 0.5 is active).
            hand_contact_forces: (N, Kh, 3), arm_contact_forces: (N, Ka, 3) N (Kh, Ka may be 0).
            joint_vel: (N, J) rad/s.
            latch: (N,) bool or uint8 tensor on the same device, updated IN PLACE (nonzero: the palm already
                reached the object in this episode). None: a fresh all-zero latch (episode start).

        Returns:
            (total (N,), terms (N, 6) unweighted in TERM_NAMES order, latch (N,) -- the same tensor as ``latch``
            when one was given, else a new bool tensor).
        """
        p = self.params
        obj = check(object_pos, "object_pos", (3,))
        n = obj.shape[0]
        c = lambda x, name, tail: check(x, name, tail, n=n, like=obj)  # noqa: E731
        obj_q = c(object_quat_wxyz, "object_quat_wxyz", (4,))
        ref_obj = c(ref_object_pos, "ref_object_pos", (3,))
        ref_obj_q = c(ref_object_quat_wxyz, "ref_object_quat_wxyz", (4,))
        tips = c(fingertip_pos, "fingertip_pos", (4, 3))
        ref_tips = c(ref_fingertip_pos, "ref_fingertip_pos", (4, 3))
        wrist = c(wrist_pos, "wrist_pos", (3,))
        wrist_q = c(wrist_quat_wxyz, "wrist_quat_wxyz", (4,))
        ref_wrist = c(ref_wrist_pos, "ref_wrist_pos", (3,))
        ref_wrist_q = c(ref_wrist_quat_wxyz, "ref_wrist_quat_wxyz", (4,))
        palm = c(palm_pos, "palm_pos", (3,))
        center = c(object_center, "object_center", (3,))
        radius = c(object_radius, "object_radius", ())
        contact = c(contact, "contact", (_NUM_CONTACT_SENSORS,))
        hand_f = c(hand_contact_forces, "hand_contact_forces", (None, 3))
        arm_f = c(arm_contact_forces, "arm_contact_forces", (None, 3))
        qdot = c(joint_vel, "joint_vel", (None,))
        if latch is None:
            latch = torch.zeros(n, dtype=torch.bool, device=obj.device)
        elif not (isinstance(latch, torch.Tensor) and latch.dtype in (torch.bool, torch.uint8)
                  and tuple(latch.shape) == (n,) and latch.device == obj.device):
            got = f"{latch.dtype} {tuple(latch.shape)} on {latch.device}" if isinstance(latch, torch.Tensor) \
                else type(latch).__name__
            raise ValueError(f"latch: expected a bool or uint8 tensor of shape ({n},) on {obj.device} "
                             f"(it is updated in place), got {got}")

        # Latch first, so that the step at which the palm first gets close already earns the object term.
        latched = (latch != 0) | (_norm(palm - center) <= radius + p.delta)
        latch.copy_(latched)

        d_obj_pos = _norm(obj - ref_obj)
        d_obj_rot = geodesic_angle(quat_to_matrix(obj_q), quat_to_matrix(ref_obj_q))
        r_obj_on = torch.exp(-p.a_p_obj * d_obj_pos) + torch.exp(-p.a_r_obj * d_obj_rot)
        r_obj = torch.where(latched, r_obj_on, torch.zeros_like(r_obj_on))
        r_hand = torch.exp(-p.a_p_hand * (torch.sum(_norm(tips - ref_tips), -1) / 4.0))
        r_wrist = (torch.exp(-p.a_p_wrist * _norm(wrist - ref_wrist))
                   + torch.exp(-p.a_r_wrist * geodesic_angle(quat_to_matrix(wrist_q), quat_to_matrix(ref_wrist_q))))
        r_contact = torch.sum(contact > _CONTACT_THRESHOLD, dim=-1).to(obj.dtype)
        p_col = -torch.sum(_norm(hand_f), -1) - torch.sum(_norm(arm_f), -1)
        p_reg = -p.a_v * _norm(qdot)
        terms = torch.stack([r_obj, r_hand, r_wrist, r_contact, p_col, p_reg], dim=-1)
        total = (p.w_obj * r_obj + p.w_hand * r_hand + p.w_wrist * r_wrist + p.w_contact * r_contact
                 + p.w_penalty * (p_col + p_reg))
        return total, terms, latch

    def __repr__(self) -> str:
        return f"TorchTeacherReward({self.params!r})"
