"""The verdict vocabulary: how an interval of a difference A − B reads against 0 and the paper's effect.

- :func:`sign`: +1 when the interval excludes 0 from above, −1 from below, 0 when it covers 0,
  None without an interval;
- :func:`covers`: whether it covers a value (the paper's effect);
- :func:`read`: the sentence ``probe report`` writes and the S studies' rules decide by:
  ``A better/worse than B (interval excludes 0)``; ``uninformative`` when it covers both 0 and the
  paper's effect; ``no effect of the paper's size`` when it covers 0 and excludes it; ``degenerate``
  for a zero-width interval; ``no interval`` under two paired seeds;
- :func:`reference_reading`: the per-pair words of ``probe umap`` (reference − method);
- :func:`budget_label`: the budget a verdict was reached at against the paper's, which every study verdict
  carries (a 5,000-step difference is not read as a statement about a 1M-step one).
"""

from __future__ import annotations

NO_INTERVAL = "no interval (fewer than 2 paired seeds)"
DEGENERATE = "degenerate (every paired seed gives the same difference: a zero-width interval supports no inference)"
UNINFORMATIVE = "uninformative (interval covers both 0 and the paper's effect)"
NOT_THE_PAPERS_SIZE = "no effect of the paper's size (interval covers 0 and excludes the paper's effect)"
NO_PAPER_EFFECT = "no difference resolved (interval covers 0; no paper effect given)"
REFERENCE_READINGS = {None: "too few seeds", 1: "reference better", -1: "other better", 0: "not shown"}


def _bounds(ci) -> tuple[float, float] | None:
    if ci is None or ci[0] is None or ci[1] is None:
        return None
    return ci[0], ci[1]


def sign(ci) -> int | None:
    """+1 when ``ci``'s lower bound is above 0, −1 when its upper bound is below 0, 0 otherwise;
    None when there is no interval (None, or None bounds)."""
    bounds = _bounds(ci)
    if bounds is None:
        return None
    lo, hi = bounds
    return 1 if lo > 0 else (-1 if hi < 0 else 0)


def covers(ci, value: float) -> bool:
    """Whether ``value`` lies in the closed interval ``ci`` (False without an interval)."""
    bounds = _bounds(ci)
    return bounds is not None and bounds[0] <= value <= bounds[1]


def _percent(ratio: float) -> str:
    """A ratio as a percentage with two significant digits (0.005 -> '0.5', 0.0017 -> '0.17', 0.5 -> '50')."""
    text = f"{100 * ratio:.2g}"
    return f"{float(text):,.0f}" if "e" in text else text


def budget_label(steps: int, batch_size: int, paper_steps: int, paper_batch_size: int) -> str:
    """Where a verdict stands against the paper's budget: ``"at 0.5 % of the paper's steps (5,000 x 256
    against 1,000,000 x 1,024; 0.12 % of its samples)"``."""
    steps_ratio = steps / paper_steps
    samples_ratio = steps * batch_size / (paper_steps * paper_batch_size)
    return (f"at {_percent(steps_ratio)} % of the paper's steps ({steps:,} x {batch_size:,} against "
            f"{paper_steps:,} x {paper_batch_size:,}; {_percent(samples_ratio)} % of its samples)")


def with_budget(label: str, budget: str | None) -> str:
    """``label`` followed by the budget it was reached at (unchanged when ``budget`` is None)."""
    return label if budget is None else f"{label}, {budget}"


def read(ci, paper_effect: float | None, a: str, b: str, budget: str | None = None) -> str:
    """The reading of the interval ``ci`` of A − B against 0 and ``paper_effect`` (module docstring),
    followed by ``budget`` (:func:`budget_label`) when given."""
    return with_budget(_read(ci, paper_effect, a, b), budget)


def _read(ci, paper_effect: float | None, a: str, b: str) -> str:
    bounds = _bounds(ci)
    if bounds is None:
        return NO_INTERVAL
    if bounds[0] == bounds[1]:
        return DEGENERATE
    direction = sign(bounds)
    if direction == 1:
        return f"{a} better than {b} (interval excludes 0)"
    if direction == -1:
        return f"{a} worse than {b} (interval excludes 0)"
    if paper_effect is None:
        return NO_PAPER_EFFECT
    return UNINFORMATIVE if covers(bounds, paper_effect) else NOT_THE_PAPERS_SIZE


def reference_reading(ci) -> str:
    """``probe umap``'s word for a reference − method interval: 'reference better' (lower bound > 0),
    'other better' (upper bound < 0), 'not shown' (covers 0) or 'too few seeds' (no interval)."""
    return REFERENCE_READINGS[sign(ci)]
