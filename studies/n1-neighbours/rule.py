"""N1's pre-registered decision rule (studies/n1-neighbours.md, "Decision rule"): the verdict on
CARL − random from the headline interval of D̄ and the seed-level differences D_s. It belongs
to the study, not to probe: the library computes the metrics and intervals, this file reads
them.
"""

from __future__ import annotations

EFFECT_OF_INTEREST = 0.10  # δ of the pre-registered decision rule (agreement points)


def verdict(low: float | None, high: float | None, per_seed: list[float | None],
            delta: float = EFFECT_OF_INTEREST) -> str:
    """The pre-registered decision (studies/n1-neighbours.md) for an interval [low, high] of
    CARL − random and the seed-level differences."""
    if low is None or high is None:
        return "no interval"
    every_seed = all(d is not None and d > 0 for d in per_seed)
    if high < 0:
        return "contradicted"
    if low > 0:
        if not every_seed:
            return "above random on the seed mean, not on every seed"
        return f"supported (δ = {delta} or more)" if low >= delta else \
            "CARL above random, smaller or unsure size"
    return "uninformative" if high >= delta else "no meaningful difference"
