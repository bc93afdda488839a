"""Statistics of ``probe neighbours`` (studies/n1-neighbours.md): which neighbours leak, label
agreement and precision@k over the clean ones, a bootstrap clustered by trajectory, paired
differences, the oracle gap fraction, the pooled seed summary and the pre-registered verdict.

References of one trajectory are not independent (their neighbours, labels and motions are
correlated), so every interval resamples whole trajectories: ``scipy.stats.bootstrap`` on
the per-trajectory sums (of the statistic's numerator and denominator, paired), BCa by
default. The statistic is a ratio of sums, so a resample's value is the mean over the
references of the trajectories drawn.
"""

from __future__ import annotations

import warnings

import numpy as np

from probe.stats import intervals

CONFIDENCE = 0.95
N_RESAMPLES = 9999
BOOTSTRAP_SEED = 0
EFFECT_OF_INTEREST = 0.10  # δ of the pre-registered decision rule (agreement points)


def leaked(starts: np.ndarray, goals: np.ndarray, trajectory: np.ndarray, ref_row: int,
           rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Which of ``rows`` leak the reference ``ref_row``: (excluded, overlapping), bool arrays.
    A row overlaps when its window [start, goal] shares a state with the reference's; it is
    excluded when it overlaps or lies in the reference's trajectory (``trajectory`` holds one
    id per row). Rows below 0 (no neighbour) are neither."""
    rows = np.asarray(rows, np.int64)
    ok = rows >= 0
    r = np.where(ok, rows, 0)
    s, g = starts[ref_row], goals[ref_row]
    over = ok & (starts[r] <= g) & (goals[r] >= s)
    same = ok & (trajectory[r] == trajectory[ref_row])
    return over | same, over


def precision_at_k(labelled: np.ndarray, clean: np.ndarray) -> np.ndarray:
    """(R, top) float: for each reference and k = 1..top, the share of labelled neighbours among
    the clean neighbours of rank <= k; NaN where no neighbour of rank <= k is clean."""
    labelled = np.asarray(labelled, bool)
    clean = np.asarray(clean, bool)
    hits = np.cumsum(labelled & clean, axis=1)
    n = np.cumsum(clean, axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(n > 0, hits / np.maximum(n, 1), np.nan)


def cluster_sums(values: np.ndarray, clusters: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per-cluster sums of ``values`` and counts, over the finite values; and the cluster ids."""
    values = np.asarray(values, np.float64)
    clusters = np.asarray(clusters)
    ok = np.isfinite(values)
    ids, inverse = np.unique(clusters[ok], return_inverse=True)
    sums = np.bincount(inverse, weights=values[ok], minlength=len(ids))
    counts = np.bincount(inverse, minlength=len(ids)).astype(np.float64)
    return sums, counts, ids


def _ratio(num, den, axis=-1):
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.sum(num, axis=axis) / np.sum(den, axis=axis)


def ratio_bootstrap(num_sums: np.ndarray, den_sums: np.ndarray, confidence: float = CONFIDENCE,
                    n_resamples: int = N_RESAMPLES, seed: int = BOOTSTRAP_SEED, method: str = "BCa") -> dict:
    """Σ num / Σ den over clusters, with a bootstrap interval that resamples clusters (paired
    sums). ``method`` is scipy's (BCa, percentile, basic); where BCa is undefined (NaN: a
    degenerate or too small sample) the percentile interval is given, and ``method`` says
    so. Returns {estimate, low, high, standard_error, clusters, method}; low/high are None
    with fewer than two clusters, and equal the estimate when every resample is."""
    from scipy import stats

    num_sums = np.asarray(num_sums, np.float64)
    den_sums = np.asarray(den_sums, np.float64)
    est = float(_ratio(num_sums, den_sums))
    out = dict(estimate=est, low=None, high=None, standard_error=None, clusters=int(len(num_sums)), method=None)
    if len(num_sums) < 2 or not np.isfinite(est):
        return out
    per_cluster = _ratio(num_sums[:, None], den_sums[:, None], axis=1)
    if np.allclose(per_cluster, per_cluster[0]) and np.allclose(den_sums, den_sums[0]):
        return dict(out, low=est, high=est, standard_error=0.0, method="degenerate")
    for m in dict.fromkeys([method, "percentile"]):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # scipy warns where BCa is undefined; the NaN is handled below
            res = stats.bootstrap((num_sums, den_sums), _ratio, paired=True, vectorized=True,
                                  n_resamples=n_resamples, confidence_level=confidence, method=m,
                                  rng=np.random.default_rng(seed))
        lo, hi = float(res.confidence_interval.low), float(res.confidence_interval.high)
        if np.isfinite(lo) and np.isfinite(hi):
            return dict(out, low=lo, high=hi, standard_error=float(res.standard_error), method=m)
    return out


def cluster_mean(values: np.ndarray, clusters: np.ndarray, **kw) -> dict:
    """Mean of the finite ``values`` (one per reference) with a bootstrap interval clustered by
    ``clusters`` (the reference's trajectory); adds ``n`` (references used) and ``left_out``
    (non-finite values)."""
    values = np.asarray(values, np.float64)
    sums, counts, _ = cluster_sums(values, clusters)
    n = int(np.isfinite(values).sum())
    if n == 0:
        return dict(estimate=None, low=None, high=None, standard_error=None, clusters=0, method=None, n=0,
                    left_out=int(len(values)))
    return dict(ratio_bootstrap(sums, counts, **kw), n=n, left_out=int(len(values) - n))


def paired_difference(a: np.ndarray, b: np.ndarray, clusters: np.ndarray, **kw) -> dict:
    """Mean over references of a − b (both finite), clustered bootstrap interval (:func:`cluster_mean`)."""
    return cluster_mean(np.asarray(a, np.float64) - np.asarray(b, np.float64), clusters, **kw)


def gap_fraction(method: np.ndarray, random: np.ndarray, oracle: np.ndarray, clusters: np.ndarray, **kw) -> dict:
    """The share of the random-to-oracle gap a method closes: mean(m − random) / mean(oracle −
    random) over the references where all three are finite, with a clustered bootstrap
    interval of the ratio."""
    m, r, o = (np.asarray(x, np.float64) for x in (method, random, oracle))
    ok = np.isfinite(m) & np.isfinite(r) & np.isfinite(o)
    clusters = np.asarray(clusters)[ok]
    num, _, ids = cluster_sums((m - r)[ok], clusters)
    den, _, _ = cluster_sums((o - r)[ok], clusters)
    if not ok.any():
        return dict(estimate=None, low=None, high=None, standard_error=None, clusters=0, method=None, n=0)
    return dict(ratio_bootstrap(num, den, **kw), n=int(ok.sum()))


def t_interval(values: list[float], confidence: float = CONFIDENCE) -> dict:
    """Mean of seed-level values with a Student t interval (:func:`probe.stats.intervals.t_interval`); None
    bounds for one value."""
    r = intervals.t_interval(values, confidence)
    return dict(mean=r["mean"], low=r["ci"][0], high=r["ci"][1], n=r["n"])


def pooled_over_seeds(diffs_by_seed: list[np.ndarray], clusters: np.ndarray, **kw) -> dict:
    """The pre-registered headline across seeds: the per-reference difference averaged over the
    seeds (references where every seed is finite), its clustered bootstrap interval, each
    seed's own mean, and a t interval over the seed means (reported, not in the rule)."""
    stack = np.vstack([np.asarray(d, np.float64) for d in diffs_by_seed])
    per_seed = [float(np.nanmean(d)) if np.isfinite(d).any() else None for d in stack]
    mean_ref = np.where(np.isfinite(stack).all(axis=0), stack.mean(axis=0), np.nan)
    return dict(pooled=cluster_mean(mean_ref, clusters, **kw), per_seed=per_seed, t_over_seeds=t_interval(per_seed))


def verdict(low: float | None, high: float | None, per_seed: list[float | None],
            delta: float = EFFECT_OF_INTEREST) -> str:
    """The pre-registered decision (studies/n1-neighbours.md) for an interval [low, high] of
    CARL − random and the seed-level differences."""
    if low is None or high is None:
        return "no interval"
    every_seed = all(d is not None and d > 0 for d in per_seed)
    if high < 0:
        return "contradicted"
    if low > 0:
        if not every_seed:
            return "above random on the seed mean, not on every seed"
        return f"supported (δ = {delta} or more)" if low >= delta else \
            "CARL above random, smaller or unsure size"
    return "uninformative" if high >= delta else "no meaningful difference"


def interval_text(ci: dict, signed: bool = True, digits: int = 3) -> str:
    """``+0.027 [+0.013, +0.043]`` for an ``{estimate, low, high}`` dict (the estimate alone without
    an interval, ``-`` without an estimate)."""
    if ci is None or ci.get("estimate") is None:
        return "-"
    f = f"{{:{'+' if signed else ''}.{digits}f}}"
    lo, hi = ci.get("low"), ci.get("high")
    text = f.format(ci["estimate"])
    return text if lo is None or hi is None else f"{text} [{f.format(lo)}, {f.format(hi)}]"
