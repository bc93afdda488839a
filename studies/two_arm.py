"""The decision rule and reader of the two-arm sweep studies (s1-hgcbc-carl, s2-hiql100-carl, s3-imbalance75),
which pre-registered the same rule (each ``spec.toml``'s ``decision_rule``): the paired t 95 % interval of A − B at
the budget (``compare`` in the spec), read against 0 and the paper's effect (the spec's ``[paper]`` A − B) in
:mod:`probe.stats.verdicts`' words: 'A better / worse than B (interval excludes 0)', 'uninformative' (covers
both), 'no effect of the paper's size' (covers 0, excludes the paper's effect), 'degenerate', 'no interval'.

    .venv/bin/python studies/two_arm.py studies/<id> [report.json]      (default: the study's committed one)
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from probe.stats import verdicts
from probe.stats.power import power_sentence


def paper_effect(paper: dict, a: str, b: str) -> float | None:
    """The paper's A − B in points, from the spec's ``[paper]`` means (None when either arm is missing)."""
    return paper[a][0] - paper[b][0] if a in paper and b in paper else None


def verdict(t_ci, effect: float | None, a: str, b: str, budget: str | None = None) -> str:
    """The reading of the paired t interval ``t_ci`` of A − B against 0 and ``effect``, at ``budget``
    (:func:`probe.stats.verdicts.budget_label`'s words, from the report)."""
    return verdicts.read(t_ci, effect, a, b, budget)


def _ci(c) -> str:
    return "-" if c[0] is None else f"[{c[0]:+.1f}, {c[1]:+.1f}]"


def _power_line(p: dict | None) -> list[str]:
    sentence = power_sentence(p)
    return [] if sentence is None else [sentence]


def reading(report: dict, name: str) -> str:
    """Study ``name``'s reading of its report: the paired difference at the budget, its intervals, the paper's
    effect and the rule's verdict."""
    d = report["difference"]
    paper = {k: tuple(v) for k, v in report["paper"].items()}
    effect = paper_effect(paper, d["a"], d["b"])
    b = report.get("budget") or {}
    lines = [f"{name}: {d['a']} - {d['b']} at step {d['step']}, {d['n']} paired seeds",
             f"per seed {', '.join(f'{x:+.1f}' for x in d['differences'])}; mean {d['mean']:+.1f} points",
             f"paired t 95 % CI {_ci(d['t_ci'])} (decides); seed-level BCa bootstrap 95 % CI {_ci(d['bootstrap_ci'])}",
             "the paper's effect: " + ("not given" if effect is None else f"{effect:+.1f} points"),
             *([f"budget per trial: {b['steps']:,} steps x {b['batch_size']:,} here, {b['paper_steps']:,} x "
                f"{b['paper_batch_size']:,} in the paper"] if b.get("batch_size") else []),
             *_power_line(d.get("power")),
             f"verdict: {verdict(d['t_ci'], effect, d['a'], d['b'], (report.get('budget') or {}).get('label'))}"]
    if d["verdict"].startswith("interim"):
        lines.append(f"not final: {d['verdict']}")
    return "\n".join(lines) + "\n"


def main(argv: list[str]) -> int:
    """Print the reading of study folder ``argv[0]``'s report (``argv[1]``, default its committed report.json),
    or say the study has not run."""
    if not argv:
        print("usage: two_arm.py studies/<id> [report.json]", file=sys.stderr)
        return 2
    folder = Path(argv[0])
    path = Path(argv[1]) if len(argv) > 1 else folder / "report.json"
    if not path.exists():
        print(f"{folder.name}: not run yet (no {path.name})")
        return 0
    sys.stdout.write(reading(json.loads(path.read_text()), folder.name))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
