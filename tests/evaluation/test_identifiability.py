"""The identifiability probe (dsr.evaluation.identifiability): known answers on synthetic windows, and a rollout
of a tiny student that records its window, e and z."""
from __future__ import annotations

import numpy as np
import pytest


def _rows(num_instances=120, per=6, seed=0):
    """Windows (R, 4, 3) whose first feature carries e[0] at every step and nothing of e[1]; z = [2 e0, e1]."""
    rng = np.random.default_rng(seed)
    e_inst = rng.uniform(-1, 1, (num_instances, 2))
    inst = np.tile(np.arange(num_instances), per)
    e = e_inst[inst]
    window = rng.normal(0, 1, (len(inst), 4, 3))
    window[:, :, 0] = e[:, :1] + 0.02 * rng.normal(0, 1, (len(inst), 4))
    z = np.stack([2 * e[:, 0], e[:, 1]], axis=1)
    touch = np.arange(len(inst)) % 2 == 0
    return {"window": window.astype(np.float16), "e": e, "z": z, "z_hat": z.copy(), "touch": touch,
            "instance": inst}


@pytest.mark.parametrize("model, epochs", [("mlp", 30), ("gru", 150)])
def test_the_probe_reads_what_the_window_carries_and_nothing_else(model, epochs):
    from dsr.evaluation.identifiability import probe_windows

    r = probe_windows(_rows(), model=model, hidden=16, epochs=epochs)
    assert list(r.r2) == ["e0", "e1"] and r.instances == 120 and r.held_out_instances == 36
    assert r.r2["e0"] > 0.9 and r.r2_contact["e0"] > 0.9
    assert r.r2["e1"] < 0.2
    # z = [2 e0, e1]: only e1's column (variance v) stays unexplained, an MSE of v / 2 over z's mean variance
    # 2.5 v: z_rel ~ 0.2
    assert 0.1 < r.probe_z_rel < 0.3
    assert r.student_z_rel == 0.0 and r.student_z_rel_contact == 0.0  # z_hat = z


def test_the_probe_refuses_mismatched_rows_and_a_split_without_training_instances():
    from dsr.evaluation.identifiability import probe_windows, write_identifiability_table

    rows = _rows(num_instances=10, per=2)
    with pytest.raises(ValueError, match="expected window"):
        probe_windows({**rows, "e": rows["e"][:-1]})
    with pytest.raises(ValueError, match="lack"):
        probe_windows({k: v for k, v in rows.items() if k != "touch"})
    with pytest.raises(ValueError, match="held_out"):
        probe_windows(rows, held_out=1.0)
    with pytest.raises(ValueError, match="epochs >= 1 and hidden >= 1"):
        probe_windows(rows, epochs=0)
    with pytest.raises(ValueError, match="model must be"):
        probe_windows(rows, model="transformer")
    one = {k: v[rows["instance"] == 0] for k, v in rows.items()}
    with pytest.raises(ValueError, match="no training or no held-out"):
        probe_windows(one)
    with pytest.raises(ValueError, match="no results"):
        write_identifiability_table([])


def test_a_tiny_student_rollout_records_its_window_e_and_z(tiny_full_teacher, tmp_path):
    from dsr.evaluation.identifiability import collect_windows, probe_windows, write_identifiability_table
    from dsr.student.config import load_student_config
    from dsr.student.distill import distill
    from dsr.student.models import HISTORY_LEN, PROPRIO_DIM

    student = distill(load_student_config("tiny", num_envs=3, iterations=1), tmp_path / "s",
                      teacher=tiny_full_teacher, progress=False)
    with pytest.raises(ValueError, match="expected a Full student"):
        collect_windows(tiny_full_teacher, {}, num_envs=4)
    with pytest.raises(ValueError, match="randomize must be"):
        collect_windows(student, {}, randomize="robot", num_envs=4)
    for randomize in ("all", "object"):
        rows = collect_windows(student, {}, randomize=randomize, num_envs=4, stride=20)
        n = len(rows["e"])
        assert n % 4 == 0 and n > 0
        assert rows["window"].shape == (n, HISTORY_LEN, PROPRIO_DIM) and rows["z"].shape == rows["z_hat"].shape
        assert np.isfinite(rows["window"].astype(np.float32)).all()
        assert sorted(np.unique(rows["instance"])) == [0, 1, 2, 3]
        # each instance keeps one e over its first episode, and the instances draw different objects
        for i in range(4):
            assert np.ptp(rows["e"][rows["instance"] == i], axis=0).max() == 0.0
        assert np.ptp(rows["e"][:, 0]) > 0.0  # the mass is drawn under both settings
    r = probe_windows(rows, model="mlp", hidden=8, epochs=1, randomize="object")
    md = write_identifiability_table([r], tmp_path / "t.md")
    assert "| object | mlp |" in md and (tmp_path / "t.md").read_text() == md
