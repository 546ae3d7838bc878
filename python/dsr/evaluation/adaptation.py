"""Adaptation metrics of a student, accumulated over evaluation steps: binary contact F1 per zone group
(distal / medial / proximal, and over all 11 zones), contact accuracy, force MSE, and the dynamics latent error
(MSE of z_hat_dyna against the teacher's z_dyna = mu(norm(e)), and that MSE relative to the variance of z_dyna
over the same steps: 1 is what predicting the mean latent would score, 0 is exact)."""
from __future__ import annotations

import numpy as np
import torch

from dsr.student.distill import contact_counts, f1_from_counts
from dsr.student.models import ZONE_GROUPS

__all__ = ["AdaptationMonitor"]


class AdaptationMonitor:
    """Callable on each step's observation TensorDict (groups student, b, f and the teacher's inputs)."""

    def __init__(self, student, teacher):
        self.student, self.teacher = student, teacher
        self.counts = np.zeros((len(ZONE_GROUPS), 3))
        self.correct = self.total = 0
        self.f_sq = self.f_n = 0.0
        self.z_sq = self.z_n = 0.0
        self.z_sum = self.z_sumsq = None
        self.samples = 0

    @classmethod
    def from_checkpoint(cls, checkpoint, device: str = "cpu") -> "AdaptationMonitor":
        from dsr.student.distill import load_student

        student, info = load_student(checkpoint, device)
        return cls(student, info["teacher"])

    def __call__(self, obs) -> None:
        with torch.inference_mode():
            out = self.student.forward_all(obs["student"])
            if self.student.phi_con is not None:
                pred = out["b_prob"] > self.student.contact_threshold
                target = obs["b"] > 0.5
                self.counts += contact_counts(pred, obs["b"])
                self.correct += int((pred == target).sum())
                self.total += target.numel()
                self.f_sq += float(((out["f_hat"] - obs["f"]) ** 2).sum())
                self.f_n += obs["f"].numel()
            if self.student.phi_dyn is not None:
                z = self.teacher.z_dyna(obs).double()
                self.z_sq += float(((out["z_hat"].double() - z) ** 2).sum())
                self.z_n += z.numel()
                s, ss = z.sum(0), (z ** 2).sum(0)
                self.z_sum = s if self.z_sum is None else self.z_sum + s
                self.z_sumsq = ss if self.z_sumsq is None else self.z_sumsq + ss
                self.samples += z.shape[0]

    def summary(self) -> dict:
        """f1_distal, f1_medial, f1_proximal, f1_all, b_accuracy, f_mse (with phi_con); z_mse, z_rel (with
        phi_dyn). Absent modules give no keys."""
        out = {}
        if self.total:
            for name, (tp, fp, fn) in zip(ZONE_GROUPS, self.counts):
                out[f"f1_{name}"] = f1_from_counts(tp, fp, fn)
            out["f1_all"] = f1_from_counts(*self.counts.sum(axis=0))
            out["b_accuracy"] = self.correct / self.total
            out["f_mse"] = self.f_sq / self.f_n
        if self.z_n:
            mse = self.z_sq / self.z_n
            mean = self.z_sum / self.samples
            var = float((self.z_sumsq / self.samples - mean ** 2).clamp_min(0).mean())
            out["z_mse"] = mse
            # a constant z_dyna (randomization off) leaves only the sum-of-squares cancellation error in var
            constant = var <= 1e-9 * float((mean ** 2).mean()) + 1e-30
            out["z_rel"] = float("nan") if constant else mse / var
        return out
