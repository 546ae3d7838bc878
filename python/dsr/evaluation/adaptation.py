"""Adaptation metrics of a student, accumulated over evaluation steps: binary contact F1 per zone group
(distal / medial / proximal, and over all 11 zones), contact accuracy, force MSE, and the dynamics latent error
(MSE of z_hat_dyna against the teacher's z_dyna = mu(norm(e)), and that MSE relative to the variance of z_dyna
over the same steps: 1 is what predicting the mean latent would score, 0 is exact); and what the teacher's
z_dyna encodes: the share of its variance over the randomization ranges that each component of e carries
(``latent_variance_shares``)."""
from __future__ import annotations

import numpy as np
import torch

from dsr.student.distill import contact_counts, f1_from_counts
from dsr.student.models import ZONE_GROUPS

__all__ = ["AdaptationMonitor", "latent_variance_shares", "teacher_latent_shares"]


class _LatentError:
    """Running MSE of z_hat against z (B, D) and the variance of z over the same samples."""

    def __init__(self):
        self.sq = self.n = 0.0
        self.sum = self.sumsq = None
        self.samples = 0

    def add(self, z_hat: torch.Tensor, z: torch.Tensor) -> None:
        if z.shape[0] == 0:
            return
        self.sq += float(((z_hat - z) ** 2).sum())
        self.n += z.numel()
        s, ss = z.sum(0), (z ** 2).sum(0)
        self.sum = s if self.sum is None else self.sum + s
        self.sumsq = ss if self.sumsq is None else self.sumsq + ss
        self.samples += z.shape[0]

    def result(self) -> tuple[float, float] | None:
        """(MSE, MSE over z's variance; NaN where z is constant), or None without samples."""
        if not self.n:
            return None
        mse = self.sq / self.n
        mean = self.sum / self.samples
        var = float((self.sumsq / self.samples - mean ** 2).clamp_min(0).mean())
        # a constant z_dyna (randomization off) leaves only the sum-of-squares cancellation error in var
        constant = var <= 1e-9 * float((mean ** 2).mean()) + 1e-30
        return mse, float("nan") if constant else mse / var


class AdaptationMonitor:
    """Callable on each step's observation TensorDict (groups student, b, f and the teacher's inputs)."""

    def __init__(self, student, teacher):
        self.student, self.teacher = student, teacher
        self.counts = np.zeros((len(ZONE_GROUPS), 3))
        self.correct = self.total = 0
        self.f_sq = self.f_n = 0.0
        self.z_all, self.z_contact = _LatentError(), _LatentError()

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
                z, z_hat = self.teacher.z_dyna(obs).double(), out["z_hat"].double()
                self.z_all.add(z_hat, z)
                # the object's dynamics reach proprioception only through contact
                touching = (obs["b"] > 0.5).any(dim=-1)
                self.z_contact.add(z_hat[touching], z[touching])

    def summary(self) -> dict:
        """f1_distal, f1_medial, f1_proximal, f1_all, b_accuracy, f_mse (with phi_con); z_mse, z_rel (with
        phi_dyn), and z_mse_contact, z_rel_contact over the steps where a hand zone touches the object (the
        only steps in which its dynamics can reach the student's proprioception). Absent modules give no
        keys."""
        out = {}
        if self.total:
            for name, (tp, fp, fn) in zip(ZONE_GROUPS, self.counts):
                out[f"f1_{name}"] = f1_from_counts(tp, fp, fn)
            out["f1_all"] = f1_from_counts(*self.counts.sum(axis=0))
            out["b_accuracy"] = self.correct / self.total
            out["f_mse"] = self.f_sq / self.f_n
        for suffix, acc in (("", self.z_all), ("_contact", self.z_contact)):
            if (r := acc.result()) is not None:
                out[f"z_mse{suffix}"], out[f"z_rel{suffix}"] = r
        return out


def latent_variance_shares(encoder, low, high, normalize, samples: int = 20000, seed: int = 0) -> np.ndarray:
    """(K,) the share of z = encoder(normalize(e))'s variance that each component of e carries, for e uniform in
    the box [low, high] (K,): for component k, E|z(e) - z(e with e_k at the box's midpoint)|^2 over the trace of
    z's covariance. For a linear encoder z = W e these are |W_k|^2 Var(e_k) / sum_j |W_j|^2 Var(e_j), which sum
    to 1; a component with no range (low = high) carries 0. A student can infer z only through the components
    that act on the physics it senses, so a large share on one that does not bounds its z_rel from below."""
    low, high = np.asarray(low, dtype=np.float64), np.asarray(high, dtype=np.float64)
    if low.shape != high.shape or low.ndim != 1 or np.any(high < low):
        raise ValueError(f"latent_variance_shares: expected low <= high, both (K,), got {low.shape} and {high.shape}")
    gen = torch.Generator().manual_seed(int(seed))
    lo, hi = torch.as_tensor(low), torch.as_tensor(high)
    e = lo + (hi - lo) * torch.rand(int(samples), low.size, generator=gen, dtype=torch.float64)
    with torch.inference_mode():
        z = encoder(normalize(e)).double()
        total = float(((z - z.mean(0)) ** 2).sum(1).mean())
        shares = np.zeros(low.size)
        for k in range(low.size):
            held = e.clone()
            held[:, k] = 0.5 * (lo[k] + hi[k])
            shares[k] = float(((z - encoder(normalize(held)).double()) ** 2).sum(1).mean()) / max(total, 1e-30)
    return shares


def teacher_latent_shares(checkpoint, samples: int = 20000, seed: int = 0) -> dict:
    """{INTRINSIC_NAMES[k]: share} of a Full teacher checkpoint's z_dyna = mu(norm(e)) over its run's Table 9
    ranges (latent_variance_shares), through the actor's own observation normalizer and encoder."""
    from dsr.rl.config import make_sim_config, rl_config_from_dict
    from dsr.rl.models import intrinsic_encoder
    from dsr.rl.train import intrinsics_columns
    from dsr.sim.randomization import INTRINSIC_NAMES, intrinsics_of

    ck = torch.load(checkpoint, map_location="cpu", weights_only=False)
    if ck.get("dsr_kind") == "student" or ck.get("dsr_ablation", "full") != "full" or "actor_state_dict" not in ck:
        raise ValueError(f"{checkpoint}: expected a Full teacher checkpoint (its actor encodes e)")
    cfg = rl_config_from_dict(ck["dsr_config"], f"{checkpoint}: dsr_config")
    actor = ck["actor_state_dict"]
    encoder = intrinsic_encoder(actor, cfg.network).double()
    lo, hi = intrinsics_columns()
    mean, std = (actor[f"obs_normalizer._{n}"][0, lo:hi].double() for n in ("mean", "std"))
    rnd = make_sim_config(cfg).randomization
    ends = [{name: (np.full(3, getattr(rnd, name)[i]) if name == "object_com_offset" else getattr(rnd, name)[i])
             for name in ("object_mass", "object_static_friction", "object_dynamic_friction", "object_restitution",
                          "object_com_offset", "object_scale", "robot_static_friction", "robot_dynamic_friction")}
            for i in (0, 1)]
    # both combine rules are monotone in each side, so the ranges' ends give e's
    low, high = (intrinsics_of(end, rnd.intrinsics_friction, rnd.contact_combine) for end in ends)
    # rsl-rl's EmpiricalNormalization: (x - mean) / (std + 1e-2)
    shares = latent_variance_shares(encoder, low, high, lambda e: (e - mean) / (std + 1e-2), samples, seed)
    return dict(zip(INTRINSIC_NAMES, shares.tolist()))
