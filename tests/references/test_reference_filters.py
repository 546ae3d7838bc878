"""Reference post-processing: the Gaussian low-pass and the screen against the task's own success criterion."""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dsr import kernels
from dsr.data.features import FEATURE_SLICES as FS
from dsr.references import DataSampler, screen_references, smooth_references
from dsr.rl.config import RlConfigError, load_rl_config

DT = 0.05


def _demos(task: str) -> np.ndarray:
    feats = DataSampler(task, DT).features
    T = min(len(f) for f in feats)
    return np.stack([f[:T] for f in feats])


def _noisy(x: np.ndarray, scale: float, seed: int = 0) -> np.ndarray:
    """x with white noise on its positions and keypoints [m] (rotations untouched)."""
    y = x.copy()
    rng = np.random.default_rng(seed)
    for key in ("wrist_pos", "object_pos", "keypoints"):
        y[:, :, FS[key]] += scale * rng.standard_normal(y[:, :, FS[key]].shape)
    return y


def test_smoothing_keeps_constant_and_linear_trajectories_and_orthonormal_rotations():
    @settings(max_examples=20, deadline=None)
    @given(st.floats(0.02, 0.3), st.lists(st.floats(-1, 1), min_size=3, max_size=3))
    def check(sigma_s, velocity):
        x = np.repeat(_demos("bowl")[:1, :1], 60, axis=1)  # one frame held: constant
        np.testing.assert_allclose(smooth_references(x, sigma_s, DT), x, atol=1e-12)
        ramp = x.copy()
        ramp[0, :, FS["object_pos"]] += np.arange(60)[:, None] * DT * np.asarray(velocity)
        y = smooth_references(ramp, sigma_s, DT)
        half = int(np.ceil(3 * sigma_s / DT))  # away from the edges, a symmetric kernel keeps a line
        np.testing.assert_allclose(y[0, half:60 - half], ramp[0, half:60 - half], atol=1e-9)

    check()
    y = smooth_references(_noisy(_demos("hammer"), 0.0), 0.1, DT)
    for key in ("wrist_rot6d", "object_rot6d"):
        R = kernels.rot6d_to_matrix(np.ascontiguousarray(y[:, :, FS[key]].reshape(-1, 6)))
        np.testing.assert_allclose(R @ np.swapaxes(R, 1, 2), np.broadcast_to(np.eye(3), R.shape), atol=1e-12)
        np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-12)


def test_smoothing_removes_frame_to_frame_jitter():
    x = _demos("bowl")
    noisy = _noisy(x, 0.007)
    accel = lambda z: np.abs(np.diff(z[:, :, FS["object_pos"]], 2, axis=1)).mean()  # noqa: E731
    assert accel(smooth_references(noisy, 0.1, DT)) < 0.2 * accel(noisy)
    np.testing.assert_array_equal(smooth_references(noisy, 0.0, DT), noisy)
    with pytest.raises(ValueError, match="sigma_s"):
        smooth_references(x, -0.1, DT)
    with pytest.raises(ValueError, match="features"):
        smooth_references(x[0], 0.1, DT)


@pytest.mark.parametrize("task", ["bowl", "hammer", "watering_can", "bottle", "book"])
def test_the_demonstrations_pass_their_own_screen(task):
    out = screen_references(_demos(task), task, DT)
    assert out["ok"].all(), {k: v.mean() for k, v in out.items()}


def test_screen_names_the_condition_a_reference_fails():
    bowl = _demos("bowl")
    outside = bowl.copy()
    outside[0, -15:, FS["object_pos"]] += np.array([0.5, 0.0, 0.0])  # put down 0.5 m off the target
    jitter = _noisy(bowl, 0.01)  # never at rest
    out = screen_references(np.concatenate([bowl[:1], outside[:1], jitter[:1]]), "bowl", DT)
    assert out["ok"].tolist() == [True, False, False]
    assert not out["region"][1] and out["rest"][1]
    assert not out["rest"][2]
    hammer = _demos("hammer")[:1]
    flat = np.repeat(hammer[:, :1], hammer.shape[1], axis=1)  # the hammer never leaves the table
    struck = screen_references(np.concatenate([hammer, flat]), "hammer", DT)["struck"]
    assert struck.tolist() == [True, False]


def test_a_screened_bank_keeps_only_the_passing_references(tmp_path):
    from dsr.io_utils import atomic_save_npz
    from dsr.references import BankSampler, ReferenceRefiner

    bowl = _demos("bowl")[:4]
    bowl[1, -15:, FS["object_pos"]] += np.array([0.5, 0.0, 0.0])
    o0 = np.concatenate([bowl[:, 0, FS["object_pos"]], bowl[:, 0, FS["object_rot6d"]]], axis=1)
    atomic_save_npz(tmp_path / "bank.npz", o0=o0, features=bowl, fps=np.float64(1 / DT))
    bank = BankSampler(tmp_path / "bank.npz", DT, refiner=ReferenceRefiner(DT, screen_task="bowl"))
    assert len(bank) == 3 and bank.kept_fraction == 0.75
    np.testing.assert_array_equal(bank.features, bowl[[0, 2, 3]])
    bowl[:, -15:, FS["object_pos"]] += np.array([0.5, 0.0, 0.0])
    atomic_save_npz(tmp_path / "none.npz", o0=o0, features=bowl, fps=np.float64(1 / DT))
    with pytest.raises(ValueError, match="references.screen"):
        BankSampler(tmp_path / "none.npz", DT, refiner=ReferenceRefiner(DT, screen_task="bowl"))


@pytest.mark.parametrize("value", [-0.1, 2.0, "0.1", True])
def test_bad_smoothing_names_the_key(value):
    with pytest.raises(RlConfigError, match=r"references\.smooth_s"):
        load_rl_config("tiny", references={"smooth_s": value})


def test_bad_screen_flag_names_the_key():
    with pytest.raises(RlConfigError, match=r"references\.screen"):
        load_rl_config("tiny", references={"screen": "yes"})


class _FakePrior:
    """Prior.load stand-in: demonstrations for every o0, the odd rows of the first ``failing_calls`` calls put
    down outside the bowl's target region (a redraw of 6 failing rows 1, 3, 5 fails again at its row 1, then
    passes)."""

    def __init__(self, failing_calls: int):
        self.task_names = {"pick and place the bowl": "bowl"}
        self.demo, self.failing_calls, self.calls = _demos("bowl")[0], failing_calls, 0

    def fps(self, text):
        return 1 / DT

    def sample(self, text, o0, seed=0):
        x = np.repeat(self.demo[None], len(o0), axis=0)
        if self.calls < self.failing_calls:
            x[1::2, -15:, FS["object_pos"]] += np.array([0.5, 0.0, 0.0])
        self.calls += 1
        return x


@pytest.mark.parametrize("failing_calls, calls, unscreened", [(1, 2, 0), (99, 3, 0)])
def test_the_prior_sampler_queries_again_for_the_references_that_fail(monkeypatch, failing_calls, calls, unscreened):
    from dsr.prior import api
    from dsr.references import PriorSampler, ReferenceRefiner

    fake = _FakePrior(failing_calls)
    monkeypatch.setattr(api.Prior, "load", classmethod(lambda cls, path, device="cpu": fake))
    sampler = PriorSampler("fake.pt", "bowl", DT, refiner=ReferenceRefiner(DT, screen_task="bowl"))
    x = sampler(np.arange(6), np.random.default_rng(0))
    assert x.shape[0] == 6 and fake.calls == calls and sampler.unscreened == unscreened
    assert screen_references(x, "bowl", DT)["ok"].all()  # failures replaced by passing samples of the batch


def test_the_prior_sampler_keeps_and_counts_references_when_none_passes(monkeypatch):
    from dsr.prior import api
    from dsr.references import PriorSampler, ReferenceRefiner

    fake = _FakePrior(99)
    fake.demo = fake.demo.copy()
    fake.demo[-15:, FS["object_pos"]] += np.array([0.5, 0.0, 0.0])  # every sample fails
    monkeypatch.setattr(api.Prior, "load", classmethod(lambda cls, path, device="cpu": fake))
    sampler = PriorSampler("fake.pt", "bowl", DT, refiner=ReferenceRefiner(DT, screen_task="bowl"))
    assert sampler(np.arange(4), np.random.default_rng(0)).shape[0] == 4 and sampler.unscreened == 4
