"""The reading of N1's committed results (studies/n1-neighbours/n1.json): per setting its seeds,
references and base rate, each method's pooled agreement with its 95 % interval, its
difference to random and CARL's difference to it, the share of the random → oracle gap it
closes, and the verdict of the pre-registered rule (rule.py; secondary settings say so).

    .venv/bin/python studies/n1-neighbours/read.py [path/to/n1.json]

notebooks/neighbours.ipynb prints the same lines (:func:`reading`).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from probe.config.defaults import PAPER_BUDGET
from probe.stats import verdicts

N1_JSON = Path(__file__).resolve().parent / "n1.json"
BATCH_SIZE = 256  # N1's pre-registered batch (studies/n1-neighbours.md); n1.json records the steps only


def budget(r: dict) -> str | None:
    """The setting's budget against the paper's: its (validation-best) step at N1's batch, or the largest of
    its steps over seeds and methods with their range; None when n1.json records no step."""
    steps = sorted({int(s) for s in r.get("steps", {}).values()}
                   | {int(s) for by in r.get("steps_by_method", {}).values() for s in by.values()})
    if not steps:
        return None
    label = verdicts.budget_label(steps[-1], BATCH_SIZE, PAPER_BUDGET["steps"], PAPER_BUDGET["batch_size"])
    return label if len(steps) == 1 else f"{label} at most (steps {steps[0]:,}-{steps[-1]:,} over seeds, methods)"


def setting_lines(setting: str, r: dict) -> list[str]:
    """The lines of one setting of n1.json."""
    from probe.analysis.neighbours.stats import interval_text

    lines = [f"{setting}: seeds {r['seeds']}, {r['references']} references in {r['trajectories']} trajectories, "
             f"base rate {r['base_rate']:.3f}"]
    gaps = r.get("gap_fraction", {})
    for method, entry in r["agreement"].items():
        line = f"  {method:20s} agreement {interval_text(entry['pooled'], signed=False)}"
        if f"{method}-random" in r["differences"]:
            line += f"   minus random {interval_text(r['differences'][f'{method}-random']['pooled'])}"
        if f"carl-{method}" in r["differences"]:
            line += f"   carl minus it {interval_text(r['differences'][f'carl-{method}']['pooled'])}"
        if method in gaps:
            g = gaps[method]
            line += f"   gap closed {interval_text(g, signed=False) if 'estimate' in g else g.get('note', '-')}"
        lines.append(line)
    if "verdict" in r:
        lines.append(f"  verdict: {verdicts.with_budget(r['verdict'], budget(r))}")
    return lines


def reading(path: str | Path = N1_JSON) -> list[str]:
    """Every setting's lines (:func:`setting_lines`), or one line saying the study has not run."""
    path = Path(path)
    if not path.exists():
        return [f"N1 ablations and data size: not run yet ({path} is missing)"]
    lines = []
    for setting, r in json.loads(path.read_text()).items():
        if isinstance(r, dict) and "agreement" in r:
            lines += setting_lines(setting, r)
        elif isinstance(r, dict) and "pooled" in r:  # a paired comparison of two settings
            from probe.analysis.neighbours.stats import interval_text

            lines.append(f"{setting}: {interval_text(r['pooled'])} over seeds {r['seeds']}")
    return lines


if __name__ == "__main__":
    print("\n".join(reading(*sys.argv[1:2])))
