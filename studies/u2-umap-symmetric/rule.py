"""U2's pre-registered decision rule (``preregistration.md`` beside this file), on ``probe umap``'s metrics.

The paper's Q3 claim ("CARL's clusters are tight and disjoint, the ablations overlap") as two questions,
each asked in φ and in the UMAP plane (:data:`QUESTIONS`). A comparison is the paired t 95 % interval of
carl − ablation in metrics.json's ``paired`` block (reference − method per training seed, plane metrics
averaged over the UMAP seeds first), read as **above** (lower bound > 0), **below** (upper bound < 0) or
**covers 0** (a zero-width interval too: degenerate). Both decision metrics are higher-is-better (the
silhouette; minus the held-out log loss), so "above" always reads for CARL. Per question, over its 6
comparisons (2 spaces × 3 ablations): supported (all above), contradicted (all below), leans supported
(≥ 1 above, none below), leans contradicted (≥ 1 below, none above), mixed (both), unresolved (all cover 0).
The claim: SUPPORTED when both questions are supported, CONTRADICTED when both are contradicted, otherwise
the two verdicts side by side. Fewer than 2 paired seeds in any comparison: no verdict. carl − random is
read the same way and decides nothing.
"""

from __future__ import annotations

from models.objectives import TRAINED_METHODS

PROBE = "dataset"  # U2 decides on the dataset probe
REFERENCE = "carl"
ABLATIONS = tuple(m for m in TRAINED_METHODS if m != REFERENCE)  # CARL's three ablations, in the paper's order
QUESTIONS = {  # question -> space -> the metrics.json key (fixed in the pre-registration; higher is better)
    "tight": {"φ": "silhouette_embedding", "plane": "silhouette_umap"},
    "disjoint": {"φ": "disjoint_neg_logloss_embedding", "plane": "disjoint_neg_logloss_umap"},
}
ABOVE, BELOW, COVERS = "above", "below", "covers 0"
MIN_SEEDS = 2
MIRROR = {"supported": "contradicted", "leans supported": "leans contradicted", "mixed": "mixed",
          "unresolved": "unresolved", "SUPPORTED": "CONTRADICTED"}
MIRROR.update({v: k for k, v in MIRROR.items()})  # the rule is symmetric: each word has its mirror image


def interval_reading(diff: dict | None) -> str | None:
    """'above', 'below' or 'covers 0' for one paired entry (``{"ci95", "n", ...}`` of metrics.json's
    ``paired``); None when it is missing or has fewer than :data:`MIN_SEEDS` paired seeds."""
    if not diff or (diff.get("n") or 0) < MIN_SEEDS or diff.get("ci95") is None or None in diff["ci95"]:
        return None
    lo, hi = diff["ci95"]
    if lo == hi:
        return COVERS  # every seed gave the same difference: a zero-width interval supports no inference
    return ABOVE if lo > 0 else (BELOW if hi < 0 else COVERS)


def question_verdict(readings: list[str]) -> str:
    """One question's verdict over its comparisons' readings (module docstring)."""
    above, below = readings.count(ABOVE), readings.count(BELOW)
    if above == len(readings):
        return "supported"
    if below == len(readings):
        return "contradicted"
    if above and below:
        return "mixed"
    if above:
        return "leans supported"
    if below:
        return "leans contradicted"
    return "unresolved"


def claim_verdict(tight: str, disjoint: str) -> str:
    """SUPPORTED, CONTRADICTED, or the two questions' verdicts side by side ('tight: …; disjoint: …')."""
    if tight == disjoint == "supported":
        return "SUPPORTED"
    if tight == disjoint == "contradicted":
        return "CONTRADICTED"
    return f"tight: {tight}; disjoint: {disjoint}"


def readings_of(paired: dict, question: str, methods: tuple[str, ...] = ABLATIONS) -> dict[str, dict[str, str | None]]:
    """``{space: {method: reading}}`` of carl − method on ``question``'s metric in each space."""
    return {space: {m: interval_reading(paired.get(m, {}).get(key)) for m in methods}
            for space, key in QUESTIONS[question].items()}


def study_verdict(paired: dict) -> dict | None:
    """U2's verdict from one probe's ``paired`` block (carl − method, as metrics.json holds it):
    ``{"claim", "questions": {q: {"verdict", "readings"}}, "random": {q: readings} or None}``; None when
    an ablation or a decision metric is missing or a comparison has fewer than 2 paired seeds."""
    questions = {}
    for question in QUESTIONS:
        readings = readings_of(paired, question)
        flat = [r for by_method in readings.values() for r in by_method.values()]
        if None in flat:
            return None
        questions[question] = {"verdict": question_verdict(flat), "readings": readings}
    random = ({q: readings_of(paired, q, ("random",)) for q in QUESTIONS} if "random" in paired else None)
    return {"claim": claim_verdict(questions["tight"]["verdict"], questions["disjoint"]["verdict"]),
            "questions": questions, "random": random}


def verdict_of(metrics: dict) -> dict | None:
    """:func:`study_verdict` on :data:`PROBE` of a metrics.json record (None without that probe's pairs, or
    when its pairs start from another reference than carl)."""
    paired = metrics.get("paired", {}).get(PROBE)
    if paired is None or metrics.get("seeds", {}).get("reference", REFERENCE) != REFERENCE:
        return None
    return study_verdict(paired)
