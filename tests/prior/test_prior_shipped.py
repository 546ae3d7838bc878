"""The shipped prior keeps a floor of fidelity on fresh held-out initial poses: smooth (wrist jerk at most twice
the data's), spatially grounded (first-frame wrist error at most 3 cm) and task-valid (its references meet their
task's success criterion on their own), and it was trained on the demonstrations that `dsr data demos` makes
today."""
import numpy as np
import pytest

torch = pytest.importorskip("torch")

from dsr.cli import main  # noqa: E402


@pytest.fixture(scope="module")
def heldout(tmp_path_factory):
    root = tmp_path_factory.mktemp("heldout")
    assert main(["data", "demos", "--out", str(root), "--seed", "0"]) == 0
    assert main(["data", "augment", "--out", str(root), "--num-per-task", "7", "--seed", "11"]) == 0
    from dsr.prior.dataset import load_augmented

    data = load_augmented(root)
    pick = np.random.default_rng(0).choice(len(data), size=32, replace=False)
    return data.subset(np.sort(pick))


def test_shipped_prior_is_smooth_grounded_and_trained_on_todays_demonstrations(heldout):
    from dsr.assets import find
    from dsr.prior.api import Prior
    from dsr.prior.fingerprint import compare_fingerprints, demo_signatures
    from dsr.prior.metrics import first_frame_wrist_error, jerk_summary

    prior = Prior.load(find("prior"))
    fp = compare_fingerprints(prior.ckpt.get("demo_fingerprint"), demo_signatures(heldout.x, heldout.tasks))
    assert fp["same_demonstrations"], fp
    x = np.empty_like(heldout.x)
    fps = np.empty(len(heldout))
    for k, text in enumerate(sorted(set(heldout.texts))):
        idx = [i for i, t in enumerate(heldout.texts) if t == text]
        x[idx] = prior.sample(text, heldout.o0[idx], seed=k)
        fps[idx] = prior.fps(text)
    js, jd = jerk_summary(x, fps), jerk_summary(heldout.x, heldout.fps)
    assert js["trans_rms"] <= 2.0 * jd["trans_rms"] and js["rot_rms"] <= 2.0 * jd["rot_rms"], (js, jd)
    pos, rot = first_frame_wrist_error(x)
    assert pos.mean() <= 0.03, pos
    from dsr.evaluation.prior_fidelity import task_groups, task_validity

    validity = task_validity(x, task_groups(heldout), lambda i: prior.fps(heldout.texts[i]))
    assert validity["overall"] >= 0.85, validity


def test_shipped_prior_manifest_entry_says_how_it_was_made():
    from dsr.assets import find, load_manifest
    from dsr.prior.checkpoint import load_checkpoint

    entry = load_manifest().entries("prior")[0]
    assert entry.git_commit and not entry.git_commit.endswith("-dirty")
    assert "dsr prior train" in entry.command and f"--profile {entry.profile}" in entry.command
    ck = load_checkpoint(find("prior"))
    assert ck["config"]["profile"] == entry.profile and ck["complete"]


def test_shipped_prior_normalizes_as_its_profile_says(heldout):
    """The checkpoint's statistics are its config's: no position feature is scaled by less than the floor, and
    the rigid keypoints, whose spread is the sensor noise alone, are scaled by it rather than by that noise."""
    from dsr.assets import find
    from dsr.prior.api import Prior
    from dsr.prior.config import load_config
    from dsr.prior.dataset import POSITION_FEATURES

    prior = Prior.load(find("prior"))
    floor = prior.cfg.train.position_std_floor_m
    assert floor == load_config(prior.cfg.profile).train.position_std_floor_m
    std = prior.norm.feat_std[POSITION_FEATURES]
    assert std.min() >= floor
    if floor > 0:
        rigid = heldout.x.reshape(-1, heldout.x.shape[-1]).std(0)[POSITION_FEATURES] < 0.2 * floor
        assert rigid.any() and np.all(std[rigid] == floor)
