"""probe.stats: the t interval, the seed-paired difference and the verdict words, by hand."""

from __future__ import annotations

import math

import numpy as np
import pytest

from probe.stats import intervals, paired, verdicts


def test_t_interval_by_hand():
    """[1, 2, 3]: mean 2, sd 1, sem 1/√3, t(0.975, 2) = 4.302653 -> 2 ± 2.484138."""
    r = intervals.t_interval([1.0, 2.0, 3.0])
    half = 4.302652729911275 / math.sqrt(3)
    assert r["ci"] == pytest.approx([2 - half, 2 + half]) and r["half_width"] == pytest.approx(half)
    assert r["n"] == 3 and r["mean"] == 2.0 and r["sd"] == 1.0
    assert intervals.t_interval([5.0])["ci"] == [None, None]  # one seed: no interval
    assert intervals.t_interval([0.5, 0.5, 0.5])["ci"] == [0.5, 0.5]  # all equal: zero width
    assert intervals.t_interval([1.0, float("nan"), None, 3.0])["ci"] == pytest.approx([2 - 12.7062047, 2 + 12.7062047])
    assert intervals.t_interval([])["n"] == 0 and intervals.CONFIDENCE == 0.95


def test_paired_t_pairs_common_seeds():
    """A − B over the seeds both have, in the given order; one seed: no interval."""
    d = paired.paired_t({"0": 0.3, "1": 0.7, "2": 9.0}, {"0": 0.1, "1": 0.3}, order=int)
    assert d["diffs"] == pytest.approx({"0": 0.2, "1": 0.4}) and d["n"] == 2 and d["mean"] == pytest.approx(0.3)
    assert d["ci"] == pytest.approx([0.3 - 12.706204736 * 0.1, 0.3 + 12.706204736 * 0.1])
    assert paired.paired_t({0: 1.0}, {0: 0.5})["ci"] is None
    assert list(paired.differences({2: 1.0, 0: 3.0}, {0: 1.0, 2: 0.0})) == [0, 2]


def test_paired_difference_t_and_bootstrap():
    """report's form: the paired t interval equals the t interval of the differences on these seeds; the
    bootstrap interval lies around the mean; equal differences collapse both intervals; one seed none."""
    a = {0: 10.0, 1: 30.0, 2: 20.0, 3: 45.0}
    b = {0: 5.0, 1: 10.0, 2: 22.0, 3: 25.0, 9: 0.0}
    d = paired.paired_difference(a, b)
    assert d["seeds"] == [0, 1, 2, 3] and d["differences"] == [5.0, 20.0, -2.0, 20.0] and d["mean"] == 10.75
    assert d["t_ci"] == pytest.approx(intervals.t_interval(d["differences"])["ci"])
    assert d["bootstrap_ci"][0] < d["mean"] < d["bootstrap_ci"][1]
    assert paired.paired_difference({0: 2.0, 1: 3.0}, {0: 1.0, 1: 2.0})["t_ci"] == [1.0, 1.0]
    one = paired.paired_difference({0: 2.0}, {0: 1.0})
    assert one["t_ci"] == one["bootstrap_ci"] == [None, None] and one["mean"] == 1.0
    assert np.isfinite(d["bootstrap_ci"]).all()


def test_verdict_words():
    """Each reading of an interval against 0 and the paper's effect."""
    assert verdicts.read([1.0, 5.0], 10.0, "A", "B") == "A better than B (interval excludes 0)"
    assert verdicts.read([-5.0, -1.0], 10.0, "A", "B") == "A worse than B (interval excludes 0)"
    assert verdicts.read([-3.0, 12.0], 10.0, "A", "B").startswith("uninformative")
    assert verdicts.read([-3.0, 4.0], 10.0, "A", "B").startswith("no effect of the paper's size")
    assert verdicts.read([-3.0, 4.0], None, "A", "B").startswith("no difference resolved")
    assert verdicts.read([0.0, 0.0], 10.0, "A", "B").startswith("degenerate")
    assert verdicts.read([None, None], 10.0, "A", "B").startswith("no interval")
    signs = [verdicts.sign(c) for c in ([0.1, 1], [-1, -0.1], [-1, 1], [0.0, 1], None, [None, None])]
    assert signs == [1, -1, 0, 0, None, None]
    assert verdicts.covers([-1, 1], 1.0) and not verdicts.covers([-1, 1], 1.5) and not verdicts.covers(None, 0)
    assert [verdicts.reference_reading(c) for c in ([0.01, 0.2], [-0.3, -0.1], [-0.1, 0.1], None, [0.0, 0.0])] == [
        "reference better", "other better", "not shown", "too few seeds", "not shown"]


@pytest.mark.parametrize("steps, batch, words", [
    (5000, 256, "at 0.5 % of the paper's steps (5,000 x 256 against 1,000,000 x 1,024; 0.12 % of its samples)"),
    (17000, 256, "at 1.7 % of the paper's steps (17,000 x 256 against 1,000,000 x 1,024; 0.43 % of its samples)"),
    (1_000_000, 1024,
     "at 100 % of the paper's steps (1,000,000 x 1,024 against 1,000,000 x 1,024; 100 % of its samples)"),
])
def test_budget_label_names_the_ratio_of_steps_and_of_samples(steps, batch, words):
    from probe.stats import verdicts

    assert verdicts.budget_label(steps, batch, 1_000_000, 1024) == words


def test_every_reading_carries_the_budget_it_was_reached_at():
    from probe.stats import verdicts

    budget = verdicts.budget_label(5000, 256, 1_000_000, 1024)
    for ci in [(1.0, 2.0), (-2.0, -1.0), (-1.0, 20.0), (-1.0, 5.0), (3.0, 3.0), None]:
        text = verdicts.read(ci, 18.9, "a", "b", budget)
        assert text.endswith(", " + budget), text
    assert verdicts.read((-1.0, 5.0), 18.9, "a", "b") == verdicts.NOT_THE_PAPERS_SIZE
