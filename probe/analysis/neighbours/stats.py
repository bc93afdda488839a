"""Statistics of ``probe neighbours`` that are about neighbours (studies/n1-neighbours.md): which
neighbours leak, precision@k over the clean ones, the pooled seed summary and the text of an
interval. The clustered (trajectory-level) bootstrap they rest on is
:mod:`probe.stats.clustered`; N1's decision rule lives with the study
(studies/n1-neighbours/rule.py).
"""

from __future__ import annotations

import numpy as np

from probe.stats import clustered, intervals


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


def seed_t_interval(values: list[float | None]) -> dict:
    """``{mean, low, high, n}`` of seed-level values with a Student t interval
    (:func:`probe.stats.intervals.t_interval`); None bounds for one value."""
    r = intervals.t_interval(values)
    return dict(mean=r["mean"], low=r["ci"][0], high=r["ci"][1], n=r["n"])


def pooled_over_seeds(diffs_by_seed: list[np.ndarray], clusters: np.ndarray, **kw) -> dict:
    """The pre-registered headline across seeds: the per-reference difference averaged over the
    seeds (references where every seed is finite), its clustered bootstrap interval, each
    seed's own mean, and a t interval over the seed means (reported, not in the rule)."""
    stack = np.vstack([np.asarray(d, np.float64) for d in diffs_by_seed])
    per_seed = [float(np.nanmean(d)) if np.isfinite(d).any() else None for d in stack]
    mean_ref = np.where(np.isfinite(stack).all(axis=0), stack.mean(axis=0), np.nan)
    return dict(pooled=clustered.cluster_mean(mean_ref, clusters, **kw), per_seed=per_seed,
                t_over_seeds=seed_t_interval(per_seed))


def interval_text(ci: dict, signed: bool = True, digits: int = 3) -> str:
    """``+0.027 [+0.013, +0.043]`` for an ``{estimate, low, high}`` dict (the estimate alone without
    an interval, ``-`` without an estimate)."""
    if ci is None or ci.get("estimate") is None:
        return "-"
    f = f"{{:{'+' if signed else ''}.{digits}f}}"
    lo, hi = ci.get("low"), ci.get("high")
    text = f.format(ci["estimate"])
    return text if lo is None or hi is None else f"{text} [{f.format(lo)}, {f.format(hi)}]"
