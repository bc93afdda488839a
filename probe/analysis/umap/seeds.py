"""`probe umap` over several training seeds × UMAP seeds: per-seed metrics, mean ± sd, paired intervals.

The rules (pre-registered in ``studies/u1-umap-seeds.md``): the metrics of one (method,
probe, training seed) are first averaged over the UMAP seeds; the method's mean and sd are
taken over those per-training-seed means (the sd over every cell is reported beside it);
a method is compared with the reference (CARL) by the paired difference per training seed,
with a two-sided 95 % Student t interval (scipy.stats.t, n − 1 degrees of freedom).
"""

from __future__ import annotations

import math

import numpy as np

from models.objectives import TRAINED_METHODS
from probe.stats import intervals

CONFIDENCE = 0.95
STUDY_PRIMARY = "kmeans_ari"  # U1's primary metric (dataset probe), fixed in studies/u1-umap-seeds.md


def t_interval(values, confidence: float = CONFIDENCE) -> tuple[float, float] | None:
    """Two-sided Student t interval of the mean of ``values`` (:func:`probe.stats.intervals.t_interval`;
    None with fewer than 2 finite values, zero width when they are all equal)."""
    ci = intervals.t_interval(values, confidence)["ci"]
    return None if ci[0] is None else (ci[0], ci[1])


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
    """Per metric, the paired difference A − B over the training seeds both have: ``diffs`` per
    seed, their ``mean``, the 95 % t interval ``ci95`` (None under 2 seeds) and ``n``."""
    out = {}
    for key in metrics:
        a, b = summary_a[key]["per_seed"], summary_b[key]["per_seed"]
        common = sorted(set(a) & set(b), key=int)
        diffs = {s: a[s] - b[s] for s in common}
        ci = t_interval(diffs.values())
        out[key] = {"diffs": diffs, "mean": float(np.mean(list(diffs.values()))) if diffs else None,
                    "ci95": list(ci) if ci else None, "n": len(diffs)}
    return out


def verdict(diff: dict) -> str:
    """The pre-registered reading of one paired difference (reference − other): 'reference better'
    when the interval's lower bound is above 0, 'other better' when its upper bound is below 0,
    'not shown' otherwise (or 'too few seeds' without an interval)."""
    ci = diff.get("ci95")
    if ci is None:
        return "too few seeds"
    if ci[0] > 0:
        return "reference better"
    if ci[1] < 0:
        return "other better"
    return "not shown"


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


ABLATIONS = tuple(m for m in TRAINED_METHODS if m != "carl")  # CARL's three ablations, in the paper's order
STUDY_PROBE = "dataset"  # U1 decides on the dataset probe


def ablations_of(reference: str) -> list[str]:
    """The three ablations U1 compares ``reference`` with: :data:`ABLATIONS`, ``hiql+``-prefixed for
    ``hiql+carl`` (a reference not ending in ``carl``, such as ``carl-b1024``, gets the plain ones)."""
    prefix = reference[: -len("carl")] if reference.endswith("carl") else ""
    return [prefix + a for a in ABLATIONS]


def study_verdict(summary: dict, paired: dict, reference: str = "carl") -> dict | None:
    """U1's pre-registered verdict (``studies/u1-umap-seeds.md``) on "CARL's clusters are tight and
    disjoint, the ablations overlap", from one probe's ``summary`` and ``paired`` (reference − method).

    The ablations compared are the three of :data:`ABLATIONS` (``hiql+<ablation>`` when the reference
    is ``hiql+carl``). Per ablation the paired verdict of :data:`STUDY_PRIMARY`; then **supported**:
    better than all three and than random, with the reference's mean HDBSCAN ARI above every
    ablation's; **contradicted**: some ablation better; **partly supported**: better than one or
    more (and not supported in full); **not supported**: otherwise. None when the reference or any
    ablation is missing, or the pairs have no interval.
    """
    ablations = ablations_of(reference)
    if reference not in summary or any(a not in paired for a in ablations):
        return None
    verdicts = {a: verdict(paired[a][STUDY_PRIMARY]) for a in ablations}
    if "random" in paired:
        verdicts["random"] = verdict(paired["random"][STUDY_PRIMARY])
    if "too few seeds" in verdicts.values():
        return None
    beats = [a for a in ablations if verdicts[a] == "reference better"]
    worse = [a for a in ablations if verdicts[a] == "other better"]
    hdbscan = summary[reference].get("hdbscan_ari", {}).get("mean")
    hdbscan_above = hdbscan is not None and all(
        (summary[a].get("hdbscan_ari", {}).get("mean") is not None and hdbscan > summary[a]["hdbscan_ari"]["mean"])
        for a in ablations)
    if worse:
        text = "contradicted"
    elif len(beats) == len(ablations) and verdicts.get("random") == "reference better" and hdbscan_above:
        text = "supported"
    elif beats:
        text = "partly supported"
    else:
        text = "not supported"
    return {"verdict": text, "reference": reference, "metric": STUDY_PRIMARY, "per_method": verdicts,
            "reference_better_than": beats, "better_than_reference": worse, "hdbscan_ari_above_every_ablation": hdbscan_above}
