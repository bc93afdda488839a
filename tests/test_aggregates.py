"""rliable's aggregates (IQM, probability of improvement, performance profile, the stratified bootstrap): values
worked out by hand on tiny matrices, and rliable 1.2.0's own outputs on the same inputs.

The reference constants were computed with rliable 1.2.0 (numpy 2.4.6, scipy 1.17.1, arch 7.2.0, pandas 2.x) in a
separate environment: ``numpy.random.seed(seed)``, then ``rliable.library.get_interval_estimates`` with
``metrics.aggregate_iqm`` or ``metrics.probability_of_improvement`` and ``create_performance_profile``, at the
number of resamples named beside each constant."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy import stats

from probe.experiments import report
from probe.stats import aggregates as ag

# two small matrices with scores off any grid, so that the percentile interpolation is exercised
C = np.array([[12.5, 71.25, 3.0], [48.0, 66.5, 9.75], [33.3, 90.1, 0.5], [27.0, 55.5, 14.2], [41.9, 80.0, 6.6],
              [18.4, 62.2, 1.1]])
D = np.array([[10.0, 60.0, 5.5], [22.2, 77.7, 0.0], [35.0, 58.1, 2.4], [15.5, 49.9, 11.0]])
# two on the 5-point grid of 20-episode success rates, with an unequal number of runs
A = np.array([[10., 55., 90.], [0., 35., 100.], [25., 40., 85.], [5., 60., 95.]])
B = np.array([[0., 50., 80.], [15., 20., 100.], [5., 45., 70.], [0., 30., 90.], [10., 65., 75.]])

RLIABLE = {
    # seed 7; IQM and P(C > D) over 3,000 resamples, D's profile at taus (0, 5, 20, 60) over 500
    "iqm_C": (32.27499999999999, [26.18925, 38.8]),
    "poi_CD": (0.6805555555555557, [0.4583333333333333, 0.8611111111111112]),
    "profile_D": ([0.9166666666666666, 0.8333333333333334, 0.5, 0.08333333333333333],
                  [0.75, 0.6666666666666666, 0.3333333333333333, 0.0], [1.0, 1.0, 0.6666666666666666, 0.25]),
    # seed 0; IQM and P(A > B) over 5,000 resamples, A's profile at taus (0, 10, 25, 50, 75, 90, 99) over 2,000
    "iqm_A": (50.0, [42.5, 56.666666666666664]),
    "iqm_B": (42.22222222222222, [34.44444444444444, 50.0]),
    "poi_AB": (0.65, [0.43333333333333335, 0.85]),
    "profile_A": ([0.9166666666666666, 0.75, 0.6666666666666666, 0.5, 0.3333333333333333, 0.16666666666666666,
                   0.08333333333333333],
                  [0.75, 0.6666666666666666, 0.6666666666666666, 0.3333333333333333, 0.3333333333333333, 0.0, 0.0],
                  [1.0, 0.9166666666666666, 0.6666666666666666, 0.6666666666666666, 0.3333333333333333,
                   0.3333333333333333, 0.25]),
    # seed 0, the defaults (50,000 resamples; the profile 2,000 over taus 0..100): S1b's committed trials, step 5000
    "s1b_iqm_carl": (7.625, [0.625, 21.0]),
    "s1b_poi": (0.6421875, [0.58125, 0.702734375]),
    "s1b_profile_carl": {0: (0.4, 0.3, 0.5), 5: (0.35, 0.25, 0.45), 50: (0.275, 0.1875, 0.3625),
                         99: (0.15, 0.0875, 0.225), 100: (0.0, 0.0, 0.0)},
}


def test_iqm_by_hand():
    # 8 scores: int(0.25 * 8) = 2 cut from each end, the mean of 3, 4, 5, 6
    assert ag.iqm(np.arange(1, 9).reshape(8, 1)) == 4.5
    assert ag.iqm(np.arange(1, 9).reshape(4, 2)) == 4.5  # pooled over runs x tasks, not per task
    # 10 scores: int(2.5) = 2 cut from each end (whole scores): the mean of 0, 1, 2, 3, 50, 60
    scores = np.array([[1000, 0, 3, 50, 0], [0, 70, 1, 2, 60]])
    assert ag.iqm(scores) == pytest.approx(116 / 6)
    assert ag.iqm(scores) == pytest.approx(stats.trim_mean(scores, 0.25, axis=None))


def test_probability_of_improvement_by_hand():
    # one task: X = (1, 3) against Y = (2, 2): of the 4 pairs X wins 2
    assert ag.probability_of_improvement([[1], [3]], [[2], [2]]) == 0.5
    # X = (2, 3) against Y = (2, 1): a tie (a half) and three wins, 3.5 / 4; a second task X loses every pair
    x, y = np.array([[2, 0], [3, 0]]), np.array([[2, 1], [1, 1]])
    assert ag.probability_of_improvement(x[:, :1], y[:, :1]) == 0.875
    assert ag.probability_of_improvement(x, y) == pytest.approx((0.875 + 0.0) / 2)
    assert ag.probability_of_improvement(x, x) == 0.5 and ag.probability_of_improvement(y, x) == pytest.approx(
        1 - ag.probability_of_improvement(x, y))
    # the Mann-Whitney U statistic over n_x * n_y, task by task
    u = stats.mannwhitneyu(C[:, 1], D[:, 1], alternative="greater").statistic / (6 * 4)
    assert ag.probability_of_improvement(C[:, 1:2], D[:, 1:2]) == pytest.approx(u)
    with pytest.raises(ValueError, match="same tasks"):
        ag.probability_of_improvement(C, D[:, :2])


def test_profile_by_hand():
    # four scores 0, 50, 100, 25: above 0 three, above 25 two (strictly), above 99 one, above 100 none
    assert ag.score_profile([[0, 50], [100, 25]], [0, 25, 99, 100]).tolist() == [0.75, 0.5, 0.25, 0.0]


def test_bootstrap_by_hand():
    # two runs of one task, 0 and 10: a resample's IQM (no cut of 2 scores) is 0, 5 or 10 with chances 1/4, 1/2,
    # 1/4, so the 2.5 and 97.5 percentiles are 0 and 10
    r = ag.iqm_interval([[0.0], [10.0]], reps=4000)
    assert r["iqm"] == 5.0 and r["ci"] == [0.0, 10.0] and (r["runs"], r["tasks"]) == (2, 1)
    # one run: every resample is the data, the interval is the point
    assert ag.iqm_interval([[3.0, 7.0]], reps=200)["ci"] == [5.0, 5.0]
    assert ag.improvement_interval([[1.0]], [[0.0]], reps=200)["ci"] == [1.0, 1.0]
    # constant scores
    prof = ag.profile_interval(np.full((3, 2), 40.0), [0, 40, 50], reps=100)
    assert prof["fraction"] == prof["ci_low"] == prof["ci_high"] == [1.0, 0.0, 0.0]


def test_the_bootstrap_resamples_seeds_within_each_task():
    idx = ag.stratified_indices(np.random.RandomState(0), 4, 3, 50)
    assert idx.shape == (50, 4, 3) and idx.min() == 0 and idx.max() == 3
    scores = np.array([[0, 10, 20], [1, 11, 21], [2, 12, 22], [3, 13, 23]])
    resampled = scores[idx, np.arange(3)]
    for task in range(3):  # a task's column holds only that task's scores, each cell drawn on its own
        assert set(resampled[:, :, task].ravel()) <= set(scores[:, task])
    assert len({tuple(row) for row in resampled.reshape(-1, 3) % 10}) > 4


@pytest.mark.parametrize("name, scores, seed, reps", [("iqm_C", C, 7, 3000), ("iqm_A", A, 0, 5000),
                                                      ("iqm_B", B, 0, 5000)])
def test_iqm_interval_equals_rliable(name, scores, seed, reps):
    r = ag.iqm_interval(scores, reps=reps, seed=seed)
    assert r["iqm"] == pytest.approx(RLIABLE[name][0]) and r["ci"] == pytest.approx(RLIABLE[name][1])


@pytest.mark.parametrize("name, x, y, seed, reps", [("poi_CD", C, D, 7, 3000), ("poi_AB", A, B, 0, 5000)])
def test_improvement_interval_equals_rliable(name, x, y, seed, reps):
    r = ag.improvement_interval(x, y, reps=reps, seed=seed)
    assert r["probability"] == pytest.approx(RLIABLE[name][0]) and r["ci"] == pytest.approx(RLIABLE[name][1])
    assert (r["runs_x"], r["runs_y"], r["tasks"]) == (len(x), len(y), 3)


@pytest.mark.parametrize("name, scores, taus, seed, reps", [
    ("profile_D", D, [0.0, 5.0, 20.0, 60.0], 7, 500), ("profile_A", A, [0, 10, 25, 50, 75, 90, 99], 0, 2000)])
def test_profile_interval_equals_rliable(name, scores, taus, seed, reps):
    r = ag.profile_interval(scores, taus, reps=reps, seed=seed)
    fraction, lo, hi = RLIABLE[name]
    assert r["fraction"] == pytest.approx(fraction) and r["ci_low"] == pytest.approx(lo)
    assert r["ci_high"] == pytest.approx(hi)


def _by_arm(trials):
    out = {}
    for t in trials:
        out.setdefault(t["arm"], []).append(t)
    return out


def test_s1b_report_aggregates_equal_rliable_on_the_committed_trials():
    """The report's hook on S1b's committed per-seed files, at the defaults, against rliable's numbers."""
    trials = report.find_trials(["studies/s1b-hgcbc100-carl/trials"])
    agg = report.task_aggregates(_by_arm(trials), 5000, ("hgcbc+carl", "hgcbc-rep100"))
    carl = agg["iqm"]["hgcbc+carl"]
    assert [carl["iqm"], *carl["ci"]] == pytest.approx([RLIABLE["s1b_iqm_carl"][0], *RLIABLE["s1b_iqm_carl"][1]])
    assert (carl["runs"], carl["tasks"]) == (16, 5)
    assert agg["iqm"]["hgcbc-rep100"]["iqm"] == 0.0  # most of its 80 cells are 0 %
    [poi] = agg["improvement"]
    assert (poi["a"], poi["b"]) == ("hgcbc+carl", "hgcbc-rep100")
    assert [poi["probability"], *poi["ci"]] == pytest.approx([RLIABLE["s1b_poi"][0], *RLIABLE["s1b_poi"][1]])
    prof = agg["profile"]["hgcbc+carl"]
    for tau, (f, lo, hi) in RLIABLE["s1b_profile_carl"].items():
        assert prof["tau"][tau] == tau
        assert (prof["fraction"][tau], prof["ci_low"][tau], prof["ci_high"][tau]) == pytest.approx((f, lo, hi))
    assert agg["tasks"]["hgcbc+carl"] == [1, 2, 3, 4, 5] and agg["step"] == 5000


def _trial(root, arm, seed, tasks):
    d = root / arm / f"seed{seed}"
    d.mkdir(parents=True)
    (d / "trial.json").write_text(json.dumps({"status": "done", "arm": arm, "seed": seed, "steps": 20,
                                              "batch_size": 16}))
    rows = [{"task_id": k, "success": v} for k, v in tasks.items()]
    (d / "eval_step20.json").write_text(json.dumps({"step": 20, "tasks": rows,
                                                    "overall_success": sum(tasks.values()) / max(len(tasks), 1)}))


def test_report_writes_the_aggregates_the_profile_and_leaves_a_seed_with_a_missing_task_out(tmp_path):
    for seed, (x, y) in enumerate([(0.2, 0.1), (0.6, 0.3), (0.4, 0.4)]):
        _trial(tmp_path / "t", "carl", seed, {1: x, 2: 1.0 - x})
        _trial(tmp_path / "t", "base", seed, {1: y, 2: 1.0 - y})
    _trial(tmp_path / "t", "base", 3, {1: 0.5})  # no task 2: not in base's matrix
    out = report.write_report([tmp_path / "t"], tmp_path / "out", ("carl", "base"), title="hand")
    agg = out["report"]["aggregates"]
    assert agg["seeds"] == {"base": [0, 1, 2], "carl": [0, 1, 2]} and agg["tasks"]["carl"] == [1, 2]
    # carl's six scores 20, 80, 60, 40, 40, 60: int(1.5) = 1 cut from each end, the mean of 40, 40, 60, 60
    assert agg["iqm"]["carl"]["iqm"] == pytest.approx(50.0)
    [poi] = agg["improvement"]
    assert poi["probability"] == pytest.approx(ag.probability_of_improvement(
        [[20, 80], [60, 40], [40, 60]], [[10, 90], [30, 70], [40, 60]]))
    assert (tmp_path / "out" / "profile.png").stat().st_size > 0 and tmp_path / "out" / "profile.png" in out["paths"]
    saved = json.loads((tmp_path / "out" / "report.json").read_text())
    assert saved["aggregates"]["iqm"]["carl"]["iqm"] == pytest.approx(50.0)
    text = (tmp_path / "out" / "report.md").read_text()
    assert "## Aggregates over seeds × tasks (step 20; rliable's definitions)" in text
    assert "| carl | 50.0 |" in text and "P(carl > base)" in text and "decide nothing" in text


def test_no_pair_without_compare_is_every_pair_and_no_tasks_means_no_aggregates(tmp_path):
    for seed in (0, 1):
        for arm, v in (("a", 0.1), ("b", 0.4), ("c", 0.7)):
            _trial(tmp_path / "t", arm, seed, {1: v + 0.1 * seed})  # every run of a below every run of b, ...
    agg = report.build_report(report.find_trials([tmp_path / "t"]))["aggregates"]
    assert [(p["a"], p["b"]) for p in agg["improvement"]] == [("a", "b"), ("a", "c"), ("b", "c")]
    assert [p["probability"] for p in agg["improvement"]] == [0.0, 0.0, 0.0]
    for seed in (0, 1):
        _trial(tmp_path / "m", "loss", seed, {})
    rep = report.build_report(report.find_trials([tmp_path / "m"]))
    assert rep["aggregates"] is None and "Aggregates" not in report.report_markdown(rep, "m")


def test_the_paper_cell_of_an_arm_with_overrides_names_the_papers_agent():
    """S1b's rep_dim-100 HGCBC is read against the paper's HGCBC at the paper's rep_dim: the cell says so."""
    trials = report.find_trials(["studies/s1b-hgcbc100-carl/trials"])
    rep = report.build_report(trials, ("hgcbc+carl", "hgcbc-rep100"),
                              {"hgcbc-rep100": (0.0, 0.0), "hgcbc+carl": (13.6, 1.8)})
    assert rep["arm_settings"] == {"hgcbc+carl": {"target": "hgcbc+carl", "overrides": {}},
                                   "hgcbc-rep100": {"target": "hgcbc", "overrides": {"rep_dim": 100}}}
    rows: dict[str, str] = {}
    for line in report.report_markdown(rep, "s1b").splitlines():  # the summary table's row: each arm's first
        if line.startswith("| hgcbc"):
            rows.setdefault(line.split(" | ")[0], line)
    assert rows["| hgcbc+carl"].endswith("| 13.6 ± 1.8 |")
    assert "0.0 ± 0.0 (the paper's hgcbc at the settings of its table" in rows["| hgcbc-rep100"]
    assert "this arm sets rep\\_dim = 100" in rows["| hgcbc-rep100"]
