"""The seed-paired difference A − B: per seed, over the seeds both sides have, with its interval.

:func:`differences` pairs the seeds; :func:`paired_t` adds the mean and the two-sided Student t
interval of the differences (:func:`probe.stats.intervals.t_interval`), as ``probe umap`` and
``probe rooms`` report it; :func:`paired_difference` is ``probe report``'s form, with the paired t
interval of ``scipy.stats.ttest_rel`` and a seed-level BCa bootstrap (``scipy.stats.bootstrap``).
"""

from __future__ import annotations

import numpy as np

from probe.stats.intervals import CONFIDENCE, t_interval

BOOTSTRAP_RESAMPLES = 10_000
BOOTSTRAP_SEED = 0


def differences(a: dict, b: dict, order=None) -> dict:
    """``{seed: a[seed] − b[seed]}`` over the seeds both dicts have, sorted (by ``order`` when given)."""
    return {s: a[s] - b[s] for s in sorted(set(a) & set(b), key=order)}


def paired_t(a: dict, b: dict, confidence: float = CONFIDENCE, order=None) -> dict:
    """``{"diffs", "mean", "ci", "n"}`` of A − B (:func:`differences`): the mean of the differences
    and their t interval (``ci`` None under two seeds; zero width when they are all equal)."""
    diffs = differences(a, b, order)
    ci = t_interval(diffs.values(), confidence)["ci"]
    return {"diffs": diffs, "mean": float(np.mean(list(diffs.values()))) if diffs else None,
            "ci": None if ci[0] is None else [ci[0], ci[1]], "n": len(diffs)}


def paired_difference(a: dict[int, float], b: dict[int, float], confidence: float = CONFIDENCE) -> dict:
    """A − B over the seeds both have: mean, paired t interval and seed-level BCa bootstrap interval.

    ``{"seeds", "n", "differences", "mean", "t_ci", "bootstrap_ci"}``; both intervals [None, None]
    under two seeds, and collapsed to the value when every seed gives the same difference.
    """
    # scipy.stats (~0.5 s) on the path that computes an interval: the stats constants are imported without it
    from scipy import stats

    seeds = sorted(set(a) & set(b))
    d = np.array([a[s] - b[s] for s in seeds], dtype=float)
    out = {"seeds": seeds, "n": len(seeds), "differences": d.tolist(),
           "mean": float(d.mean()) if len(d) else None, "t_ci": [None, None], "bootstrap_ci": [None, None]}
    if len(d) < 2:
        return out
    if np.all(d == d[0]):  # no spread: both intervals collapse to the value
        out["t_ci"] = out["bootstrap_ci"] = [float(d[0]), float(d[0])]
        return out
    # ttest_rel's interval, which the committed reports were computed with (t_interval of the
    # differences gives the same bits on them, but is not guaranteed to on every input)
    t_ci = stats.ttest_rel([a[s] for s in seeds], [b[s] for s in seeds]).confidence_interval(confidence)
    out["t_ci"] = [float(t_ci.low), float(t_ci.high)]
    boot = stats.bootstrap((d,), np.mean, confidence_level=confidence, n_resamples=BOOTSTRAP_RESAMPLES,
                           method="BCa", rng=np.random.default_rng(BOOTSTRAP_SEED))
    out["bootstrap_ci"] = [float(boot.confidence_interval.low), float(boot.confidence_interval.high)]
    return out
