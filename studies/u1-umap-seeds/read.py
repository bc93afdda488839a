"""U1's reading of a committed metrics.json by its rule (``rule.py``); prints what ``reading.txt`` holds.

    .venv/bin/python studies/u1-umap-seeds/read.py [METRICS.json [REFERENCE]]

METRICS.json defaults to this study's committed one, REFERENCE to carl. The secondary arms are read with
their own reference: ``read.py studies/u1-umap-cotrained/metrics.json hiql+carl`` and
``read.py studies/u1-umap-carl-b1024/partial/metrics.json carl-b1024``.
"""

from __future__ import annotations

import json
import runpy
import sys
from pathlib import Path
from types import SimpleNamespace

from probe.config.defaults import PAPER_BUDGET
from probe.stats import verdicts

HERE = Path(__file__).resolve().parent


def load_rule() -> SimpleNamespace:
    """This study's ``rule.py``, run from its path (the study folders are not packages): its names as attributes."""
    return SimpleNamespace(**runpy.run_path(str(HERE / "rule.py")))


def budget_of(metrics: dict, reference: str) -> str | None:
    """The reference run's budget against the paper's (:func:`probe.stats.verdicts.budget_label`), from the
    step and batch size metrics.json records for it (None when it records neither)."""
    run = metrics.get("methods", {}).get(reference, {})
    step, batch = run.get("step"), run.get("config", {}).get("batch_size")
    if step is None or batch is None:
        return None
    return verdicts.budget_label(int(step), int(batch), PAPER_BUDGET["steps"], PAPER_BUDGET["batch_size"])


def _label(reference: str) -> str:
    return "CARL" if reference == "carl" else reference  # the committed reading names the main reference so


def reading(metrics: dict, reference: str = "carl") -> str:
    """The reading, line by line: the seeds, each method's primary metric, each paired difference with its
    interval, and the rule's verdict (or why there is none)."""
    rule = load_rule()
    summary, paired = metrics["summary"][rule.PROBE], metrics["paired"][rule.PROBE]
    lines = [f"seeds {metrics['seeds']}"]
    for meth, e in summary.items():
        lines.append(f"{meth:20s} kmeans_ari {e['kmeans_ari']['mean']:.3f} ± {e['kmeans_ari']['sd'] or 0:.3f} per seed "
                     f"{ {k: round(v, 3) for k, v in e['kmeans_ari']['per_seed'].items()} }  hdbscan_ari "
                     f"{e['hdbscan_ari']['mean']:.3f}  kmeans_nmi {e['kmeans_nmi']['mean']:.3f}")
    ablations = rule.ablations_of(reference)
    for meth in [a for a in ablations if a in paired] + [x for x in paired if x not in ablations]:
        d = paired[meth]["kmeans_ari"]
        lines.append(f"{reference} - {meth:20s} {d['mean']:+.3f} CI {[round(x, 3) for x in d['ci95']]} diffs "
                     f"{ {k: round(v, 3) for k, v in d['diffs'].items()} } -> {d['verdict']}")
    v = rule.study_verdict(summary, paired, reference)
    if v is None:
        lines.append(f"no verdict: {reference} or one of {ablations} is missing, or too few seeds")
    else:
        who = _label(reference)
        lines.append(f"{who} beats: {v['reference_better_than']} | ablation beats CARL: {v['better_than_reference']} "
                     f"| {who} hdbscan above every ablation: {v['hdbscan_ari_above_every_ablation']} "
                     f"| verdict: {verdicts.with_budget(v['verdict'].upper(), budget_of(metrics, reference))}")
    return "\n".join(lines) + "\n"


def main(argv: list[str]) -> int:
    """Print the reading of ``argv[0]`` (default: the committed metrics.json) with reference ``argv[1]``."""
    path = Path(argv[0]) if argv else HERE / "metrics.json"
    sys.stdout.write(reading(json.loads(path.read_text()), argv[1] if len(argv) > 1 else "carl"))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
