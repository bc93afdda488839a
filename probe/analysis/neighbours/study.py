"""The study stage of ``probe neighbours`` (studies/n1-neighbours.md): the references of each
label, label agreement and precision@k per method over the neighbours that do not leak, the
intervals clustered by trajectory (:mod:`probe.stats.clustered`), the paired differences and
the oracle gap fraction. The neighbours themselves come from
:mod:`probe.analysis.neighbours.search`.
"""

from __future__ import annotations

import warnings
from typing import Callable

import numpy as np

from probe.analysis.neighbours import stats as ns
from probe.analysis.neighbours.pairing import state_pairs
from probe.analysis.neighbours.search import EXTRA_METHODS, pick_references
from probe.stats import clustered


def agreement(labels: np.ndarray, rows: np.ndarray, column: int) -> float:
    """Share of the rows that carry the label in ``column`` (0 for no rows)."""
    rows = np.asarray(rows, np.int64)
    return float(labels[rows, column].mean()) if len(rows) else 0.0


def label_references(seg, target_labels: list[str], allowed: np.ndarray | None, references: int | None,
                     bin_size: int, log: Callable[[str], None]) -> dict[str, np.ndarray]:
    """``{label: reference rows}`` (:func:`probe.analysis.neighbours.search.pick_references`,
    among the ``allowed`` rows), the same for every method; one log line per label."""
    refs = {}
    for lab in target_labels:
        j = seg.column(lab)
        labelled = seg.labels[:, j] if allowed is None else seg.labels[:, j] & allowed
        refs[lab] = pick_references(seg.scores[:, j], labelled, references, bin_size)
        log(f"references of {lab}: {len(refs[lab])} (one per bin holding a {lab} segment"
            + (f", up to {references}" if references is not None else "") + ")")
    return refs


def reference_clusters(traj_starts: np.ndarray, index, refs: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """``{label: the trajectory number of each reference}`` (the bootstrap's clusters)."""
    return {lab: np.searchsorted(traj_starts, index.starts[r], side="right") - 1 for lab, r in refs.items()}


def _num(x, digits: int = 4):
    """A float rounded for the json, or None when missing or not finite."""
    return None if x is None or not np.isfinite(x) else round(float(x), digits)


def label_statistics(seg, label: str, refs: np.ndarray, neighbour_rows: np.ndarray, trajectory: np.ndarray,
                     clusters: np.ndarray, base_rate: float, main: tuple[int, np.ndarray]) -> tuple[dict, np.ndarray]:
    """Agreement with ``label`` of one method: per reference (rows ``refs``, their neighbours
    ``neighbour_rows`` from :func:`probe.analysis.neighbours.search.reference_matrix`) over the neighbours that are not
    excluded (:data:`LEAK_RULE`), its mean over references with a 95 % interval clustered by
    trajectory (``clusters``: the references' trajectories), precision@k for k = 1..top, the
    excluded counts, and the agreement of the main reference's neighbours (``main``: the replayed reference's row
    and its neighbours' rows).
    Returns (the json entry, the per-reference agreement array, NaN where nothing is clean)."""
    main_ref, main_rows = main
    j = seg.column(label)
    found = neighbour_rows >= 0
    excluded = np.zeros(neighbour_rows.shape, bool)
    overlapping = np.zeros(neighbour_rows.shape, bool)
    for i, r in enumerate(refs):
        excluded[i], overlapping[i] = ns.leaked(seg.starts, seg.goals, trajectory, int(r), neighbour_rows[i])
    clean = found & ~excluded
    labelled = found & seg.labels[np.maximum(neighbour_rows, 0), j]
    prec = ns.precision_at_k(labelled, clean)
    per_ref = prec[:, -1] if prec.shape[1] else np.full(len(refs), np.nan)
    ci = clustered.cluster_mean(per_ref, clusters)
    with np.errstate(invalid="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # an all-NaN column (no clean neighbour yet): None below
        curve = np.nanmean(prec, axis=0) if len(refs) else np.full(prec.shape[1], np.nan)
    main_ex, _ = ns.leaked(seg.starts, seg.goals, trajectory, main_ref, main_rows)
    main_clean = np.asarray(main_rows)[~main_ex]
    finite = per_ref[np.isfinite(per_ref)]
    entry = dict(
        agreement=_num(agreement(seg.labels, main_clean, j)) if len(main_clean) else None,
        agreement_with_leaked=_num(agreement(seg.labels, main_rows, j)), base_rate=base_rate,
        references=int(len(refs)), mean=_num(ci["estimate"]), ci95=[_num(ci["low"]), _num(ci["high"])],
        ci_method=ci["method"], standard_error=_num(ci["standard_error"]), trajectories=ci["clusters"],
        references_left_out=ci["left_out"],
        std=_num(finite.std()) if len(finite) else None, min=_num(finite.min()) if len(finite) else None,
        max=_num(finite.max()) if len(finite) else None,
        excluded=dict(total=int(excluded.sum()), overlapping=int(overlapping.sum()),
                      same_trajectory_only=int((excluded & ~overlapping).sum()), neighbours=int(found.sum()),
                      per_reference=_num(excluded.sum() / max(len(refs), 1), 3)),
        precision_at_k=[_num(v) for v in curve],
        per_reference=[_num(v) for v in per_ref], reference_indices=[int(seg.starts[r]) for r in refs],
        reference_trajectories=[int(c) for c in clusters])
    return entry, per_ref


def comparisons(per_ref: dict[str, np.ndarray], clusters: np.ndarray,
                extra: list[tuple[str, str]] | tuple = ()) -> list[dict]:
    """Paired differences of per-reference agreement (clustered bootstrap): every method −
    random, CARL − each other trained method (the ablations), then the ``extra`` pairs (a visual
    method − its state run, :func:`probe.analysis.neighbours.pairing.state_pairs`), each pair once."""
    pairs = [(m, "random") for m in per_ref if m != "random" and "random" in per_ref]
    if "carl" in per_ref:
        pairs += [("carl", m) for m in per_ref if m not in ("carl", "random") + EXTRA_METHODS]
    pairs += [p for p in extra if p not in pairs and p[0] in per_ref and p[1] in per_ref]
    out = []
    for a, b in pairs:
        d = clustered.paired_difference(per_ref[a], per_ref[b], clusters)
        out.append(dict(a=a, b=b, difference=_num(d["estimate"]), ci95=[_num(d["low"]), _num(d["high"])],
                        ci_method=d["method"], references=d["n"], trajectories=d["clusters"]))
    return out


def oracle_gaps(per_ref: dict[str, np.ndarray], clusters: np.ndarray, diffs: list[dict]) -> dict:
    """The share of the random-to-oracle gap each method closes (studies/n1-neighbours.md), with
    a clustered bootstrap interval; only when the oracle is above random (its difference's
    lower bound > 0), else a note."""
    if "oracle" not in per_ref or "random" not in per_ref:
        return {}
    ceiling = next(d for d in diffs if d["a"] == "oracle" and d["b"] == "random")
    others = [m for m in per_ref if m not in ("random", "oracle")]
    if ceiling["ci95"][0] is None or ceiling["ci95"][0] <= 0:
        return {m: dict(fraction=None, note="no ceiling above random: the oracle - random interval reaches 0")
                for m in others}
    out = {}
    for m in others:
        g = clustered.gap_fraction(per_ref[m], per_ref["random"], per_ref["oracle"], clusters)
        out[m] = dict(fraction=_num(g["estimate"]), ci95=[_num(g["low"]), _num(g["high"])], ci_method=g["method"],
                      references=g["n"])
    return out


def label_study(seg, found: dict[str, dict], infos: dict[str, dict], refs: dict[str, np.ndarray],
                clusters: dict[str, np.ndarray], trajectory: np.ndarray, base: dict, ref_row: int) -> dict:
    """The statistics of every method and label: ``results`` (per method its run info,
    neighbours, label agreement and leaked counts: neighbours.json's ``methods``), ``table``
    (one row per method and label), ``comparisons`` (paired differences) and ``oracle_gap``,
    by label. ``found`` is each method's :func:`probe.analysis.neighbours.search.search_method`; a state run's
    info (``state_of``) pairs it with its visual method (:func:`probe.analysis.neighbours.pairing.state_pairs`)."""
    results, table, per_ref = {}, [], {lab: {} for lab in refs}
    for m, f in found.items():
        agree = {}
        for lab in refs:
            agree[lab], per_ref[lab][m] = label_statistics(seg, lab, refs[lab], f["matrices"][lab], trajectory,
                                                           clusters[lab], base[lab], (ref_row, f["rows"]))
        table += [{"method": m, "label": lab, "agreement": a["agreement"], "mean": a["mean"], "ci_low": a["ci95"][0],
                   "ci_high": a["ci95"][1], "references": a["references"], "excluded": a["excluded"]["total"],
                   "base_rate": round(base[lab], 4)} for lab, a in agree.items()]
        results[m] = dict(run=infos[m], neighbours=f["neighbours"], label_agreement=agree,
                          overlapping_neighbours=f["overlapping"],
                          excluded_neighbours=sum(n["excluded"] for n in f["neighbours"]))
    extra = state_pairs(infos)
    diffs = {lab: comparisons(per_ref[lab], clusters[lab], extra) for lab in refs}
    gaps = {lab: oracle_gaps(per_ref[lab], clusters[lab], diffs[lab]) for lab in refs}
    return dict(results=results, table=table, comparisons=diffs, oracle_gap=gaps)
