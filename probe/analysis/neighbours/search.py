"""Nearest neighbours of a reference segment, as in the paper's App. "Humanoid Visualization
Details" (DESIGN §6): cosine similarity to the reference, consecutive bins of segments,
the best match per bin (the reference's own bin excluded), the top matches across bins;
each segment centred at its own starting (x, y).

Positions here are rows of the segment index (``SegmentIndex.starts[pos]`` is the dataset
index of the segment's first state); bins are consecutive rows.

:func:`find_neighbours` is ``probe neighbours``' entry point: embeddings per method
(:func:`method_embeddings`), behaviour labels, the search (:func:`search`), label agreement
(:func:`label_agreement`), the replays (:mod:`probe.analysis.neighbours.replay`) and ``neighbours.json``.
"""

from __future__ import annotations

import json
import time
import warnings
from pathlib import Path
from typing import Callable

import numpy as np

from probe.core import io as pio
from probe.core.errors import ProbeError

PAPER_BIN = 500  # segments per bin in the paper
MIN_BINS_PER_TOP = 10  # fewer than this many bins per wanted neighbour: a top-N takes nearly every bin


def normalise(emb: np.ndarray, chunk: int = 1 << 18, out: np.ndarray | None = None) -> np.ndarray:
    """Rows scaled to unit length (zero rows stay zero); chunked, so the only large
    allocation is the output itself (none with ``out=emb``, in place)."""
    emb = np.asarray(emb, np.float32)
    out = np.empty_like(emb) if out is None else out
    for a in range(0, len(emb), chunk):
        block = emb[a:a + chunk]
        out[a:a + chunk] = block / np.maximum(np.linalg.norm(block, axis=1, keepdims=True), 1e-12)
    return out


def cosine_to(emb_unit: np.ndarray, pos: int, chunk: int = 1 << 18) -> np.ndarray:
    """Cosine similarity of every (unit-length) row to row ``pos``, chunked."""
    ref = emb_unit[pos]
    out = np.empty(len(emb_unit), np.float32)
    for a in range(0, len(emb_unit), chunk):
        out[a:a + chunk] = emb_unit[a:a + chunk] @ ref
    return out


def auto_bin(n_segments: int, top: int, k: int) -> int:
    """Largest bin size that leaves at least ``MIN_BINS_PER_TOP * top`` bins, capped at the
    paper's 500 and never shorter than k."""
    want_bins = MIN_BINS_PER_TOP * top
    return int(max(k, min(PAPER_BIN, n_segments // max(want_bins, 1))))


def n_bins(n_segments: int, bin_size: int) -> int:
    """Number of consecutive bins (the last one may be partial)."""
    return -(-n_segments // bin_size)


def bin_search(sims: np.ndarray, ref_pos: int, bin_size: int, top: int,
               allowed: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Best row per bin of ``bin_size`` consecutive rows (the reference's bin excluded), then
    the ``top`` best of those; returns (rows, similarities), best first. Ties go to the
    earlier row. ``allowed`` (bool per row, e.g. full windows only) leaves the other rows out;
    a bin with no allowed row gives no match."""
    if bin_size < 1:
        raise ProbeError(f"--bin must be at least 1, got {bin_size}")
    if top < 1:
        raise ProbeError(f"--top must be at least 1, got {top}")
    sims = np.asarray(sims, np.float64)
    if allowed is not None:
        sims = np.where(allowed, sims, -np.inf)
    n = len(sims)
    nb = n_bins(n, bin_size)
    padded = np.full(nb * bin_size, -np.inf)
    padded[:n] = sims
    grid = padded.reshape(nb, bin_size)
    best_in_bin = np.argmax(grid, axis=1)
    rows = np.arange(nb) * bin_size + best_in_bin
    vals = grid[np.arange(nb), best_in_bin]
    keep = (np.arange(nb) != ref_pos // bin_size) & np.isfinite(vals)
    rows, vals = rows[keep], vals[keep]
    order = np.lexsort((rows, -vals))[:top]  # by similarity, descending; ties: earlier row
    return rows[order], vals[order]


def centre_qpos(qpos: np.ndarray) -> np.ndarray:
    """A copy of a (T, nq) qpos window with the root's (x, y) shifted so the first state sits at
    (0, 0); heights, orientation and joints are unchanged."""
    out = np.array(qpos, dtype=np.float64, copy=True)
    out[:, :2] -= out[0, :2]
    return out


def segment_qpos(qpos: np.ndarray, start: int, goal: int) -> np.ndarray:
    """Centred qpos of a segment's states ``start .. goal`` (inclusive)."""
    return centre_qpos(qpos[start:goal + 1])


def agreement(labels: np.ndarray, rows: np.ndarray, column: int) -> float:
    """Share of the rows that carry the label in ``column`` (0 for no rows)."""
    rows = np.asarray(rows, np.int64)
    return float(labels[rows, column].mean()) if len(rows) else 0.0


def pick_references(scores: np.ndarray, labelled: np.ndarray, n: int | None, bin_size: int) -> np.ndarray:
    """References of a label: one per bin of ``bin_size`` consecutive rows that holds a
    labelled row, the best-fitting (highest score; ties: the earlier row) of that bin, in row
    order; with more such bins than ``n``, ``n`` of them evenly spaced over the list (``n``
    None: all). Not the n best-fitting overall, which cluster in a few trajectories."""
    masked = np.where(labelled, scores, -np.inf)
    nb = n_bins(len(masked), bin_size)
    padded = np.full(nb * bin_size, -np.inf)
    padded[:len(masked)] = masked
    grid = padded.reshape(nb, bin_size)
    best = np.argmax(grid, axis=1)
    vals = grid[np.arange(nb), best]
    rows = (np.arange(nb) * bin_size + best)[np.isfinite(vals)]
    if n is not None and len(rows) > n:
        rows = rows[np.unique(np.rint(np.linspace(0, len(rows) - 1, n)).astype(np.int64))]
    return rows


def overlaps(starts: np.ndarray, goals: np.ndarray, ref_row: int, rows: np.ndarray) -> np.ndarray:
    """(len(rows),) bool: the row's window shares a state with the reference's window."""
    rows = np.asarray(rows, np.int64)
    s, g = starts[ref_row], goals[ref_row]
    return (starts[rows] <= g) & (goals[rows] >= s)


# --- the study: embeddings, search, agreement, report ------------------------------------

VIDEO_NEIGHBOURS = 3  # neighbours beside the reference in the mp4 (the paper's figure shows three)
SEARCH_RULE = ("cosine; best per bin of consecutive segments, the reference's bin excluded; top across bins")
REFERENCE_RULE = ("one reference per bin holding a segment of the label (the bin's best-fitting segment), "
                  "up to --references bins evenly spaced over them; the same references for every method")
LEAK_RULE = ("a neighbour whose window shares a state with the reference's window, or that lies in the "
             "reference's trajectory, is excluded from agreement and precision@k")
EXTRA_METHODS = ("oracle",)  # methods without a run: probe.analysis.neighbours.oracle's hand-made features
DEFAULT_REFERENCES = 300


def known_methods() -> tuple[str, ...]:
    """Every method ``--methods`` accepts: the trained ones, random and the oracle."""
    from models import METHODS

    return tuple(METHODS) + EXTRA_METHODS


def method_runs(methods: list[str], out: Path, ref, sha: str, seed: int) -> dict[str, tuple[Path, dict]]:
    """``{method: (run directory, config)}`` of the trained methods (``seed<S>`` runs under
    ``out``); ProbeError naming the train command when one is missing, or trained on another
    file. Nothing is written."""
    from probe.training.runs import find_runs

    runs = find_runs(out, ref.name)
    found = {}
    for m in (m for m in methods if m not in ("random",) + EXTRA_METHODS):
        dirs = [d for d in runs.get(m, []) if d.name == f"seed{seed}"]
        if not dirs:
            have = ", ".join(f"{k} ({', '.join(d.name for d in v)})" for k, v in runs.items()) or "none"
            raise ProbeError(f"no trained {m!r} run (seed {seed}) for {ref.name} under {out} (runs there: {have}); "
                             f"train one with `probe train-ablations --dataset {ref.train_path} --methods {m} "
                             f"--out {out}`, or pick --methods")
        cfg = json.loads((dirs[0] / "config.json").read_text()) if (dirs[0] / "config.json").exists() else {}
        if cfg.get("dataset_sha256") not in (None, sha):
            raise ProbeError(f"the {m} run in {dirs[0]} was trained on another file than {ref.train_path} "
                             "(sha256 differs); retrain it or pass the file it was trained on with --dataset")
        found[m] = (dirs[0], cfg)
    return found


def method_embeddings(methods: list[str], out: Path, ref, data: dict, sha: str, family_cfg: dict, seed: int,
                      progress: bool = True, device: str = "cpu", runs: dict | None = None) -> tuple[dict, dict]:
    """``{method: (embeddings, info, SegmentIndex)}`` in ``methods`` order, and seconds per method.

    Trained methods use their ``seed<S>`` run under ``out`` (its own k, cached; ``runs`` from
    :func:`method_runs`, found here when None); random is φ at its seeded initialisation with
    the first trained run's architecture and k (:func:`probe.analysis.embed.random_config`; the
    family's defaults when no method is trained), without (x, y) when that run was trained
    with ``drop_xy`` (cached apart, in ``random-drop-xy``); ``oracle`` is
    :func:`probe.analysis.neighbours.oracle.oracle_embeddings` over the same k.
    """
    from models import input_mask
    from probe.analysis import embed
    from probe.analysis.neighbours import oracle
    from probe.data.segments import SegmentIndex

    runs = method_runs(methods, out, ref, sha, seed) if runs is None else runs
    result, timings = {}, {}
    trained = [m for m in methods if m in runs]
    for m in trained:
        result[m] = embed.run_embeddings(runs[m][0], data, sha, progress=progress, device=device)
        timings[f"embed_{m}_s"] = result[m][1]["seconds"]
    first_cfg = runs[trained[0]][1] if trained else None
    k = result[trained[0]][1]["k"] if trained else family_cfg["k"]
    if "random" in methods:
        cfg = embed.random_config(family_cfg, first_cfg)
        masked = bool(first_cfg) and input_mask.wanted(first_cfg)
        if masked:
            cfg["drop_xy"] = True
        cache = out / ref.name / ("random-drop-xy" if masked else "random") / f"seed{seed}"
        result["random"] = embed.random_embeddings(cache, cfg, data, k, sha, seed=seed, progress=progress,
                                                   device=device)
        result["random"][1]["drop_xy"] = masked
        timings["embed_random_s"] = result["random"][1]["seconds"]
    if "oracle" in methods:
        t0 = time.perf_counter()
        index = SegmentIndex(data, k, 1)
        seconds = round(time.perf_counter() - t0, 3)
        result["oracle"] = (oracle.oracle_embeddings(data, index),
                            dict(method="oracle", k=int(k), step=0, cached=False, seconds=seconds,
                                 features=oracle.FEATURES, rule=oracle.__doc__.split("\n\n")[1].replace("\n", " ")),
                            index)
        timings["embed_oracle_s"] = round(time.perf_counter() - t0, 3)
    return {m: result[m] for m in methods}, timings


def resolve_bin(bin_option: int | str, n_segments: int, top: int, k: int) -> int:
    """Segments per bin: an integer (at least 1), or ``auto`` (:func:`auto_bin`)."""
    if bin_option == "auto":
        return auto_bin(n_segments, top, k)
    try:
        bin_size = int(bin_option)
    except ValueError:
        raise ProbeError(f"--bin must be an integer or auto, got {bin_option!r}") from None
    if bin_size < 1:
        raise ProbeError(f"--bin must be at least 1, got {bin_size}")
    return bin_size


def bin_warnings(bins: int, bin_size: int, top: int, k: int, auto: bool) -> list[str]:
    """Why a search over ``bins`` bins of ``bin_size`` may mislead (too few bins, bins shorter than k)."""
    notes = []
    if bins < MIN_BINS_PER_TOP * top:
        notes.append(f"only {bins} bins of {bin_size} segments for a top {top} (fewer than "
                        f"{MIN_BINS_PER_TOP} x top): the top {top} takes a large share of all bins, so label "
                        "agreement drifts towards the base rate by construction; "
                        + ("bins are never shorter than k: more data is the remedy" if auto
                           else "try --bin auto or more data"))
    if bin_size < k:
        notes.append(f"bin size {bin_size} is shorter than k = {k}: neighbouring bins hold overlapping segments")
    if bins - 1 < top:
        notes.append(f"only {bins - 1} bins besides the reference's: fewer than {top} neighbours")
    return notes


def full_windows(index, k: int) -> np.ndarray:
    """(segments,) bool: the segment's k-step window ends inside its trajectory (t + k at or
    before the trajectory's last state), so it holds all k + 1 states."""
    starts = np.asarray(index.starts, np.int64)
    return starts + k <= np.asarray(index.end_of)[starts]


def trajectory_ids(index) -> np.ndarray:
    """(segments,) an id of each segment's trajectory (the dataset index of its last state)."""
    return np.asarray(index.end_of, np.int64)[index.starts]


def search(unit: np.ndarray, seg, index, qpos: np.ndarray, ref_row: int, bin_size: int,
           top: int, allowed: np.ndarray | None = None, k: int | None = None) -> tuple[list[dict], np.ndarray, int]:
    """The top neighbours of ``ref_row`` in unit-length embeddings: report entries (rank, row,
    dataset index, similarity, labels, overlap with the reference, whether it is excluded as
    leaked (:data:`LEAK_RULE`), start (x, y) and, with ``k``, ``states`` in the window and
    ``truncated``), their rows, and how many overlap the reference's window. ``allowed``:
    rows that may match (:func:`bin_search`)."""
    from probe.analysis.neighbours.stats import leaked

    rows, vals = bin_search(cosine_to(unit, ref_row), ref_row, bin_size, top, allowed)
    excluded, over = leaked(seg.starts, seg.goals, trajectory_ids(index), ref_row, rows)
    neigh = [dict(rank=r + 1, row=int(row), dataset_index=int(index.starts[row]), similarity=round(float(v), 5),
                  labels=seg.names_at(int(row)), overlaps_reference=bool(o), excluded=bool(x),
                  start_xy=[round(float(c), 3) for c in qpos[index.starts[row], :2]])
             for r, (row, v, o, x) in enumerate(zip(rows, vals, over, excluded))]
    if k is not None:
        from probe.analysis.neighbours.replay import window_facts

        for n in neigh:
            facts = window_facts(index, n["dataset_index"], k)
            n.update(states=facts["states"], truncated=facts["truncated"])
    return neigh, rows, int(over.sum())


def reference_matrix(unit: np.ndarray, refs: np.ndarray, bin_size: int, top: int,
                     allowed: np.ndarray | None = None) -> np.ndarray:
    """(len(refs), top) rows of each reference's top neighbours (:func:`bin_search`), best
    first; -1 where a reference has fewer than ``top``."""
    out = np.full((len(refs), top), -1, np.int64)
    for i, r in enumerate(refs):
        rows, _ = bin_search(cosine_to(unit, int(r)), int(r), bin_size, top, allowed)
        out[i, :len(rows)] = rows
    return out


def _num(x, digits: int = 4):
    """A float rounded for the json, or None when missing or not finite."""
    return None if x is None or not np.isfinite(x) else round(float(x), digits)


def label_statistics(seg, label: str, refs: np.ndarray, neighbour_rows: np.ndarray, trajectory: np.ndarray,
                     clusters: np.ndarray, base_rate: float, main_ref: int, main_rows: np.ndarray) -> tuple[dict, np.ndarray]:
    """Agreement with ``label`` of one method: per reference (rows ``refs``, their neighbours
    ``neighbour_rows`` from :func:`reference_matrix`) over the neighbours that are not
    excluded (:data:`LEAK_RULE`), its mean over references with a 95 % interval clustered by
    trajectory (``clusters``: the references' trajectories), precision@k for k = 1..top, the
    excluded counts, and the agreement of the main reference's neighbours ``main_rows``.
    Returns (the json entry, the per-reference agreement array, NaN where nothing is clean)."""
    from probe.analysis.neighbours import stats as ns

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
    ci = ns.cluster_mean(per_ref, clusters)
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


def comparisons(per_ref: dict[str, np.ndarray], clusters: np.ndarray) -> list[dict]:
    """Paired differences of per-reference agreement (clustered bootstrap): every method −
    random, and CARL − each other trained method (the ablations)."""
    from probe.analysis.neighbours import stats as ns

    pairs = [(m, "random") for m in per_ref if m != "random" and "random" in per_ref]
    if "carl" in per_ref:
        pairs += [("carl", m) for m in per_ref if m not in ("carl", "random") + EXTRA_METHODS]
    out = []
    for a, b in pairs:
        d = ns.paired_difference(per_ref[a], per_ref[b], clusters)
        out.append(dict(a=a, b=b, difference=_num(d["estimate"]), ci95=[_num(d["low"]), _num(d["high"])],
                        ci_method=d["method"], references=d["n"], trajectories=d["clusters"]))
    return out


def oracle_gaps(per_ref: dict[str, np.ndarray], clusters: np.ndarray, diffs: list[dict]) -> dict:
    """The share of the random-to-oracle gap each method closes (studies/n1-neighbours.md), with
    a clustered bootstrap interval; only when the oracle is above random (its difference's
    lower bound > 0), else a note."""
    from probe.analysis.neighbours import stats as ns

    if "oracle" not in per_ref or "random" not in per_ref:
        return {}
    ceiling = next(d for d in diffs if d["a"] == "oracle" and d["b"] == "random")
    others = [m for m in per_ref if m not in ("random", "oracle")]
    if ceiling["ci95"][0] is None or ceiling["ci95"][0] <= 0:
        return {m: dict(fraction=None, note="no ceiling above random: the oracle - random interval reaches 0")
                for m in others}
    out = {}
    for m in others:
        g = ns.gap_fraction(per_ref[m], per_ref["random"], per_ref["oracle"], clusters)
        out[m] = dict(fraction=_num(g["estimate"]), ci95=[_num(g["low"]), _num(g["high"])], ci_method=g["method"],
                      references=g["n"])
    return out


def _ci(mean, ci) -> str:
    if mean is None:
        return "-"
    return f"{mean:.3f}" + (f" [{ci[0]:.3f}, {ci[1]:.3f}]" if ci and ci[0] is not None else "")


def summary_markdown(spec: str, t_ref: int, loc: dict, ref_labels: list[str], bin_size: int, results: dict,
                     base: dict, dataset: str = "", comparisons_by_label: dict | None = None,
                     gaps_by_label: dict | None = None) -> str:
    """The agreement table as markdown (shown beside the replays in the recording, printed and
    kept in neighbours.json): the dataset line, the reference, the reference and leakage
    rules, truncated windows, agreement per method with its 95 % interval, the excluded
    neighbours, the paired differences and the oracle gap fractions."""
    truncated = {m: sum(bool(n.get("truncated")) for n in r["neighbours"]) for m, r in results.items()}
    lines = [f"# neighbours of {spec}", ""] + ([f"- dataset: {dataset}"] if dataset else []) + [
             f"- reference: dataset index {t_ref} (trajectory {loc['trajectory']}, step {loc['step_in_trajectory']}), "
             f"labels: {', '.join(ref_labels) or 'none'}; bins of {bin_size}; every replay centred at its own start",
             f"- references: {REFERENCE_RULE}", f"- leakage: {LEAK_RULE}",
             "- intervals: 95 %, bootstrap over the references' trajectories (BCa, scipy.stats.bootstrap)",
             "- truncated windows (run past their trajectory's end, shorter than k + 1 states): "
             + ", ".join(f"{m} {c} of {len(results[m]['neighbours'])}" for m, c in truncated.items()),
             "", "| method | label | agreement (this reference) | mean over references [95 % CI] | references "
             "(trajectories) | excluded (of neighbours) | P@1 | P@10 | base rate |", "|---|---|---|---|---|---|---|---|---|"]
    for m, res in results.items():
        for lab, a in res["label_agreement"].items():
            p = a["precision_at_k"]
            p1 = f"{p[0]:.2f}" if p and p[0] is not None else "-"
            p10 = f"{p[min(9, len(p) - 1)]:.2f}" if p and p[min(9, len(p) - 1)] is not None else "-"
            this = f"{a['agreement']:.2f}" if a["agreement"] is not None else "-"
            lines.append(f"| {m} | {lab} | {this} | {_ci(a['mean'], a['ci95'])} | {a['references']} "
                         f"({a['trajectories']}) | {a['excluded']['total']} of {a['excluded']['neighbours']} | "
                         f"{p1} | {p10} | {base[lab]:.3f} |")
    rows = [(lab, c) for lab, cs in (comparisons_by_label or {}).items() for c in cs]
    if rows:
        lines += ["", "| paired difference | label | mean [95 % CI] | references (trajectories) |", "|---|---|---|---|"]
        lines += [f"| {c['a']} − {c['b']} | {lab} | {_ci(c['difference'], c['ci95'])} | {c['references']} "
                  f"({c['trajectories']}) |" for lab, c in rows]
    gaps = [(lab, m, g) for lab, gs in (gaps_by_label or {}).items() for m, g in gs.items()]
    if gaps:
        lines += ["", "| share of the random → oracle gap closed | label | fraction [95 % CI] |", "|---|---|---|"]
        lines += [f"| {m} | {lab} | {_ci(g['fraction'], g.get('ci95')) if g['fraction'] is not None else g['note']} |"
                  for lab, m, g in gaps]
    return "\n".join(lines)


def check_options(methods: list[str], top: int, references: int | None) -> None:
    """ProbeError for an unknown or repeated method, or a top / references count below 1
    (``references`` None: all)."""
    known = known_methods()
    unknown = [m for m in methods if m not in known]
    if unknown:
        raise ProbeError(f"unknown method {unknown[0]!r}: choose from {', '.join(known)}")
    if len(set(methods)) != len(methods):
        raise ProbeError(f"--methods lists a method twice: {','.join(methods)}")
    if top < 1:
        raise ProbeError(f"--top must be at least 1, got {top}")
    if references is not None and references < 1:
        raise ProbeError(f"--references must be at least 1 or all, got {references}")


def find_neighbours(reference: str, env: str = "humanoidmaze", dataset: str | Path | None = None,
                    methods: tuple[str, ...] | list[str] = ("carl", "random"), top: int = 30,
                    bin_option: int | str = PAPER_BIN, references: int | None = DEFAULT_REFERENCES, seed: int = 0,
                    out: str | Path = "runs", device: str = "cpu", progress: bool = False, video: bool = True,
                    full_windows_only: bool = False, fps: float | None = None,
                    log: Callable[[str], None] | None = None, dest: str | Path | None = None) -> dict:
    """``probe neighbours`` as a function: embed, label, search, agreement, replays, neighbours.json.

    ``reference`` is a behaviour name (the segment that fits it best) or ``index:T``;
    ``bin_option`` an integer or ``auto``. Label agreement is measured over many references
    (:func:`pick_references`, up to ``references``; None: all) with leaked neighbours
    excluded (:data:`LEAK_RULE`), 95 % intervals clustered by trajectory, paired differences
    and the oracle gap (studies/n1-neighbours.md). By default every segment may match and
    windows that run past their trajectory's end are marked ``truncated`` (json, captions,
    viewers); ``full_windows_only`` searches (and picks references among) full k-step
    windows only, as the paper's "every k step segment" reads. ``fps`` None: the mp4 plays in
    real time. ``log`` receives progress lines (dataset, reference, warnings, bins) as they
    arise. Outputs go to ``dest``, by default ``<out>/<dataset>/neighbours/<reference>`` for
    seed 0 and ``<reference>-seed<S>`` for another seed (so seeds never overwrite each other).
    Everything that can be refused (options, dataset, runs, reference) is checked
    before anything is written. Returns ``{"report": <neighbours.json>, "table": <one row per
    method and label>, "comparisons": <paired differences>, "summary": <markdown>, "written":
    <output name -> facts with path>, "json": <path of neighbours.json>, "groups": <the replay
    groups>, "env_name": <the env replaying them>}``.
    """
    from probe.config import defaults as config
    from probe.data import datasets
    from probe.analysis.neighbours import labels as labelling
    from probe.analysis.neighbours.replay import load_humanoid_dataset, neighbour_groups, parse_reference, row_of_index, where, \
        window_facts, write_replays
    from probe.data.segments import SegmentIndex
    from viz.rerun_humanoid import humanoid_env_for

    log = log or (lambda _line: None)
    t_start = time.perf_counter()
    timings: dict = {}
    methods = list(methods)
    check_options(methods, top, references)
    kind, t_ref = parse_reference(reference)
    out = Path(out)

    t0 = time.perf_counter()
    ref, data, sha = load_humanoid_dataset(env, dataset)
    family = datasets.env_family(ref.name)
    family_cfg = config.config_for(family if family in config.FAMILIES else "humanoidmaze")
    timings["load_s"] = round(time.perf_counter() - t0, 2)
    n_steps = len(data["observations"])
    dataset_line = f"{ref.name} ({ref.source}), {n_steps} steps, {ref.train_path}"
    log(f"dataset {ref.name} ({ref.source}): {n_steps} steps from {ref.train_path}")

    runs = method_runs(methods, out, ref, sha, seed)
    trained = [m for m in methods if m in runs]
    k = int(runs[trained[0]][1].get("k", family_cfg["k"])) if trained else int(family_cfg["k"])
    index = SegmentIndex(data, k, 1)  # segment starts and goals do not depend on the action stride
    n_seg = len(index)
    t0 = time.perf_counter()
    seg = labelling.label_segments(data, index)
    timings["labels_s"] = round(time.perf_counter() - t0, 2)
    if kind == "index":
        ref_row = row_of_index(index, t_ref)
        target_labels, ref_name = seg.names_at(ref_row), f"index-{t_ref}"
    else:
        ref_row = labelling.best_of_label(seg, kind)
        target_labels, ref_name = [kind], kind
    t_ref = int(index.starts[ref_row])
    loc = where(data, t_ref)
    log(f"reference {reference}: segment at dataset index {t_ref} (trajectory {loc['trajectory']}, "
        f"step {loc['step_in_trajectory']}, start (x, y) = {tuple(loc['start_xy'])}), k = {k}")
    log(f"  labels: {', '.join(seg.names_at(ref_row)) or 'none'}; scores: {seg.scores_at(ref_row)}")
    bin_size = resolve_bin(bin_option, n_seg, top, k)
    bins = n_bins(n_seg, bin_size)

    per_method, emb_t = method_embeddings(methods, out, ref, data, sha, family_cfg, seed, progress, device, runs)
    timings.update(emb_t)
    ks = {m: v[1]["k"] for m, v in per_method.items()}
    if len(set(ks.values())) > 1:
        log(f"warning: methods use different k ({ks}); labels and bins use k = {k} (of {methods[0]}), "
            "each replay its method's own k")
    bin_notes = bin_warnings(bins, bin_size, top, k, bin_option == "auto")
    for w in bin_notes:
        log(f"warning: {w}")
    log(f"bins: {bins} of {bin_size} segments ({n_seg} segments)")

    t0 = time.perf_counter()
    base = seg.base_rates()
    allowed = full_windows(index, k) if full_windows_only else None
    if allowed is not None:
        log(f"full windows only: {int(allowed.sum())} of {n_seg} segments hold all k + 1 = {k + 1} states")
    trajectory = trajectory_ids(index)
    traj_starts, _ = datasets.dataset_bounds(data)
    refs = {}
    for lab in target_labels:
        j = seg.column(lab)
        labelled = seg.labels[:, j] if allowed is None else seg.labels[:, j] & allowed
        refs[lab] = pick_references(seg.scores[:, j], labelled, references, bin_size)
        log(f"references of {lab}: {len(refs[lab])} (one per bin holding a {lab} segment"
            + (f", up to {references}" if references is not None else "") + ")")
    clusters = {lab: np.searchsorted(traj_starts, index.starts[r], side="right") - 1 for lab, r in refs.items()}
    results, table, per_ref = {}, [], {lab: {} for lab in target_labels}
    for m, (emb, info, _) in per_method.items():
        unit = normalise(emb)
        neigh, rows, n_over = search(unit, seg, index, data["qpos"], ref_row, bin_size, top, allowed, ks[m])
        agree = {}
        for lab in target_labels:
            matrix = reference_matrix(unit, refs[lab], bin_size, top, allowed)
            agree[lab], per_ref[lab][m] = label_statistics(seg, lab, refs[lab], matrix, trajectory, clusters[lab],
                                                           base[lab], ref_row, rows)
        table += [{"method": m, "label": lab, "agreement": a["agreement"], "mean": a["mean"], "ci_low": a["ci95"][0],
                   "ci_high": a["ci95"][1], "references": a["references"], "excluded": a["excluded"]["total"],
                   "base_rate": round(base[lab], 4)} for lab, a in agree.items()]
        results[m] = dict(run=info, neighbours=neigh, label_agreement=agree, overlapping_neighbours=n_over,
                          excluded_neighbours=sum(n["excluded"] for n in neigh))
    diffs = {lab: comparisons(per_ref[lab], clusters[lab]) for lab in target_labels}
    gaps = {lab: oracle_gaps(per_ref[lab], clusters[lab], diffs[lab]) for lab in target_labels}
    timings["search_s"] = round(time.perf_counter() - t0, 2)

    groups, video_rows = neighbour_groups(results, {m: v[1]["k"] for m, v in per_method.items()}, data, index,
                                          t_ref, seg.names_at(ref_row), loc, VIDEO_NEIGHBOURS)
    summary = summary_markdown(reference, t_ref, loc, seg.names_at(ref_row), bin_size, results, base, dataset_line,
                               diffs, gaps)
    out_dir = Path(dest) if dest else out / ref.name / "neighbours" / (ref_name + (f"-seed{seed}" if seed else ""))
    written = write_replays(out_dir, "neighbours", groups, video_rows if video else None, humanoid_env_for(ref.name),
                            summary, timings, fps=fps, progress=progress, title=dataset_line)
    curves = {f"{m} {lab}": a["precision_at_k"] for m, r in results.items() for lab, a in r["label_agreement"].items()}
    from viz.precision_plot import write_precision_plot

    plot = write_precision_plot(out_dir / "precision_at_k.png", curves, base, title=f"precision@k, {reference}: "
                                f"{dataset_line.rsplit(', ', 1)[0]}") if curves else None
    if plot is None:
        (out_dir / "precision_at_k.png").unlink(missing_ok=True)  # an earlier run's plot this one does not list
    else:
        written["precision_at_k"] = plot

    timings["total_s"] = round(time.perf_counter() - t_start, 2)
    report = dict(
        dataset=dict(name=ref.name, path=str(ref.train_path), source=ref.source, sha256=sha, steps=int(n_steps),
                     trajectories=int(len(traj_starts))),
        reference=dict(spec=reference, row=ref_row, k=k, labels=seg.names_at(ref_row),
                       scores=seg.scores_at(ref_row), **loc, **window_facts(index, t_ref, k)),
        search=dict(segments=n_seg, bin_size=bin_size, bin_option=bin_option, bins=bins, top=top,
                    references=references if references is not None else "all", reference_rule=REFERENCE_RULE,
                    leak_rule=LEAK_RULE, rule=SEARCH_RULE, warnings=bin_notes, full_windows_only=full_windows_only,
                    full_windows=int(full_windows(index, k).sum()), seed=seed,
                    truncated_neighbours={m: sum(n["truncated"] for n in r["neighbours"]) for m, r in results.items()},
                    excluded_neighbours={m: {lab: a["excluded"]["total"] for lab, a in r["label_agreement"].items()}
                                         for m, r in results.items()}),
        statistics=dict(interval="95 % bootstrap clustered by the references' trajectories (scipy.stats.bootstrap, "
                                 "BCa, 9999 resamples, rng 0; percentile where BCa is undefined)",
                        preregistration="studies/n1-neighbours.md"),
        labels=dict(names=list(labelling.LABELS), thresholds=labelling.THRESHOLDS, counts=seg.counts(),
                    base_rates=base),
        methods=results, comparisons=diffs, oracle_gap=gaps, summary=summary,
        outputs={k2: v["path"] for k2, v in written.items()}, timings_s=timings,
    )
    pio.write_json_atomic(out_dir / "neighbours.json", report)
    return {"report": report, "table": table, "comparisons": diffs, "summary": summary, "written": written,
            "json": out_dir / "neighbours.json", "groups": groups, "env_name": humanoid_env_for(ref.name)}
