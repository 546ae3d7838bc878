"""What a teacher's dynamics latent encodes (dsr.evaluation.adaptation.latent_variance_shares): exact shares for a
linear encoder, zero for a component without a range, and the checkpoint path with its bad input; and the
student's latent error, over all steps and over the steps in contact."""
from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from dsr.evaluation.adaptation import latent_variance_shares, teacher_latent_shares


def test_a_linear_encoder_gives_each_component_its_share_of_the_variance():
    torch.manual_seed(0)
    w = torch.randn(5, 4, dtype=torch.float64)
    low, high = np.array([0.0, -1.0, 2.0, 0.5]), np.array([1.0, 3.0, 2.0, 0.6])  # the third has no range
    shares = latent_variance_shares(lambda e: e @ w.T, low, high, lambda e: e, samples=200000, seed=1)
    var = (high - low) ** 2 / 12.0
    expected = (w ** 2).sum(0).numpy() * var / ((w ** 2).sum(0).numpy() * var).sum()
    assert shares[2] == 0.0
    np.testing.assert_allclose(shares, expected, atol=5e-3)
    assert shares.sum() == pytest.approx(1.0, abs=5e-3)
    with pytest.raises(ValueError, match="low <= high"):
        latent_variance_shares(lambda e: e, high, low, lambda e: e)


def test_a_full_teachers_shares_cover_e_and_other_checkpoints_are_refused(tiny_full_teacher, tmp_path):
    from dsr.rl.train import train
    from dsr.sim.randomization import INTRINSIC_NAMES
    from tests.conftest import tiny_rl_config

    shares = teacher_latent_shares(tiny_full_teacher, samples=2000)
    assert list(shares) == list(INTRINSIC_NAMES)
    assert all(np.isfinite(v) and v >= 0 for v in shares.values()) and sum(shares.values()) > 0
    no_dynamics = train(tiny_rl_config(iterations=1), tmp_path / "nd", ablation="no_dynamics", progress=False)
    with pytest.raises(ValueError, match="expected a Full teacher"):
        teacher_latent_shares(no_dynamics)
    from dsr.cli import main

    out = tmp_path / "shares"
    assert main(["rl", "latent", str(tiny_full_teacher), "--samples", "500", "--out", str(out)]) == 0
    assert set(json.loads(out.with_suffix(".json").read_text())["shares"]) == set(INTRINSIC_NAMES)
    with pytest.raises(ValueError, match="--samples: expected an integer >= 2"):
        main(["rl", "latent", str(tiny_full_teacher), "--samples", "1"])


def test_the_monitor_scores_the_latent_over_all_steps_and_over_the_steps_in_contact():
    """Known answers: a student exact in contact and off by 1 in every component elsewhere; z_dyna takes the
    values +-1 over the batch (variance 1), so z_rel is the fraction of steps out of contact and 0 in contact."""
    import types

    from tensordict import TensorDict

    from dsr.evaluation.adaptation import AdaptationMonitor

    z = torch.tensor([[1.0, -1.0], [-1.0, 1.0], [1.0, -1.0], [-1.0, 1.0]])
    touching = torch.tensor([True, True, False, False])
    student = types.SimpleNamespace(phi_con=None, phi_dyn=object(),
                                    forward_all=lambda x: {"z_hat": z + (~touching)[:, None].float()})
    teacher = types.SimpleNamespace(z_dyna=lambda obs: z)
    b = torch.zeros(4, 11)
    b[touching, 3] = 1.0
    monitor = AdaptationMonitor(student, teacher)
    for _ in range(3):
        monitor(TensorDict({"student": torch.zeros(4, 1), "b": b}, batch_size=[4]))
    out = monitor.summary()
    assert out["z_mse"] == pytest.approx(0.5) and out["z_rel"] == pytest.approx(0.5)
    assert out["z_mse_contact"] == 0.0 and out["z_rel_contact"] == 0.0
