"""This study's pre-registered decision rule (its ``spec.toml``'s ``decision_rule``): the paired t 95 % interval
of A − B at the budget (``compare`` in the spec), read against 0 and the paper's effect (the spec's ``[paper]``
A − B) in :mod:`probe.stats.verdicts`' words: 'A better / worse than B (interval excludes 0)', 'uninformative'
(covers both), 'no effect of the paper's size' (covers 0, excludes the paper's effect), 'degenerate', 'no interval'.
"""

from __future__ import annotations

from probe.stats import verdicts


def paper_effect(paper: dict, a: str, b: str) -> float | None:
    """The paper's A − B in points, from the spec's ``[paper]`` means (None when either arm is missing)."""
    return paper[a][0] - paper[b][0] if a in paper and b in paper else None


def verdict(t_ci, effect: float | None, a: str, b: str) -> str:
    """The reading of the paired t interval ``t_ci`` of A − B against 0 and ``effect``."""
    return verdicts.read(t_ci, effect, a, b)
