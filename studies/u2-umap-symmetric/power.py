"""U2's power at its 3 training seeds, post hoc: for each decision comparison carl − ablation, the SD of its
paired differences and the smallest true difference the paired t test over those seeds detects with 80 % power
at that SD (:func:`probe.stats.power.detectable_effect`). The paper gives no effect size for Q3 (it judges
a UMAP by eye), so this says what U2 could have seen, not its power at the paper's effect. Decides nothing.

    .venv/bin/python studies/u2-umap-symmetric/power.py [METRICS.json]   (default: the committed one)
"""

from __future__ import annotations

import json
import runpy
import sys
from pathlib import Path

from probe.stats.intervals import t_interval
from probe.stats.power import detectable_effect

HERE = Path(__file__).resolve().parent


def rows(metrics: dict) -> list[str]:
    """One line per decision comparison: n, mean, SD of the paired differences, the 80 % detectable effect,
    and the mean in units of that effect."""
    rule = runpy.run_path(str(HERE / "rule.py"))
    paired = metrics.get("paired", {}).get(rule["PROBE"], {})
    lines = [f"U2 power, post hoc (paired t, two-sided 0.05, 80 %), {rule['PROBE']} probe"]
    for question, spaces in rule["QUESTIONS"].items():
        for space, key in spaces.items():
            for meth in rule["ABLATIONS"]:
                d = (paired.get(meth) or {}).get(key)
                if not d or not d.get("diffs"):
                    lines.append(f"{question:8s} {space:5s} carl - {meth:18s} -")
                    continue
                diffs = list(d["diffs"].values())
                sd, n = t_interval(diffs)["sd"], len(diffs)
                mde = detectable_effect(sd, n) if sd is not None else None
                ratio = "" if not mde else f"; mean / detectable {d['mean'] / mde:+.2f}"
                lines.append(f"{question:8s} {space:5s} carl - {meth:18s} n {n}, mean {d['mean']:+.3f}, "
                             f"SD {sd if sd is None else round(sd, 3)}, detectable at 80 %: "
                             f"{'-' if mde is None else f'{mde:.3f}'}{ratio}")
    return lines


def main(argv: list[str]) -> int:
    """Print the power lines of ``argv[0]`` (default: the committed metrics.json)."""
    metrics = json.loads(Path(argv[0] if argv else HERE / "metrics.json").read_text())
    print("\n".join(rows(metrics)))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
