"""`probe umap` over several training seeds × UMAP seeds: per-seed metrics, mean ± sd, paired intervals.

The aggregation (pre-registered in ``studies/u1-umap-seeds/preregistration.md``): the metrics of
one (method, probe, training seed) are first averaged over the UMAP seeds; the method's mean and
sd are taken over those per-training-seed means (the sd over every cell is reported beside it);
a method is compared with the reference (CARL) by the paired difference per training seed, with
a two-sided 95 % Student t interval (:func:`probe.stats.paired.paired_t`). U1's decision rule is
the study's own (``studies/u1-umap-seeds/rule.py``).
"""

from __future__ import annotations

import math

import numpy as np

from probe.stats.paired import paired_t

STUDY_PRIMARY = "kmeans_ari"  # the metric the tables lead with: U1's primary (dataset probe)


def _finite(values) -> list[float]:
    return [float(v) for v in values if v is not None and math.isfinite(float(v))]


def summarize(cells: dict[int, dict[int, dict]], metrics: tuple[str, ...]) -> dict:
    """Mean ± sd of each metric from ``cells`` = {training seed: {UMAP seed: metrics}}.

    Per metric: ``per_seed`` (the UMAP-seed mean of each training seed), ``mean`` and ``sd``
    (ddof 1; None for one seed) over those, ``sd_cells`` over every (training, UMAP) cell,
    ``n_seeds`` and ``n_cells``.
    """
    out = {}
    for key in metrics:
        per_seed = {}
        flat = []
        for run_seed, by_umap in cells.items():
            vals = _finite(m.get(key) for m in by_umap.values())
            flat += vals
            if vals:
                per_seed[run_seed] = float(np.mean(vals))
        seeds = list(per_seed.values())
        out[key] = {"per_seed": {str(s): v for s, v in per_seed.items()},
                    "mean": float(np.mean(seeds)) if seeds else None,
                    "sd": float(np.std(seeds, ddof=1)) if len(seeds) > 1 else None,
                    "sd_cells": float(np.std(flat, ddof=1)) if len(flat) > 1 else None,
                    "n_seeds": len(seeds), "n_cells": len(flat)}
    return out


def paired(summary_a: dict, summary_b: dict, metrics: tuple[str, ...]) -> dict:
    """Per metric, the paired difference A − B over the training seeds both have
    (:func:`probe.stats.paired.paired_t`): ``diffs`` per seed, their ``mean``, the 95 % t interval
    ``ci95`` (None under 2 seeds) and ``n``."""
    out = {}
    for key in metrics:
        d = paired_t(summary_a[key]["per_seed"], summary_b[key]["per_seed"], order=int)
        out[key] = {"diffs": d["diffs"], "mean": d["mean"], "ci95": d["ci"], "n": d["n"]}
    return out


def mean_sd_text(entry: dict, digits: int = 3) -> str:
    """``mean ± sd`` (or the mean alone for one seed; ``-`` for none)."""
    if entry.get("mean") is None:
        return "-"
    if entry.get("sd") is None:
        return f"{entry['mean']:.{digits}f}"
    return f"{entry['mean']:.{digits}f} ± {entry['sd']:.{digits}f}"


def diff_text(diff: dict, digits: int = 3) -> str:
    """``+0.123 [lo, hi]`` for a paired difference (``-`` without one)."""
    if diff.get("mean") is None:
        return "-"
    ci = diff.get("ci95")
    return f"{diff['mean']:+.{digits}f}" + (f" [{ci[0]:+.{digits}f}, {ci[1]:+.{digits}f}]" if ci else "")
