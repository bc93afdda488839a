"""The statistics of probe neighbours against hand computations on tiny constructed cases: the
trajectory-clustered bootstrap, the leakage exclusion, precision@k, paired differences, the
oracle gap fraction, the seed summary, and the oracle on a constructed motion (N1's decision rule:
tests/test_n1_rule.py)."""

from __future__ import annotations

import numpy as np
import pytest

from probe.analysis.neighbours import stats as ns
from probe.stats import clustered as cl


def test_clustered_bootstrap_on_a_hand_made_example():
    """Trajectory A holds two references (agreement 1, 1), B one (0). The estimate is the mean
    over references, 2/3 (not the mean of trajectory means, 1/2). Resampling two trajectories
    gives AA (mean 1) with probability 1/4, AB or BA (2/3) with 1/2, BB (0) with 1/4, so the
    2.5 % and 97.5 % percentiles are 0 and 1, and the bootstrap standard error is the sd of
    that three-point distribution."""
    r = cl.cluster_mean(np.array([1.0, 1.0, 0.0]), np.array([7, 7, 9]), method="percentile")
    assert r["estimate"] == pytest.approx(2 / 3) and r["clusters"] == 2 and r["n"] == 3
    assert (r["low"], r["high"]) == (0.0, 1.0) and r["method"] == "percentile"
    values, probs = np.array([1.0, 2 / 3, 0.0]), np.array([0.25, 0.5, 0.25])
    sd = np.sqrt(probs @ values ** 2 - (probs @ values) ** 2)
    assert r["standard_error"] == pytest.approx(sd, rel=0.03)


def test_clustering_widens_the_interval_as_trajectories_are_the_unit():
    """Four trajectories of five identical references each (1, 0, 1, 0): clustered, the
    bootstrap standard error is sd(trajectory means, ddof 0) / sqrt(4) = 0.5 / 2 = 0.25; treating
    the 20 references as independent it would be 0.5 / sqrt(20) = 0.112."""
    values = np.repeat([1.0, 0.0, 1.0, 0.0], 5)
    clustered = cl.cluster_mean(values, np.repeat([0, 1, 2, 3], 5))
    independent = cl.cluster_mean(values, np.arange(20))
    assert clustered["estimate"] == independent["estimate"] == 0.5
    assert clustered["standard_error"] == pytest.approx(0.25, rel=0.05)
    assert independent["standard_error"] == pytest.approx(0.5 / np.sqrt(20), rel=0.05)
    assert clustered["high"] - clustered["low"] > 1.8 * (independent["high"] - independent["low"])
    assert clustered["method"] == "BCa"


def test_bootstrap_edge_cases():
    one = cl.cluster_mean(np.array([0.2, 0.4]), np.array([3, 3]))
    assert one["estimate"] == pytest.approx(0.3) and one["low"] is None and one["clusters"] == 1
    same = cl.cluster_mean(np.array([0.5, 0.5, 0.5, 0.5]), np.array([0, 0, 1, 1]))
    assert (same["low"], same["high"], same["method"]) == (0.5, 0.5, "degenerate")
    nan = cl.cluster_mean(np.array([np.nan, 1.0, 0.0, np.nan]), np.array([0, 0, 1, 1]))
    assert nan["n"] == 2 and nan["left_out"] == 2 and nan["estimate"] == 0.5
    empty = cl.cluster_mean(np.array([np.nan]), np.array([0]))
    assert empty["estimate"] is None and empty["n"] == 0


def test_leakage_exclusion_on_a_constructed_overlap():
    """Two trajectories of 20 states (rows 0-19, 20-39), windows of 4 steps cut at the end. The
    reference's window is [10, 14]: rows 12 ([12, 16]) and 7 ([7, 11]) overlap it; rows 3
    ([3, 7]) and 19 ([19, 19], cut at the end) do not, but share its trajectory; row 25
    ([25, 29]) is clean; -1 is no neighbour."""
    starts = np.arange(40)
    ends = np.where(starts < 20, 19, 39)
    goals = np.minimum(starts + 4, ends)
    trajectory = ends
    rows = np.array([12, 3, 25, 7, 19, -1])
    excluded, overlapping = ns.leaked(starts, goals, trajectory, 10, rows)
    assert overlapping.tolist() == [True, False, False, True, False, False]
    assert excluded.tolist() == [True, True, False, True, True, False]
    # a window that merely touches the reference's last state overlaps: [14, 18] shares state 14
    assert ns.leaked(starts, goals, trajectory, 10, np.array([14, 15]))[1].tolist() == [True, False]


def test_agreement_excludes_leaked_neighbours():
    """label_statistics on constructed labels: the reference (row 10) has neighbours 12
    (overlap, labelled), 3 (same trajectory, labelled), 25 (clean, labelled), 30 (clean, not
    labelled): agreement 1/2, not 3/4; 2 of its 4 neighbours excluded, 1 of them overlapping."""
    from probe.analysis.neighbours.labels import LABELS, SegmentLabels
    from probe.analysis.neighbours.study import label_statistics

    starts = np.arange(40)
    ends = np.where(starts < 20, 19, 39)
    goals = np.minimum(starts + 4, ends)
    labels = np.zeros((40, len(LABELS)), bool)
    j = LABELS.index("backward-walk")
    labels[[10, 12, 3, 25, 33], j] = True
    seg = SegmentLabels(starts, goals, labels.astype(float), labels)
    neighbours = np.array([[12, 3, 25, 30], [33, 30, -1, -1]])  # reference 10, and reference 33 (2 found)
    entry, per_ref = label_statistics(seg, "backward-walk", np.array([10, 33]), neighbours, ends,
                                      np.array([0, 1]), 0.1, (10, neighbours[0]))
    # reference 33 ([33, 37], trajectory 1): 33 is itself (overlap), 30 ([30, 34]) overlaps: nothing clean
    assert per_ref[0] == 0.5 and np.isnan(per_ref[1])
    assert entry["agreement"] == 0.5 and entry["agreement_with_leaked"] == 0.75
    assert entry["excluded"] == dict(total=4, overlapping=3, same_trajectory_only=1, neighbours=6, per_reference=2.0)
    assert entry["mean"] == 0.5 and entry["references_left_out"] == 1 and entry["per_reference"] == [0.5, None]
    # precision@k of reference 10: rank 1 excluded (None), rank 2 excluded, rank 3 clean+labelled 1, rank 4 1/2
    assert entry["precision_at_k"] == [None, None, 1.0, 0.5]


def test_precision_at_k_by_hand():
    labelled = np.array([[1, 0, 1, 1], [1, 1, 1, 0]], bool)
    clean = np.array([[1, 1, 0, 1], [0, 0, 1, 1]], bool)
    p = ns.precision_at_k(labelled, clean)
    np.testing.assert_allclose(p[0], [1, 0.5, 0.5, 2 / 3])
    assert np.isnan(p[1, :2]).all() and p[1, 2] == 1.0 and p[1, 3] == 0.5


def test_paired_difference_and_gap_fraction_by_hand():
    """random 0.2, 0.2, 0.4; oracle 0.8, 0.6, 0.8; method 0.5, 0.4, 0.4 (one reference per
    trajectory): method − random = mean(0.3, 0.2, 0) = 1/6; the gap closed = (1/6) / mean(0.6,
    0.4, 0.4) = (1/6) / (7/15) = 5/14."""
    random, oracle, method = np.array([0.2, 0.2, 0.4]), np.array([0.8, 0.6, 0.8]), np.array([0.5, 0.4, 0.4])
    clusters = np.array([0, 1, 2])
    d = cl.paired_difference(method, random, clusters)
    assert d["estimate"] == pytest.approx(1 / 6) and d["n"] == 3
    g = cl.gap_fraction(method, random, oracle, clusters)
    assert g["estimate"] == pytest.approx(5 / 14) and g["n"] == 3
    assert g["low"] <= g["estimate"] <= g["high"]
    # a reference undefined for one method leaves the pair out
    d2 = cl.paired_difference(np.array([0.5, np.nan, 0.4]), random, clusters)
    assert d2["n"] == 2 and d2["estimate"] == pytest.approx(0.15)


def test_seed_summary_and_t_interval():
    """Per-reference differences of 3 seeds on 4 references: the pooled estimate is the mean of
    the per-reference seed means over references defined in every seed; the t interval over
    the seed means is mean ± t(0.975, 2) * sd / sqrt(3)."""
    seeds = [np.array([0.1, 0.2, 0.0, np.nan]), np.array([0.3, 0.0, 0.0, 0.5]), np.array([0.2, 0.1, 0.3, 0.1])]
    r = ns.pooled_over_seeds(seeds, np.array([0, 0, 1, 2]))
    assert r["pooled"]["n"] == 3 and r["pooled"]["estimate"] == pytest.approx(np.mean([0.2, 0.1, 0.1]))
    assert r["per_seed"] == pytest.approx([0.1, 0.2, 0.175])
    m, sd = np.mean([0.1, 0.2, 0.175]), np.std([0.1, 0.2, 0.175], ddof=1)
    half = 4.302652729911275 * sd / np.sqrt(3)
    t = r["t_over_seeds"]
    assert t["mean"] == pytest.approx(m) and (t["low"], t["high"]) == pytest.approx((m - half, m + half))


def _upright_quat(yaw: np.ndarray) -> np.ndarray:
    """MuJoCo wxyz quaternions of a torso upright and turned by ``yaw`` about z."""
    return np.stack([np.cos(yaw / 2), np.zeros_like(yaw), np.zeros_like(yaw), np.sin(yaw / 2)], axis=1)


def test_oracle_on_a_constructed_motion():
    """A torso at height 1.3, upright, facing -x (yaw π) and moving +x by 0.01 per step: walking
    backward. Over a 100-step window in 4 parts, each part moves 0.25 m along +x, which in the
    heading frame is 0.25 m backward (forward = -0.25) and 0 to the left; the head is at 1.3 +
    0.19 at every boundary; no heading change. A second segment turns left by π/2 over its
    window while standing still: heading change π/8 per part."""
    from probe.analysis.neighbours import oracle
    from probe.data import behaviours

    T = 101
    qpos = np.zeros((2 * T, 28))
    qpos[:T, 0] = 0.01 * np.arange(T)
    qpos[:, 2] = 1.3
    qpos[:T, 3:7] = _upright_quat(np.full(T, np.pi))
    qpos[T:, 3:7] = _upright_quat(np.linspace(0, np.pi / 2, T))
    f = oracle.window_features(qpos, np.array([0, T]), np.array([T - 1, 2 * T - 1]))
    assert f.shape == (2, oracle.FEATURES) == (2, 17)
    np.testing.assert_allclose(f[0, 0:8:2], -0.25, atol=1e-9)  # forward displacement per part
    np.testing.assert_allclose(f[0, 1:8:2], 0.0, atol=1e-9)  # left displacement
    np.testing.assert_allclose(f[:, 8:13], 1.3 + behaviours.HEAD_OFFSET, atol=1e-9)
    np.testing.assert_allclose(f[0, 13:], 0.0, atol=1e-9)
    np.testing.assert_allclose(f[1, 13:], np.pi / 8, atol=1e-9)
    np.testing.assert_allclose(f[1, :8], 0.0, atol=1e-9)
    # a window cut short by its trajectory's end splits what it has into 4 parts
    assert oracle.boundaries(np.array([0]), np.array([10])).tolist() == [[0, 2, 5, 8, 10]]
    z = oracle.zscore(np.array([[1.0, 5.0], [3.0, 5.0]]))
    np.testing.assert_allclose(z, [[-1.0, 0.0], [1.0, 0.0]])


def test_oracle_finds_the_backward_walk_and_random_does_not():
    """On constructed windows (backward walks and forward walks, alternating trajectories), the
    oracle's nearest neighbour of a backward walk is a backward walk."""
    from probe.analysis.neighbours import oracle
    from probe.analysis.neighbours import search as nb

    rng = np.random.default_rng(0)
    T, n = 101, 8
    qpos = np.zeros((n * T, 28))
    for i in range(n):
        sl = slice(i * T, (i + 1) * T)
        yaw = rng.uniform(-np.pi, np.pi)
        direction = np.array([np.cos(yaw), np.sin(yaw)]) * (-1 if i % 2 == 0 else 1)  # even: backward
        qpos[sl, :2] = rng.normal(size=2) + 0.01 * np.arange(T)[:, None] * direction
        qpos[sl, 2] = 1.3
        qpos[sl, 3:7] = _upright_quat(np.full(T, yaw))
    starts = np.arange(n) * T
    emb = oracle.zscore(oracle.window_features(qpos, starts, starts + T - 1))
    unit = nb.normalise(emb)
    for i in range(0, n, 2):
        sims = nb.cosine_to(unit, i)
        sims[i] = -np.inf
        assert int(np.argmax(sims)) % 2 == 0


def test_interval_text():
    from probe.analysis.neighbours.stats import interval_text

    assert interval_text({"estimate": 0.0271, "low": 0.0129, "high": 0.0431}) == "+0.027 [+0.013, +0.043]"
    assert interval_text({"estimate": 0.231, "low": 0.215, "high": 0.249}, signed=False) == "0.231 [0.215, 0.249]"
    assert interval_text({"estimate": -0.5, "low": None, "high": None}, digits=1) == "-0.5"
    assert interval_text({"estimate": None}) == "-" and interval_text(None) == "-"
