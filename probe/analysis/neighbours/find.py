"""``probe neighbours`` as a function (:func:`find_neighbours`): its inputs checked once, at the
edge (:class:`probe.analysis.neighbours.options.NeighbourOptions`, :func:`check_inputs`), then the three stages: search
(:mod:`probe.analysis.neighbours.search`: embeddings, bins, top-k, leakage), study
(:mod:`probe.analysis.neighbours.study`: labels, agreement, precision@k, clustered intervals,
oracle gap) and report (:mod:`probe.analysis.neighbours.report`: neighbours.json, summary,
replays, precision plot).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from probe.analysis import projector
from probe.analysis.encoders.base import Encoder
from probe.analysis.encoders.inputs import segment_members, segments_for
from probe.analysis.encoders.inputs import write_inputs as write_file
from probe.analysis.encoders.load import load_encoders
from probe.analysis.neighbours import labels as labelling
from probe.analysis.neighbours import pairing
from probe.analysis.neighbours import report as reporting
from probe.analysis.neighbours import search as searching
from probe.analysis.neighbours import study as studying
from probe.analysis.neighbours.labels import LABELS
from probe.analysis.neighbours.options import NeighbourOptions
from probe.analysis.neighbours.replay import (
    Scene,
    humanoid_env_for,
    load_humanoid_dataset,
    neighbour_groups,
    parse_reference,
    row_of_index,
    where,
)
from probe.config.limits import in_range
from probe.core.errors import ProbeError
from probe.core.runtime import Runtime
from probe.data import datasets
from probe.data.observations import observation_sizes


@dataclass
class Inputs:
    """Everything :func:`check_inputs` resolved and checked: the options as given, the dataset,
    the trained runs, k, the segments with their labels, the reference and the bins."""

    reference: str
    methods: list[str]
    top: int
    bin_option: int | str
    references: int | None
    seed: int
    out: Path
    out_dir: Path
    full_windows_only: bool
    ref: object  # probe.data.datasets.DatasetRef
    data: dict
    sha: str
    family_cfg: dict
    dataset_line: str
    runs: dict
    k: int
    index: object  # probe.data.segments.SegmentIndex
    seg: object  # probe.analysis.neighbours.labels.SegmentLabels
    ref_row: int
    t_ref: int
    loc: dict
    target_labels: list[str]
    bin_size: int
    bins: int
    traj_starts: np.ndarray
    base: dict  # share of all segments carrying each label
    timings: dict = field(default_factory=dict)
    encoders: list = field(default_factory=list)  # the external encoders (--encoder), loaded and checked
    state: object = None  # probe.analysis.neighbours.pairing.StatePairing of --state-run, or None

    @property
    def n_steps(self) -> int:
        """Steps of the dataset."""
        return len(self.data["observations"])


def _reference_row(reference: str, t_ref: int | None, index, seg) -> tuple[int, list[str], str]:
    """The reference's row, the labels its agreement is measured on, and its output name (``reference``: a
    behaviour label, or ``index`` with ``t_ref``)."""
    if reference == "index":
        row = row_of_index(index, t_ref)
        return row, seg.names_at(row), f"index-{t_ref}"
    return labelling.best_of_label(seg, reference), [reference], reference


def check_inputs(options: NeighbourOptions, runtime: Runtime, log: Callable[[str], None],
                 loaded: tuple | None = None) -> Inputs:
    """Check every input of :func:`find_neighbours` that can be refused, before anything is
    written: the options (:class:`probe.analysis.neighbours.options.NeighbourOptions` checked them when built), the
    dataset (humanoid qpos; ``loaded``, (ref, data, sha256), when the caller has loaded it), the trained runs
    (:func:`probe.analysis.neighbours.search.method_runs`), the external
    encoders (``--encoder`` specs: names, files, input widths; :func:`external_encoders`), the state pairing
    (``--state-run``: :func:`probe.analysis.neighbours.pairing.check_state_pairing`) and the reference (a
    labelled segment, or a segment start); ProbeError naming the first problem. Logs the dataset and
    the reference."""
    # torch (~0.7 s) only on this path: the command imports this module and refuses bad options before torch loads
    from probe.data.segments import SegmentIndex

    kind, t_ref = parse_reference(options.reference)
    methods, seed, top = list(options.methods), options.seed, options.top
    out, timings, t0 = Path(options.out), {}, time.perf_counter()
    ref, data, sha = loaded or load_humanoid_dataset(options.env, options.dataset)
    family_cfg = searching.family_config(ref)
    timings["load_s"] = round(time.perf_counter() - t0, 2)
    n_steps = len(data["observations"])
    log(f"dataset {ref.name} ({ref.source}): {n_steps} steps from {ref.train_path}")
    found = searching.method_runs(methods, out, ref, sha, seed, options.runs)
    externals = external_encoders(options.encoders, methods, out, ref, data, runtime.device)
    state = pairing.check_state_pairing(options.state_runs, options.state_dataset, (ref, data, sha),
                                        methods + [e.name for e in externals], seed, log)
    k = first_k(methods, found, state, family_cfg)
    index = SegmentIndex(data, k, 1)  # segment starts and goals do not depend on the action stride
    t0 = time.perf_counter()
    seg = labelling.label_segments(data, index)
    timings["labels_s"] = round(time.perf_counter() - t0, 2)
    ref_row, target_labels, ref_name = _reference_row(kind, t_ref, index, seg)
    t_ref = int(index.starts[ref_row])
    loc = where(data, t_ref)
    log(f"reference {options.reference}: segment at dataset index {t_ref} (trajectory {loc['trajectory']}, "
        f"step {loc['step_in_trajectory']}, start (x, y) = {tuple(loc['start_xy'])}), k = {k}")
    log(f"  labels: {', '.join(seg.names_at(ref_row)) or 'none'}; scores: {seg.scores_at(ref_row)}")
    bin_size = searching.resolve_bin(options.bin_option, len(index), top, k)
    out_dir = (Path(options.dest) if options.dest else
               out / ref.name / "neighbours" / (ref_name + (f"-seed{seed}" if seed else "")))
    return Inputs(reference=options.reference, methods=methods, top=top, bin_option=options.bin_option,
                  references=options.references, seed=seed, out=out, out_dir=out_dir,
                  full_windows_only=options.full_windows_only, ref=ref, data=data,
                  sha=sha, family_cfg=family_cfg, dataset_line=f"{ref.name} ({ref.source}), {n_steps} steps, "
                  f"{ref.train_path}", runs=found, k=k, index=index, seg=seg, ref_row=ref_row, t_ref=t_ref, loc=loc,
                  target_labels=target_labels, bin_size=bin_size, bins=searching.n_bins(len(index), bin_size),
                  traj_starts=datasets.dataset_bounds(data)[0], base=seg.base_rates(), timings=timings,
                  encoders=externals, state=state)


def first_k(methods: list[str], runs: dict, state, family_cfg: dict) -> int:
    """The k of the labels and bins: the first trained method's, else the first state run's (``state``, a
    :class:`probe.analysis.neighbours.pairing.StatePairing` or None), else the family's."""
    trained = [runs[m][1] for m in methods if m in runs] + [cfg for _, cfg in (state.runs.values() if state else [])]
    return int(trained[0].get("k", family_cfg["k"])) if trained else int(family_cfg["k"])


def observation_width(data: dict) -> int:
    """The width of one observation: its columns, or H·W·C for image frames."""
    return observation_sizes(data["observations"].shape)["obs_dim"]


def external_encoders(specs: list | None, methods: list[str], out: Path, ref, data: dict,
                      device: str = "cpu") -> list:
    """The ``--encoder`` encoders (:func:`probe.analysis.encoders.load.load_encoders`; an
    :class:`probe.analysis.encoders.base.Encoder` given as it is, e.g. a notebook's own φ): names other than every
    method's (known, listed, or a run under ``out``) and each other's, inputs of the dataset's observations' layout
    and width (:meth:`probe.analysis.encoders.base.Encoder.check_observations`)."""
    if not specs:
        return []
    # torch (~0.7 s) only on this path: the command imports this module and refuses bad options before torch loads
    from probe.training.runs import find_runs

    taken = list(searching.known_methods()) + list(methods) + list(find_runs(out, ref.name))
    built = [e for e in specs if isinstance(e, Encoder)]
    names = [e.name for e in built]
    for name in names:
        if name in taken or names.count(name) > 1:
            raise ProbeError(f"encoder {name!r} takes a method's or another encoder's name; give it its own")
    encoders = load_encoders([e for e in specs if not isinstance(e, Encoder)], taken + names, device) + built
    for enc in encoders:
        enc.check_observations(data["observations"], ref.name)
    return encoders


def _search_notes(inp: Inputs, ks: dict[str, int], log: Callable[[str], None]) -> list[str]:
    """Log why the search may mislead (methods of other k, too few bins); the bin warnings."""
    if len(set(ks.values())) > 1:
        log(f"warning: methods use different k ({ks}); labels and bins use k = {inp.k} (of {inp.methods[0]}), "
            "each replay its method's own k")
    notes = searching.bin_warnings(inp.bins, inp.bin_size, inp.top, inp.k, inp.bin_option == "auto")
    for w in notes:
        log(f"warning: {w}")
    log(f"bins: {inp.bins} of {inp.bin_size} segments ({len(inp.index)} segments; "
        f"{searching.bin_rule(inp.bin_option)})")
    return notes


def find_neighbours(options: NeighbourOptions, runtime: Runtime | None = None,
                    log: Callable[[str], None] | None = None, loaded: tuple | None = None) -> dict:
    """``probe neighbours`` as a function: embed, label, search, agreement, replays, neighbours.json.

    ``options`` (:class:`probe.analysis.neighbours.options.NeighbourOptions`): ``reference`` is a behaviour name
    (the segment that fits it best) or ``index:T``; ``bin_option`` an integer or ``auto`` (the default,
    :data:`probe.analysis.neighbours.search.DEFAULT_BIN`). The trained methods' runs are ``runs``
    (``{method: run directory}``) when given, else their ``seed<S>`` runs under ``out``;
    ``encoders``: ``--encoder NAME=PATH`` specs, searched like the methods (at the labels' k); ``projector``: a
    directory for every method's embeddings in TensorBoard projector format (:func:`write_projector`).
    ``runtime``: the device and progress bars (default: cpu, no bars). ``loaded``: (ref, data, sha256) of a
    dataset the caller has loaded (a notebook's), searched instead of resolving ``env``/``dataset``.
    On a visual dataset (uint8 frames) each method's φ embeds the frames, gathered per batch; the labels,
    replays and statistics come from its qpos as on the state dataset, and the replays show each segment's
    frames beside its humanoid. ``state_runs`` (``{visual method: run trained on the state twin}``) searches
    those runs over the state dataset's segments (the same rows) as ``state-<method>`` and pairs each with its
    visual method (:mod:`probe.analysis.neighbours.pairing`).
    Label agreement is measured over many references
    (:func:`probe.analysis.neighbours.search.pick_references`, up to ``references``; None: all)
    with leaked neighbours excluded (:data:`probe.analysis.neighbours.search.LEAK_RULE`), 95 %
    intervals clustered by trajectory, paired differences and the oracle gap
    (studies/n1-neighbours.md). By default every segment may match and windows that run past
    their trajectory's end are marked ``truncated`` (json, captions, viewers);
    ``full_windows_only`` searches (and picks references among) full k-step windows only, as
    the paper's "every k step segment" reads. ``fps`` None: the mp4 plays in real time. ``log``
    receives progress lines (dataset, reference, warnings, bins) as they arise. Outputs go to
    ``dest``, by default ``<out>/<dataset>/neighbours/<reference>`` for seed 0 and
    ``<reference>-seed<S>`` for another seed (so seeds never overwrite each other); the random
    encoder's embeddings are cached under ``out``. Everything that can be refused is checked
    first (:func:`check_inputs`), before anything is written. Returns ``{"report":
    <neighbours.json>, "table": <one row per method and label>, "comparisons": <paired
    differences>, "summary": <markdown>, "written": <output name -> facts with path>, "json":
    <path of neighbours.json>, "groups": <the replay groups>, "env_name": <the env replaying them>}``.
    """
    runtime = runtime or Runtime(progress=False)
    log = log or (lambda _line: None)
    t_start = time.perf_counter()
    inp = check_inputs(options, runtime, log, loaded)
    timings = inp.timings
    encs = searching.method_encoders(inp.methods, inp.out, inp.ref, inp.data, inp.family_cfg, inp.seed, inp.runs,
                                     inp.encoders)
    per_method, emb_t = searching.embed_all(encs, segments_for(inp.data, inp.index, inp.sha), runtime)
    timings.update(emb_t)
    if inp.state is not None:
        state_methods, state_t = pairing.embed_state(inp.state, inp.index, runtime)
        per_method.update(state_methods)
        timings.update(state_t)
    ks = {m: v[1]["k"] for m, v in per_method.items()}
    bin_notes = _search_notes(inp, ks, log)

    t0 = time.perf_counter()
    allowed = searching.full_windows(inp.index, inp.k) if inp.full_windows_only else None
    if allowed is not None:
        log(f"full windows only: {int(allowed.sum())} of {len(inp.index)} segments hold all k + 1 = {inp.k + 1} states")
    refs = studying.label_references(inp.seg, inp.target_labels, allowed, inp.references, inp.bin_size, log)
    space = searching.SearchSpace(inp.seg, inp.index, inp.data["qpos"], inp.bin_size, inp.top, allowed)
    found = {m: searching.search_method(emb, space, inp.ref_row, refs, ks[m]) for m, (emb, _, _) in per_method.items()}
    study = studying.label_study(inp.seg, found, {m: v[1] for m, v in per_method.items()}, refs,
                                 studying.reference_clusters(inp.traj_starts, inp.index, refs),
                                 searching.trajectory_ids(inp.index), inp.base, inp.ref_row)
    timings["search_s"] = round(time.perf_counter() - t0, 2)

    ref_labels = inp.seg.names_at(inp.ref_row)
    groups, video_rows = neighbour_groups(study["results"], ks, inp.data, inp.index, inp.t_ref, ref_labels, inp.loc,
                                          searching.VIDEO_NEIGHBOURS)
    summary = reporting.summary_markdown(inp, study)
    scene = Scene(groups, video_rows if options.video else None, humanoid_env_for(inp.ref.name), summary,
                  inp.dataset_line)
    written = reporting.write_outputs(inp, scene, study["results"], timings, options.fps, runtime.progress)
    if options.projector is not None:
        written["projector"] = {"path": str(write_projector(options.projector, inp, per_method, inp.seed)["dir"])}
    timings["total_s"] = round(time.perf_counter() - t_start, 2)
    report = reporting.neighbours_report(inp, study, summary, bin_notes, written, timings)
    return {"report": report, "table": study["table"], "comparisons": study["comparisons"], "summary": summary,
            "written": written, "json": reporting.write_report(inp.out_dir, report), "groups": groups,
            "env_name": humanoid_env_for(inp.ref.name)}


def write_projector(dest: str | Path, inp: Inputs, per_method: dict, seed: int = 0) -> dict:
    """Every method's segment embeddings with each segment's row, dataset index, trajectory and behaviour labels
    (one 0/1 column per label), in TensorBoard projector format (:func:`probe.analysis.projector.write_projector`;
    a seeded subsample of 100,000 rows on larger data)."""
    starts = np.asarray(inp.index.starts, np.int64)
    metadata = {"segment": np.arange(len(starts)), "dataset_index": starts,
                "trajectory": np.searchsorted(inp.traj_starts, starts, side="right") - 1,
                **{lab: inp.seg.labels[:, j].astype(np.int8) for j, lab in enumerate(LABELS)}}
    return projector.write_projector(dest, {m: v[0] for m, v in per_method.items()}, metadata, seed=seed)


def write_inputs(dest: str | Path, env: str = "humanoidmaze", dataset: str | Path | None = None,
                 out: str | Path = "runs", methods: tuple[str, ...] | list[str] = ("carl", "random"), seed: int = 0,
                 k: int | None = None) -> dict:
    """``probe inputs neighbours``: every segment (s_t, s_{t+k}) :func:`find_neighbours` embeds for an external
    encoder, with its row (``segment``) and ``dataset_index``, into the inputs file ``dest``, written in chunks
    (:func:`probe.analysis.encoders.inputs.segment_members`). ``k`` None: the k :func:`check_inputs` takes (the
    first trained method's run of ``seed`` under ``out``, else the family's). Returns the file's facts."""
    # torch (~0.7 s) only on this path: the command imports this module and refuses bad options before torch loads
    from probe.data.segments import SegmentIndex

    ref, data, sha = load_humanoid_dataset(env, dataset)
    if k is None:
        family_cfg = searching.family_config(ref)
        found = searching.method_runs(list(methods), Path(out), ref, sha, seed)
        trained = [m for m in methods if m in found]
        k = int(found[trained[0]][1].get("k", family_cfg["k"])) if trained else int(family_cfg["k"])
    index = SegmentIndex(data, in_range("k", k, "--k"), 1)
    dataset_sha = write_file(dest, segment_members(data, index))
    return {"path": str(dest), "sha256": dataset_sha, "rows": {"segments": len(index)},
            "obs_dim": observation_width(data), "k": int(k), "dataset": ref.name}
