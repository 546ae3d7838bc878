"""The contact-chatter diagnostic (dsr.evaluation.contact_chatter): its statistics on sequences with known
answers, and a rollout that reads the same substeps both ways."""
from __future__ import annotations

import numpy as np
import pytest


def test_chatter_stats_count_flips_gaps_blips_and_f1_on_a_known_sequence():
    from dsr.evaluation.contact_chatter import chatter_stats

    seq = np.array([1, 0, 1, 1, 0, 0, 1, 0, 0, 1], dtype=bool)  # gap at 1, blip at 6; flips 6 of 9 steps
    b = seq[:, None, None]
    s = chatter_stats(b, "x")
    assert s.contact_share == pytest.approx(0.5)
    assert s.flips == pytest.approx(6 / 9)
    assert s.one_step_gaps == pytest.approx(1 / 10) and s.one_step_blips == pytest.approx(1 / 10)
    assert s.student_f1 is None
    assert s.student_f1 is None and s.errors_at_flips is None
    assert chatter_stats(b, predicted=b).student_f1 == 1.0
    shifted = np.roll(seq, 1)[:, None, None]  # a one-step lag: tp 2, fp 3, fn 3, every error beside a flip
    lagged = chatter_stats(b, predicted=shifted)
    assert lagged.student_f1 == pytest.approx(4 / 10) and lagged.errors_at_flips == 1.0
    held = np.array([0, 0, 0, 1, 1, 1, 1, 0, 0, 0], dtype=bool)[:, None, None]
    always = np.ones_like(held)  # wrong at steps 0, 1, 2, 7, 8, 9; of those only 2 and 7 are beside a flip
    assert chatter_stats(held, predicted=always).errors_at_flips == pytest.approx(2 / 6)
    steady = np.ones((5, 2, 3), dtype=bool)
    s = chatter_stats(steady)
    assert (s.flips, s.one_step_gaps, s.one_step_blips, s.contact_share) == (0.0, 0.0, 0.0, 1.0)
    with pytest.raises(ValueError, match="expected"):
        chatter_stats(np.ones((2, 1, 1), dtype=bool))
    with pytest.raises(ValueError, match="differ"):
        chatter_stats(steady, predicted=steady[:, :1])


def test_a_rollout_reads_both_ways_and_the_mean_smooths_what_it_reads(tiny_full_teacher, tmp_path):
    from dsr.evaluation.contact_chatter import contact_chatter, write_chatter_table

    stats = contact_chatter(tiny_full_teacher, {}, randomization=False, num_envs=2)
    assert [s.reading for s in stats] == ["last", "mean"]
    for s in stats:
        assert 0.0 <= s.contact_share <= 1.0 and 0.0 <= s.flips <= 1.0 and s.student_f1 is None
        assert s.one_step_gaps + s.one_step_blips <= s.flips + 1e-12  # each is two flips of one step
    md = write_chatter_table(stats, tmp_path / "c.md")
    assert "\n| last | " in md and "\n| mean | " in md and (tmp_path / "c.md").read_text() == md
    with pytest.raises(ValueError, match="num_envs must be >= 1"):
        contact_chatter(tiny_full_teacher, {}, num_envs=0)
