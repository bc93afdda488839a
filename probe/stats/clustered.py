"""A bootstrap clustered by trajectory: means, paired differences and ratios of per-unit values
whose units (references, segments) come in correlated clusters (their trajectories).

Units of one cluster are not independent, so every interval resamples whole clusters:
``scipy.stats.bootstrap`` on the per-cluster sums (of the statistic's numerator and
denominator, paired), BCa by default, the percentile interval where BCa is undefined. The
statistic is a ratio of sums, so a resample's value is the mean over the units of the
clusters drawn. First used by ``probe neighbours`` (studies/n1-neighbours.md).
"""

from __future__ import annotations

import warnings

import numpy as np

from probe.stats.intervals import CONFIDENCE

N_RESAMPLES = 9999
BOOTSTRAP_SEED = 0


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
    # scipy.stats (~0.5 s) on the path that computes an interval: the stats constants are imported without it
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
    """Mean of the finite ``values`` (one per unit) with a bootstrap interval clustered by
    ``clusters`` (the unit's trajectory); adds ``n`` (units used) and ``left_out``
    (non-finite values). ``kw`` goes to :func:`ratio_bootstrap`."""
    values = np.asarray(values, np.float64)
    sums, counts, _ = cluster_sums(values, clusters)
    n = int(np.isfinite(values).sum())
    if n == 0:
        return dict(estimate=None, low=None, high=None, standard_error=None, clusters=0, method=None, n=0,
                    left_out=int(len(values)))
    return dict(ratio_bootstrap(sums, counts, **kw), n=n, left_out=int(len(values) - n))


def paired_difference(a: np.ndarray, b: np.ndarray, clusters: np.ndarray, **kw) -> dict:
    """Mean over units of a − b (both finite), clustered bootstrap interval (:func:`cluster_mean`)."""
    return cluster_mean(np.asarray(a, np.float64) - np.asarray(b, np.float64), clusters, **kw)


def gap_fraction(method: np.ndarray, random: np.ndarray, oracle: np.ndarray, clusters: np.ndarray, **kw) -> dict:
    """The share of the random-to-oracle gap a method closes: mean(m − random) / mean(oracle −
    random) over the units where all three are finite, with a clustered bootstrap interval of
    the ratio."""
    m, r, o = (np.asarray(x, np.float64) for x in (method, random, oracle))
    ok = np.isfinite(m) & np.isfinite(r) & np.isfinite(o)
    clusters = np.asarray(clusters)[ok]
    num, _, _ = cluster_sums((m - r)[ok], clusters)
    den, _, _ = cluster_sums((o - r)[ok], clusters)
    if not ok.any():
        return dict(estimate=None, low=None, high=None, standard_error=None, clusters=0, method=None, n=0)
    return dict(ratio_bootstrap(num, den, **kw), n=int(ok.sum()))
