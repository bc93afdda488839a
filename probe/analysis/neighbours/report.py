"""The report stage of ``probe neighbours``: the summary markdown, the replays (rerun, viser,
mp4: :mod:`probe.analysis.neighbours.replay`), the precision@k plot and ``neighbours.json``.
It writes what :mod:`probe.analysis.neighbours.search` found and
:mod:`probe.analysis.neighbours.study` measured; nothing here is refused.
"""

from __future__ import annotations

from pathlib import Path

from probe.analysis.neighbours import labels as labelling
from probe.analysis.neighbours.replay import write_replays
from probe.analysis.neighbours.search import LEAK_RULE, REFERENCE_RULE, SEARCH_RULE, full_windows, window_facts
from probe.core import io as pio
from viz.precision_plot import write_precision_plot as plot_curves

STATISTICS = dict(interval="95 % bootstrap clustered by the references' trajectories (scipy.stats.bootstrap, "
                           "BCa, 9999 resamples, rng 0; percentile where BCa is undefined)",
                  preregistration="studies/n1-neighbours.md")


def _ci(mean, ci) -> str:
    if mean is None:
        return "-"
    return f"{mean:.3f}" + (f" [{ci[0]:.3f}, {ci[1]:.3f}]" if ci and ci[0] is not None else "")


def summary_markdown(inp, study: dict) -> str:
    """The agreement table as markdown (shown beside the replays in the recording, printed and
    kept in neighbours.json) of the checked inputs ``inp`` (:class:`probe.analysis.neighbours.find.Inputs`) and
    their ``study`` (:func:`probe.analysis.neighbours.study.label_study`): the dataset line, the reference, the
    reference and leakage rules, truncated windows, agreement per method with its 95 % interval, the excluded
    neighbours, the paired differences and the oracle gap fractions."""
    spec, t_ref, loc, bin_size, base, dataset = inp.reference, inp.t_ref, inp.loc, inp.bin_size, inp.base, \
        inp.dataset_line
    ref_labels = inp.seg.names_at(inp.ref_row)
    results, comparisons_by_label, gaps_by_label = study["results"], study["comparisons"], study["oracle_gap"]
    truncated = {m: sum(bool(n.get("truncated")) for n in r["neighbours"]) for m, r in results.items()}
    lines = [f"# neighbours of {spec}", ""] + ([f"- dataset: {dataset}"] if dataset else []) + [
             f"- reference: dataset index {t_ref} (trajectory {loc['trajectory']}, step {loc['step_in_trajectory']}), "
             f"labels: {', '.join(ref_labels) or 'none'}; bins of {bin_size}; every replay centred at its own start",
             f"- references: {REFERENCE_RULE}", f"- leakage: {LEAK_RULE}",
             "- intervals: 95 %, bootstrap over the references' trajectories (BCa, scipy.stats.bootstrap)",
             "- truncated windows (run past their trajectory's end, shorter than k + 1 states): "
             + ", ".join(f"{m} {c} of {len(results[m]['neighbours'])}" for m, c in truncated.items()),
             "", "| method | label | agreement (this reference) | mean over references [95 % CI] | references "
             "(trajectories) | excluded (of neighbours) | P@1 | P@10 | base rate |",
             "|---|---|---|---|---|---|---|---|---|"]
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


def write_precision(out_dir: Path, results: dict, base: dict, title: str) -> dict | None:
    """``precision_at_k.png``: one curve per method and label (an earlier run's plot is removed
    when there is no curve); its facts, or None."""
    curves = {f"{m} {lab}": a["precision_at_k"] for m, r in results.items() for lab, a in r["label_agreement"].items()}
    plot = plot_curves(out_dir / "precision_at_k.png", curves, base, title=title) if curves else None
    if plot is None:
        (out_dir / "precision_at_k.png").unlink(missing_ok=True)  # an earlier run's plot this one does not list
    return plot


def write_outputs(inp, scene, results: dict, timings: dict, fps: float | None = None,
                  progress: bool = False) -> dict:
    """The replays of ``scene`` (:class:`probe.analysis.neighbours.replay.Scene`: ``neighbours.rrd``, ``.viser``,
    ``.html`` and, with its video rows, ``.mp4`` and ``.png``) and the precision@k plot of the checked inputs ``inp``
    (:class:`probe.analysis.neighbours.find.Inputs`), into its ``out_dir``; returns output name -> facts with
    path."""
    written = write_replays(inp.out_dir, "neighbours", scene, timings, fps=fps, progress=progress)
    plot = write_precision(inp.out_dir, results, inp.base, f"precision@k, {inp.reference}: "
                                    f"{inp.dataset_line.rsplit(', ', 1)[0]}")
    if plot is not None:
        written["precision_at_k"] = plot
    return written


def neighbours_report(inp, study: dict, summary: str, bin_notes: list[str], written: dict, timings: dict) -> dict:
    """The content of ``neighbours.json``: dataset, reference, search settings and rules, the
    statistics' description, labels, per method results, paired differences, oracle gaps, the
    summary, the outputs and the timings."""
    seg, index, k, ref, results = inp.seg, inp.index, inp.k, inp.ref, study["results"]
    return dict(
        dataset=dict(name=ref.name, path=str(ref.train_path), source=ref.source, sha256=inp.sha, steps=int(inp.n_steps),
                     trajectories=int(len(inp.traj_starts))),
        reference=dict(spec=inp.reference, row=inp.ref_row, k=k, labels=seg.names_at(inp.ref_row),
                       scores=seg.scores_at(inp.ref_row), **inp.loc, **window_facts(index, inp.t_ref, k)),
        search=dict(segments=len(index), bin_size=inp.bin_size, bin_option=inp.bin_option, bins=inp.bins, top=inp.top,
                    references=inp.references if inp.references is not None else "all",
                    reference_rule=REFERENCE_RULE, leak_rule=LEAK_RULE, rule=SEARCH_RULE, warnings=bin_notes,
                    full_windows_only=inp.full_windows_only, full_windows=int(full_windows(index, k).sum()),
                    seed=inp.seed,
                    truncated_neighbours={m: sum(n["truncated"] for n in r["neighbours"]) for m, r in results.items()},
                    excluded_neighbours={m: {lab: a["excluded"]["total"] for lab, a in r["label_agreement"].items()}
                                         for m, r in results.items()}),
        statistics=dict(STATISTICS),
        labels=dict(names=list(labelling.LABELS), thresholds=labelling.THRESHOLDS, counts=seg.counts(),
                    base_rates=inp.base),
        methods=results, comparisons=study["comparisons"], oracle_gap=study["oracle_gap"], summary=summary,
        outputs={k2: v["path"] for k2, v in written.items()}, timings_s=timings,
    )


def write_report(out_dir: Path, report: dict) -> Path:
    """Write ``neighbours.json`` (atomically); its path."""
    path = out_dir / "neighbours.json"
    pio.write_json_atomic(path, report)
    return path


def difference_rows(comparisons: dict) -> list[dict]:
    """The paired differences of agreement as table rows (label, comparison, difference, its 95 % interval, the
    references and trajectories it rests on)."""
    return [dict(label=lab, comparison=f"{c['a']} - {c['b']}", difference=c["difference"], ci_low=c["ci95"][0],
                 ci_high=c["ci95"][1], references=c["references"], trajectories=c["trajectories"])
            for lab, cs in comparisons.items() for c in cs]


def result_notes(report: dict, agreement: bool) -> list[str]:
    """The lines printed after the tables: with ``agreement`` (the reference has a label), each method's share of
    the random-to-oracle gap; then the truncated windows and the timings."""
    lines = [f"{m}: share of the random -> oracle gap closed on {lab}: "
             + (f"{g['fraction']} [{g['ci95'][0]}, {g['ci95'][1]}]" if g["fraction"] is not None else g["note"])
             for lab, gaps in report["oracle_gap"].items() for m, g in gaps.items()] if agreement else []
    truncated = report["search"]["truncated_neighbours"]
    if any(truncated.values()):
        lines.append("truncated windows (past their trajectory's end; marked in the captions, json and viewers): "
                     + ", ".join(f"{m} {c}" for m, c in truncated.items()) + "; --full-windows leaves them out")
    lines.append("\ntimings (s): " + ", ".join(f"{k} {v}" for k, v in report["timings_s"].items()))
    return lines
