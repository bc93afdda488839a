"""U2's reading of a metrics.json by its rule (``rule.py``); prints what ``reading.txt`` holds.

    .venv/bin/python studies/u2-umap-symmetric/read.py [METRICS.json]

METRICS.json defaults to this study's committed one (written by ``run.sh``). Each verdict carries the
budget of the reference runs against the paper's (U1's reader's :func:`budget_of`, the words of
:func:`probe.stats.verdicts.budget_label`).
"""

from __future__ import annotations

import json
import runpy
import sys
from pathlib import Path
from types import SimpleNamespace

from probe.stats import verdicts

HERE = Path(__file__).resolve().parent
REPORTED = ("disjoint_bacc_embedding", "disjoint_bacc_umap", "spectral_ari_embedding", "spectral_ari_umap",
            "kmeans_ari", "hdbscan_ari")  # reported beside the decision metrics, deciding nothing


def load(study: str, name: str) -> SimpleNamespace:
    """``studies/<study>/<name>.py``, run from its path (the study folders are not packages): its names."""
    return SimpleNamespace(**runpy.run_path(str(HERE.parent / study / f"{name}.py")))


def _mean_sd(entry: dict | None) -> str:
    if not entry or entry.get("mean") is None:
        return "-"
    return f"{entry['mean']:.3f}" + (f" ± {entry['sd']:.3f}" if entry.get("sd") is not None else "")


def _diff(d: dict | None) -> str:
    if not d or d.get("mean") is None:
        return "-"
    ci = f" CI [{d['ci95'][0]:+.3f}, {d['ci95'][1]:+.3f}]" if d.get("ci95") else " (no interval)"
    return f"{d['mean']:+.3f}{ci} diffs { {k: round(v, 3) for k, v in d['diffs'].items()} }"


def reading(metrics: dict) -> str:
    """The reading, line by line: the seeds, each method's decision and reported metrics (mean ± sd over
    training seeds), each comparison carl − method with its interval and reading, then the two questions'
    verdicts and the claim's, each with its budget (or why there is no verdict)."""
    rule = load("u2-umap-symmetric", "rule")
    budget = load("u1-umap-seeds", "read").budget_of(metrics, rule.REFERENCE)
    summary = metrics.get("summary", {}).get(rule.PROBE, {})
    paired = metrics.get("paired", {}).get(rule.PROBE, {})
    seeds = metrics.get("seeds", {})
    lines = [f"U2, {rule.PROBE} probe: training seeds {seeds.get('run_seeds')}, UMAP seeds {seeds.get('umap_seeds')}, "
             f"reference {seeds.get('reference')}"]
    decision = [key for spaces in rule.QUESTIONS.values() for key in spaces.values()]
    for meth, entry in summary.items():
        lines.append(f"{meth:20s} " + "  ".join(f"{k} {_mean_sd(entry.get(k))}" for k in decision))
        lines.append(f"{'':20s} reported: " + "  ".join(f"{k} {_mean_sd(entry.get(k))}" for k in REPORTED))
    for question, spaces in rule.QUESTIONS.items():
        for space, key in spaces.items():
            for meth in [*rule.ABLATIONS, "random"]:
                d = paired.get(meth, {}).get(key)
                word = rule.interval_reading(d) or "no reading (fewer than 2 paired seeds)"
                note = "" if meth in rule.ABLATIONS else " (not deciding)"
                lines.append(f"{question:8s} {space:5s} carl - {meth:18s} {_diff(d)} -> {word}{note}")
    v = rule.verdict_of(metrics)
    if v is None:
        lines.append(f"no verdict: the {rule.PROBE} probe's pairs, an ablation of {list(rule.ABLATIONS)} or a "
                     "decision metric is missing, the reference is not carl, or a comparison has fewer than 2 "
                     "paired seeds")
    else:
        for question, q in v["questions"].items():
            lines.append(f"{question}: {verdicts.with_budget(q['verdict'], budget)}")
        lines.append(f"claim 'tight and disjoint': {verdicts.with_budget(v['claim'], budget)}")
    return "\n".join(lines) + "\n"


def main(argv: list[str]) -> int:
    """Print the reading of ``argv[0]`` (default: the committed metrics.json)."""
    sys.stdout.write(reading(json.loads(Path(argv[0] if argv else HERE / "metrics.json").read_text())))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
