"""Nearest neighbours of a reference segment, as in the paper's App. "Humanoid Visualization
Details" (DESIGN §6): cosine similarity to the reference, consecutive bins of segments,
the best match per bin (the reference's own bin excluded), the top matches across bins;
each segment centred at its own starting (x, y).

Positions here are rows of the segment index (``SegmentIndex.starts[pos]`` is the dataset
index of the segment's first state); bins are consecutive rows.

:func:`find_neighbours` is ``probe neighbours``' entry point: embeddings per method
(:func:`method_embeddings`), behaviour labels, the search (:func:`search`), label agreement
(:func:`label_agreement`), the replays (:mod:`probe.replay`) and ``neighbours.json``.
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Callable

import numpy as np

from probe import io as pio
from probe.errors import ProbeError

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


def pick_references(scores: np.ndarray, labelled: np.ndarray, n: int, bin_size: int) -> np.ndarray:
    """The ``n`` best-fitting labelled rows, at most one per bin (so that references are not
    near-copies of one another), best first."""
    masked = np.where(labelled, scores, -np.inf)
    nb = n_bins(len(masked), bin_size)
    padded = np.full(nb * bin_size, -np.inf)
    padded[:len(masked)] = masked
    grid = padded.reshape(nb, bin_size)
    best = np.argmax(grid, axis=1)
    vals = grid[np.arange(nb), best]
    rows = np.arange(nb) * bin_size + best
    ok = np.isfinite(vals)
    rows, vals = rows[ok], vals[ok]
    order = np.lexsort((rows, -vals))[:n]
    return rows[order]


def overlaps(starts: np.ndarray, goals: np.ndarray, ref_row: int, rows: np.ndarray) -> np.ndarray:
    """(len(rows),) bool: the row's window shares a state with the reference's window."""
    rows = np.asarray(rows, np.int64)
    s, g = starts[ref_row], goals[ref_row]
    return (starts[rows] <= g) & (goals[rows] >= s)


# --- the study: embeddings, search, agreement, report ------------------------------------

VIDEO_NEIGHBOURS = 3  # neighbours beside the reference in the mp4 (the paper's figure shows three)
SEARCH_RULE = ("cosine; best per bin of consecutive segments, the reference's bin excluded; top across bins")


def method_embeddings(methods: list[str], out: Path, ref, data: dict, sha: str, family_cfg: dict, seed: int,
                      progress: bool = True, device: str = "cpu") -> tuple[dict, dict]:
    """``{method: (embeddings, info, SegmentIndex)}`` in ``methods`` order, and seconds per method.

    Trained methods use their ``seed<S>`` run under ``out`` (its own k, cached); random is φ
    at its seeded initialisation with the first trained run's architecture and k
    (:func:`probe.embed.random_config`; the family's defaults when no method is trained).
    """
    from probe import embed
    from probe.runs import find_runs

    runs = find_runs(out, ref.name)
    result, timings, cfgs = {}, {}, {}
    trained = [m for m in methods if m != "random"]
    for m in trained:
        dirs = [d for d in runs.get(m, []) if d.name == f"seed{seed}"]
        if not dirs:
            have = ", ".join(f"{k} ({', '.join(d.name for d in v)})" for k, v in runs.items()) or "none"
            raise ProbeError(f"no trained {m!r} run (seed {seed}) for {ref.name} under {out} (runs there: {have}); "
                             f"train one with `probe train-ablations --dataset {ref.train_path} --methods {m} "
                             f"--out {out}`, or pick --methods")
        cfgs[m] = json.loads((dirs[0] / "config.json").read_text()) if (dirs[0] / "config.json").exists() else {}
        if cfgs[m].get("dataset_sha256") not in (None, sha):
            raise ProbeError(f"the {m} run in {dirs[0]} was trained on another file than {ref.train_path} "
                             "(sha256 differs); retrain it or pass the file it was trained on with --dataset")
        result[m] = embed.run_embeddings(dirs[0], data, sha, progress=progress, device=device)
        timings[f"embed_{m}_s"] = result[m][1]["seconds"]
    if "random" in methods:
        k = result[trained[0]][1]["k"] if trained else family_cfg["k"]
        cfg = embed.random_config(family_cfg, cfgs[trained[0]] if trained else None)
        result["random"] = embed.random_embeddings(out / ref.name / "random" / f"seed{seed}", cfg, data, k, sha,
                                                   seed=seed, progress=progress, device=device)
        timings["embed_random_s"] = result["random"][1]["seconds"]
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
    warnings = []
    if bins < MIN_BINS_PER_TOP * top:
        warnings.append(f"only {bins} bins of {bin_size} segments for a top {top} (fewer than "
                        f"{MIN_BINS_PER_TOP} x top): the top {top} takes a large share of all bins, so label "
                        "agreement drifts towards the base rate by construction; "
                        + ("bins are never shorter than k: more data is the remedy" if auto
                           else "try --bin auto or more data"))
    if bin_size < k:
        warnings.append(f"bin size {bin_size} is shorter than k = {k}: neighbouring bins hold overlapping segments")
    if bins - 1 < top:
        warnings.append(f"only {bins - 1} bins besides the reference's: fewer than {top} neighbours")
    return warnings


def full_windows(index, k: int) -> np.ndarray:
    """(segments,) bool: the segment's k-step window ends inside its trajectory (t + k at or
    before the trajectory's last state), so it holds all k + 1 states."""
    starts = np.asarray(index.starts, np.int64)
    return starts + k <= np.asarray(index.end_of)[starts]


def search(unit: np.ndarray, seg, index, qpos: np.ndarray, ref_row: int, bin_size: int,
           top: int, allowed: np.ndarray | None = None, k: int | None = None) -> tuple[list[dict], np.ndarray, int]:
    """The top neighbours of ``ref_row`` in unit-length embeddings: report entries (rank, row,
    dataset index, similarity, labels, overlap with the reference, start (x, y) and, with
    ``k``, ``states`` in the window and ``truncated``), their rows, and how many overlap the
    reference's window. ``allowed``: rows that may match (:func:`bin_search`)."""
    rows, vals = bin_search(cosine_to(unit, ref_row), ref_row, bin_size, top, allowed)
    over = overlaps(seg.starts, seg.goals, ref_row, rows)
    neigh = [dict(rank=r + 1, row=int(row), dataset_index=int(index.starts[row]), similarity=round(float(v), 5),
                  labels=seg.names_at(int(row)), overlaps_reference=bool(o),
                  start_xy=[round(float(x), 3) for x in qpos[index.starts[row], :2]])
             for r, (row, v, o) in enumerate(zip(rows, vals, over))]
    if k is not None:
        from probe.replay import window_facts

        for n in neigh:
            facts = window_facts(index, n["dataset_index"], k)
            n.update(states=facts["states"], truncated=facts["truncated"])
    return neigh, rows, int(over.sum())


def label_agreement(unit: np.ndarray, seg, index, label: str, rows: np.ndarray, n_references: int, bin_size: int,
                    top: int, base_rate: float, allowed: np.ndarray | None = None) -> dict:
    """Share of the neighbour ``rows`` carrying ``label``, and its spread over the ``n_references``
    best-fitting references of the label (at most one per bin; only ``allowed`` rows, when
    given, as references and as matches), against the base rate."""
    j = seg.column(label)
    labelled = seg.labels[:, j] if allowed is None else seg.labels[:, j] & allowed
    refs = pick_references(seg.scores[:, j], labelled, n_references, bin_size)
    scores = [agreement(seg.labels, bin_search(cosine_to(unit, int(r)), int(r), bin_size, top, allowed)[0], j)
              for r in refs]
    return dict(agreement=agreement(seg.labels, rows, j), base_rate=base_rate, references=len(refs),
                mean=float(np.mean(scores)), std=float(np.std(scores)), min=float(np.min(scores)),
                max=float(np.max(scores)), reference_indices=[int(index.starts[r]) for r in refs],
                per_reference=[round(float(x), 4) for x in scores])


def summary_markdown(spec: str, t_ref: int, loc: dict, ref_labels: list[str], bin_size: int, results: dict,
                     base: dict, dataset: str = "") -> str:
    """The agreement table as markdown (shown beside the replays in the recording), with the
    dataset line and the count of truncated windows per method."""
    truncated = {m: sum(bool(n.get("truncated")) for n in r["neighbours"]) for m, r in results.items()}
    lines = [f"# neighbours of {spec}", ""] + ([f"- dataset: {dataset}"] if dataset else []) + [
             f"- reference: dataset index {t_ref} (trajectory {loc['trajectory']}, step {loc['step_in_trajectory']}), "
             f"labels: {', '.join(ref_labels) or 'none'}; bins of {bin_size}; every replay centred at its own start",
             "- truncated windows (run past their trajectory's end, shorter than k + 1 states): "
             + ", ".join(f"{m} {c} of {len(results[m]['neighbours'])}" for m, c in truncated.items()),
             "", "| method | label | agreement | mean over references | base rate |", "|---|---|---|---|---|"]
    for m, res in results.items():
        for lab, a in res["label_agreement"].items():
            lines.append(f"| {m} | {lab} | {a['agreement']:.2f} | {a['mean']:.2f} ± {a['std']:.2f} "
                         f"({a['references']}) | {base[lab]:.2f} |")
    return "\n".join(lines)


def check_options(methods: list[str], top: int, references: int) -> None:
    """ProbeError for an unknown or repeated method, or a top / references count below 1."""
    from models import METHODS

    unknown = [m for m in methods if m not in METHODS]
    if unknown:
        raise ProbeError(f"unknown method {unknown[0]!r}: choose from {', '.join(METHODS)}")
    if len(set(methods)) != len(methods):
        raise ProbeError(f"--methods lists a method twice: {','.join(methods)}")
    if top < 1:
        raise ProbeError(f"--top must be at least 1, got {top}")
    if references < 1:
        raise ProbeError(f"--references must be at least 1, got {references}")


def find_neighbours(reference: str, env: str = "humanoidmaze", dataset: str | Path | None = None,
                    methods: tuple[str, ...] | list[str] = ("carl", "random"), top: int = 30,
                    bin_option: int | str = PAPER_BIN, references: int = 20, seed: int = 0, out: str | Path = "runs",
                    device: str = "cpu", progress: bool = False, video: bool = True,
                    full_windows_only: bool = False, fps: float | None = None,
                    log: Callable[[str], None] | None = None) -> dict:
    """``probe neighbours`` as a function: embed, label, search, agreement, replays, neighbours.json.

    ``reference`` is a behaviour name (the segment that fits it best) or ``index:T``;
    ``bin_option`` an integer or ``auto``. By default every segment may match and windows
    that run past their trajectory's end are marked ``truncated`` (json, captions, viewers);
    ``full_windows_only`` searches (and picks references among) full k-step windows only, as
    the paper's "every k step segment" reads. ``fps`` None: the mp4 plays in real time.
    ``log`` receives progress lines (dataset, reference, warnings, bins) as they arise.
    Returns ``{"report": <neighbours.json>, "table": <one row per method and label>,
    "written": <output name -> facts with path>, "json": <path of neighbours.json>,
    "groups": <the replay groups>, "env_name": <the env replaying them>}``.
    """
    from probe import config, datasets, labels as labelling
    from probe.replay import load_humanoid_dataset, neighbour_groups, parse_reference, row_of_index, where, \
        window_facts, write_replays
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
    log(f"dataset {ref.name} ({ref.source}): {len(data['observations'])} steps from {ref.train_path}")

    per_method, emb_t = method_embeddings(methods, out, ref, data, sha, family_cfg, seed, progress, device)
    timings.update(emb_t)
    ks = {m: v[1]["k"] for m, v in per_method.items()}
    k = ks[methods[0]]
    if len(set(ks.values())) > 1:
        log(f"warning: methods use different k ({ks}); labels and bins use k = {k} (of {methods[0]}), "
            "each replay its method's own k")
    index = next(v[2] for v in per_method.values() if v[1]["k"] == k)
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
    warnings = bin_warnings(bins, bin_size, top, k, bin_option == "auto")
    for w in warnings:
        log(f"warning: {w}")
    log(f"bins: {bins} of {bin_size} segments ({n_seg} segments)")

    t0 = time.perf_counter()
    base = seg.base_rates()
    results, table = {}, []
    allowed = full_windows(index, k) if full_windows_only else None
    if allowed is not None:
        log(f"full windows only: {int(allowed.sum())} of {n_seg} segments hold all k + 1 = {k + 1} states")
    for m, (emb, info, _) in per_method.items():
        unit = normalise(emb)
        neigh, rows, n_over = search(unit, seg, index, data["qpos"], ref_row, bin_size, top, allowed, ks[m])
        agree = {lab: label_agreement(unit, seg, index, lab, rows, references, bin_size, top, base[lab], allowed)
                 for lab in target_labels}
        table += [{"method": m, "label": lab, "agreement": a["agreement"], "references": a["references"],
                   "mean_agreement": a["mean"], "std": a["std"], "base_rate": base[lab]} for lab, a in agree.items()]
        results[m] = dict(run=info, neighbours=neigh, label_agreement=agree, overlapping_neighbours=n_over)
    timings["search_s"] = round(time.perf_counter() - t0, 2)

    groups, video_rows = neighbour_groups(results, {m: v[1]["k"] for m, v in per_method.items()}, data, index,
                                          t_ref, seg.names_at(ref_row), loc, VIDEO_NEIGHBOURS)
    dataset_line = f"{ref.name} ({ref.source}), {len(data['observations'])} steps, {ref.train_path}"
    summary = summary_markdown(reference, t_ref, loc, seg.names_at(ref_row), bin_size, results, base, dataset_line)
    out_dir = out / ref.name / "neighbours" / ref_name
    written = write_replays(out_dir, "neighbours", groups, video_rows if video else None, humanoid_env_for(ref.name),
                            summary, timings, fps=fps, progress=progress)

    timings["total_s"] = round(time.perf_counter() - t_start, 2)
    report = dict(
        dataset=dict(name=ref.name, path=str(ref.train_path), source=ref.source, sha256=sha,
                     steps=int(len(data["observations"]))),
        reference=dict(spec=reference, row=ref_row, k=k, labels=seg.names_at(ref_row),
                       scores=seg.scores_at(ref_row), **loc, **window_facts(index, t_ref, k)),
        search=dict(segments=n_seg, bin_size=bin_size, bin_option=bin_option, bins=bins, top=top,
                    references=references, rule=SEARCH_RULE, warnings=warnings, full_windows_only=full_windows_only,
                    full_windows=int(full_windows(index, k).sum()),
                    truncated_neighbours={m: sum(n["truncated"] for n in r["neighbours"]) for m, r in results.items()}),
        labels=dict(names=list(labelling.LABELS), thresholds=labelling.THRESHOLDS, counts=seg.counts(),
                    base_rates=base),
        methods=results, outputs={k2: v["path"] for k2, v in written.items()}, timings_s=timings,
    )
    pio.write_json_atomic(out_dir / "neighbours.json", report)
    return {"report": report, "table": table, "written": written, "json": out_dir / "neighbours.json",
            "groups": groups, "env_name": humanoid_env_for(ref.name)}
