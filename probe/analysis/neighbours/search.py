"""Nearest neighbours of a reference segment, as in the paper's App. "Humanoid Visualization
Details": cosine similarity to the reference, consecutive bins of segments,
the best match per bin (the reference's own bin excluded), the top matches across bins.

Positions here are rows of the segment index (``SegmentIndex.starts[pos]`` is the dataset
index of the segment's first state); bins are consecutive rows.

This is the search stage of ``probe neighbours``: embeddings per method
(:func:`method_embeddings`), bins, the top neighbours of a reference (:func:`search`,
:func:`reference_matrix`) with the leaked ones marked (:data:`LEAK_RULE`). The labels and
statistics are :mod:`probe.analysis.neighbours.study`, the outputs
:mod:`probe.analysis.neighbours.report`, the entry point
:func:`probe.analysis.neighbours.find.find_neighbours`.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from probe.config import defaults as config
from probe.core import io as pio
from probe.core.errors import ProbeError
from probe.core.runtime import Runtime

PAPER_BIN = 500  # segments per bin in the paper
MIN_BINS_PER_TOP = 10  # fewer than this many bins per wanted neighbour: a top-N takes nearly every bin
# auto, not the paper's 500, by default: on data too small for 10 x top bins of 500 a fixed 500 biases the agreement
# towards the base rate, and on data large enough auto is 500
DEFAULT_BIN = "auto"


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


def best_per_bin(values: np.ndarray, bin_size: int) -> tuple[np.ndarray, np.ndarray]:
    """(row, value) of the largest value in each bin of ``bin_size`` consecutive rows (ties: the earlier
    row); the last bin is padded with -inf, so a bin without a finite value gives -inf."""
    nb = n_bins(len(values), bin_size)
    padded = np.full(nb * bin_size, -np.inf)
    padded[:len(values)] = values
    grid = padded.reshape(nb, bin_size)
    best = np.argmax(grid, axis=1)
    return np.arange(nb) * bin_size + best, grid[np.arange(nb), best]


def bin_search(sims: np.ndarray, ref_pos: int, bin_size: int, top: int,
               allowed: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Best row per bin of ``bin_size`` consecutive rows (the reference's bin excluded), then
    the ``top`` best of those; returns (rows, similarities), best first. Ties go to the
    earlier row. ``allowed`` (bool per row, e.g. full windows only) leaves the other rows out;
    a bin with no allowed row gives no match. ``bin_size`` and ``top`` are at least 1
    (:func:`probe.analysis.neighbours.find.check_options`)."""
    sims = np.asarray(sims, np.float64)
    if allowed is not None:
        sims = np.where(allowed, sims, -np.inf)
    rows, vals = best_per_bin(sims, bin_size)
    keep = (np.arange(len(rows)) != ref_pos // bin_size) & np.isfinite(vals)
    rows, vals = rows[keep], vals[keep]
    order = np.lexsort((rows, -vals))[:top]  # by similarity, descending; ties: earlier row
    return rows[order], vals[order]


def window_facts(index, t: int, k: int) -> dict:
    """``states`` a k-step window at t holds, ``of`` (k + 1) and ``truncated`` (it runs past its
    trajectory's end, so it holds fewer than k + 1 states)."""
    states = int(min(t + k, index.end_of[t]) - t + 1)
    return {"states": states, "of": int(k + 1), "truncated": states < k + 1}


def pick_references(scores: np.ndarray, labelled: np.ndarray, n: int | None, bin_size: int) -> np.ndarray:
    """References of a label: one per bin of ``bin_size`` consecutive rows that holds a
    labelled row, the best-fitting (highest score; ties: the earlier row) of that bin, in row
    order; with more such bins than ``n``, ``n`` of them evenly spaced over the list (``n``
    None: all). Not the n best-fitting overall, which cluster in a few trajectories."""
    rows, vals = best_per_bin(np.where(labelled, scores, -np.inf), bin_size)
    rows = rows[np.isfinite(vals)]
    if n is not None and len(rows) > n:
        rows = rows[np.unique(np.rint(np.linspace(0, len(rows) - 1, n)).astype(np.int64))]
    return rows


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
    # not at import: probe --help imports this module (the neighbours command's defaults)
    from models import METHODS

    return tuple(METHODS) + EXTRA_METHODS



def trained_methods(methods: list[str]) -> list[str]:
    """The methods of ``methods`` that need a trained run (not random, not the oracle)."""
    return [m for m in methods if m not in ("random",) + EXTRA_METHODS]


def _runs_under(methods: list[str], out: Path, ref, seed: int) -> dict[str, Path]:
    """``{method: its seed<S> run directory}`` found under ``out``; ProbeError naming the train
    command when one is missing."""
    # not at import: probe --help imports this module (the neighbours command's defaults)
    from probe.training.runs import find_runs

    runs = find_runs(out, ref.name)
    found = {}
    for m in methods:
        dirs = [d for d in runs.get(m, []) if d.name == f"seed{seed}"]
        if not dirs:
            have = ", ".join(f"{k} ({', '.join(d.name for d in v)})" for k, v in runs.items()) or "none"
            raise ProbeError(f"no trained {m!r} run (seed {seed}) for {ref.name} under {out} (runs there: {have}); "
                             f"train one with `probe train-ablations --dataset {ref.train_path} --methods {m} "
                             f"--out {out}`, or pick --methods")
        found[m] = dirs[0]
    return found


def _given_runs(methods: list[str], runs: dict) -> dict[str, Path]:
    """``{method: run directory}`` of a caller's map; ProbeError for a method the map lacks, a
    directory without a checkpoint, or a map entry that is not a trained method asked for."""
    extra = sorted(set(runs) - set(methods))
    if extra:
        raise ProbeError(f"runs given for {', '.join(map(repr, extra))}, which --methods does not list as trained")
    found = {}
    for m in methods:
        if m not in runs:
            raise ProbeError(f"no run directory given for {m!r} (given: {', '.join(runs) or 'none'})")
        if not (Path(runs[m]) / "checkpoint.pt").exists():
            raise ProbeError(f"no checkpoint in {runs[m]} (the run given for {m!r})")
        found[m] = Path(runs[m])
    return found


def method_runs(methods: list[str], out: Path, ref, sha: str, seed: int,
                runs: dict[str, str | Path] | None = None) -> dict[str, tuple[Path, dict]]:
    """``{method: (run directory, config)}`` of the trained methods: the directories of ``runs``
    (``{method: run directory}``) when given, else the ``seed<S>`` runs under ``out``;
    ProbeError naming the train command when one is missing, or when one was trained on
    another file. Nothing is written."""
    trained = trained_methods(methods)
    dirs = _runs_under(trained, Path(out), ref, seed) if runs is None else _given_runs(trained, runs)
    found = {}
    for m, d in dirs.items():
        cfg = pio.read_json_bounded(d / "config.json") if (d / "config.json").exists() else {}
        if not isinstance(cfg, dict):
            raise ProbeError(f"{d / 'config.json'} holds a JSON {type(cfg).__name__}, not an object; corrupt or not "
                             "probe's? Remove it")
        if cfg.get("dataset_sha256") not in (None, sha):
            raise ProbeError(f"the {m} run in {d} was trained on another file than {ref.train_path} "
                             "(sha256 differs); retrain it or pass the file it was trained on with --dataset")
        found[m] = (d, cfg)
    return found


def family_config(ref) -> dict:
    """The default training config of the dataset's env family (:func:`probe.config.defaults.dataset_family`;
    a visual family probe has no defaults for takes its state family's k; humanoidmaze's for any other): the k
    and architecture of a search without a trained run."""
    family = config.dataset_family(ref.name)
    for name in (family, config.base_family(family)):
        if name in config.FAMILIES:
            return config.config_for(name)
    return config.config_for("humanoidmaze")


def method_encoders(methods: list[str], out: Path, ref, data: dict, family_cfg: dict, seed: int,
                    runs: dict[str, tuple[Path, dict]], encoders: list | None = None) -> list:
    """The encoders of ``methods`` (:mod:`probe.analysis.encoders`), in order, then the external ``encoders``.

    Trained methods are their runs (``runs`` from :func:`method_runs`: their own k, cached); random is φ
    at its seeded initialisation with the first trained run's architecture
    (:func:`probe.analysis.embed.random_config`; the family's defaults when no method is trained),
    without (x, y) when that run was trained with ``drop_xy`` (cached apart, in ``random-drop-xy``);
    ``oracle`` is :class:`probe.analysis.neighbours.oracle.OracleEncoder`.
    """
    # not at import: probe --help imports this module (the neighbours command's defaults)
    from models import input_mask
    from probe.analysis import embed
    from probe.analysis.encoders.random_init import RandomEncoder
    from probe.analysis.encoders.run_dir import RunEncoder
    from probe.analysis.neighbours.oracle import OracleEncoder

    trained = [m for m in methods if m in runs]
    first_cfg = runs[trained[0]][1] if trained else None
    out_list = []
    for m in methods:
        if m in runs:
            out_list.append(RunEncoder(runs[m][0], m))
        elif m == "random":
            cfg = embed.random_config(family_cfg, first_cfg)
            masked = bool(first_cfg) and input_mask.wanted(first_cfg)
            if masked:
                cfg["drop_xy"] = True
            cache = out / ref.name / ("random-drop-xy" if masked else "random") / f"seed{seed}"
            obs = data["observations"]
            if obs.ndim == 4:  # image frames: φ's trunk reads their shape
                cfg["obs_shape"] = [int(d) for d in obs.shape[1:]]
            enc = RandomEncoder(cfg, int(np.prod(obs.shape[1:])), int(data["actions"].shape[1]), seed, cache)
            enc.drop_xy = masked
            out_list.append(enc)
        elif m == "oracle":
            out_list.append(OracleEncoder())
    return out_list + list(encoders or [])


def embed_all(encoders: list, segments, runtime: Runtime | None = None) -> tuple[dict, dict]:
    """``{name: (embeddings, info, SegmentIndex)}`` of every encoder over ``segments``
    (:class:`probe.analysis.encoders.inputs.Segments`; a run embeds at its own k), in the encoders' order, and
    seconds per encoder, on ``runtime``'s device (default: cpu, no bars). The external encoders embed first, so
    that one refused leaves no cache written."""
    runtime = runtime or Runtime(progress=False)
    progress, device = runtime.progress, runtime.device
    result, timings = {}, {}
    for enc in sorted(encoders, key=lambda e: not e.external):
        t0 = time.perf_counter()
        result[enc.name] = enc.embed_segments(segments, progress=progress, device=device)
        info = result[enc.name][1]
        if getattr(enc, "drop_xy", None) is not None:
            info["drop_xy"] = enc.drop_xy
        timings[f"embed_{enc.name}_s"] = info["seconds"] if not enc.hand_made else round(
            time.perf_counter() - t0, 3)
    return {e.name: result[e.name] for e in encoders}, {f"embed_{e.name}_s": timings[f"embed_{e.name}_s"]
                                                          for e in encoders}


def method_embeddings(methods: list[str], out: Path, ref, data: dict, sha: str, seed: int,
                      runtime: Runtime | None = None, runs: dict | None = None) -> tuple[dict, dict]:
    """``{method: (embeddings, info, SegmentIndex)}`` in ``methods`` order, and seconds per method (for
    notebooks): :func:`method_encoders` (``runs`` from :func:`method_runs`, the ``seed<S>`` runs under ``out``
    when None), embedded by :func:`embed_all` at the first trained run's k (the family's, :func:`family_config`,
    without one)."""
    # not at import: probe --help imports this module (the neighbours command's defaults)
    from probe.analysis.encoders.inputs import segments_for
    from probe.data.segments import SegmentIndex

    family_cfg = family_config(ref)
    runs = method_runs(methods, out, ref, sha, seed) if runs is None else runs
    trained = [m for m in methods if m in runs]
    k = int(runs[trained[0]][1].get("k", family_cfg["k"])) if trained else int(family_cfg["k"])
    encoders = method_encoders(methods, Path(out), ref, data, family_cfg, seed, runs)
    return embed_all(encoders, segments_for(data, SegmentIndex(data, k, 1), sha), runtime)


def resolve_bin(bin_option: int | str, n_segments: int, top: int, k: int) -> int:
    """Segments per bin: an integer (at least 1, checked by
    :func:`probe.analysis.neighbours.find.check_options`), or ``auto`` (:func:`auto_bin`). A bin holds at most
    every segment (``n_segments``): a larger one is the same single bin, and the search pads its bins to full
    length (``--bin 1000000000`` would allocate 7.45 GiB for one bin of a small dataset)."""
    size = auto_bin(n_segments, top, k) if bin_option == "auto" else int(bin_option)
    return max(1, min(size, n_segments))


def bin_rule(bin_option: int | str) -> str:
    """How the bin size was chosen, for the log line of the bins: auto's rule or the given size, and the paper's."""
    if bin_option == "auto":
        return (f"--bin auto, the default: the largest bin of at most {PAPER_BIN} segments, and at least k, that "
                f"leaves {MIN_BINS_PER_TOP} x top bins; --bin {PAPER_BIN} is the paper's setting")
    return f"--bin {bin_option}" + (", the paper's setting" if int(bin_option) == PAPER_BIN else
                                    f"; the paper's is {PAPER_BIN}")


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


@dataclass(frozen=True)
class SearchSpace:
    """What every search over one dataset's segments shares: the segments and their labels, the bins, how many
    neighbours to keep and which rows may match."""

    seg: object  #: the segments' labels (probe.analysis.neighbours.labels.SegmentLabels)
    index: object  #: the segments (probe.data.segments.SegmentIndex)
    qpos: np.ndarray  #: the dataset's qpos (the neighbours' start (x, y))
    bin_size: int  #: segments per bin
    top: int  #: neighbours kept across bins
    allowed: np.ndarray | None = None  #: rows that may match (None: every row; :func:`bin_search`)


def search(unit: np.ndarray, space: SearchSpace, ref_row: int, k: int | None = None
           ) -> tuple[list[dict], np.ndarray, int]:
    """The top neighbours of ``ref_row`` in unit-length embeddings over ``space``: report entries (rank, row,
    dataset index, similarity, labels, overlap with the reference, whether it is excluded as
    leaked (:data:`LEAK_RULE`), start (x, y) and, with ``k``, ``states`` in the window and
    ``truncated``), their rows, and how many overlap the reference's window."""
    # not at import: probe --help imports this module (the neighbours command's defaults)
    from probe.analysis.neighbours.stats import leaked

    seg, index, qpos = space.seg, space.index, space.qpos
    rows, vals = bin_search(cosine_to(unit, ref_row), ref_row, space.bin_size, space.top, space.allowed)
    excluded, over = leaked(seg.starts, seg.goals, trajectory_ids(index), ref_row, rows)
    neigh = [dict(rank=r + 1, row=int(row), dataset_index=int(index.starts[row]), similarity=round(float(v), 5),
                  labels=seg.names_at(int(row)), overlaps_reference=bool(o), excluded=bool(x),
                  start_xy=[round(float(c), 3) for c in qpos[index.starts[row], :2]])
             for r, (row, v, o, x) in enumerate(zip(rows, vals, over, excluded))]
    if k is not None:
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


def search_method(emb: np.ndarray, space: SearchSpace, ref_row: int, refs: dict[str, np.ndarray], k: int) -> dict:
    """One method's search over ``space``: the top neighbours of the replayed reference ``ref_row``
    (:func:`search`: ``neighbours`` entries, their ``rows``, ``overlapping`` count) and, per
    label, the top neighbours of each of its references ``refs`` (``matrices``,
    :func:`reference_matrix`); ``k`` is the method's own."""
    unit = normalise(emb)
    neigh, rows, n_over = search(unit, space, ref_row, k)
    matrices = {lab: reference_matrix(unit, r, space.bin_size, space.top, space.allowed) for lab, r in refs.items()}
    return dict(neighbours=neigh, rows=rows, overlapping=n_over, matrices=matrices)
