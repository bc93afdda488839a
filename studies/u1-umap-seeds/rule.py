"""U1's pre-registered decision rule (``preregistration.md`` beside this file), on ``probe umap``'s metrics.

The claim: "CARL's clusters are tight and disjoint, the ablations overlap". :func:`study_verdict`
reads one probe's ``summary`` and ``paired`` (reference − method, as metrics.json holds them) on
:data:`PRIMARY`: per ablation the interval's reading (:func:`probe.stats.verdicts.reference_reading`);
then **supported** (better than all three and than random, with the reference's mean HDBSCAN ARI
above every ablation's), **contradicted** (some ablation better), **partly supported** (better than
one or more, not supported in full) or **not supported**. The secondary arms apply the same rule
with another reference (``hiql+carl``, ``carl-b1024``).
"""

from __future__ import annotations

from models.objectives import TRAINED_METHODS
from probe.stats.verdicts import reference_reading

PRIMARY = "kmeans_ari"  # U1's primary metric, fixed in the pre-registration
PROBE = "dataset"  # U1 decides on the dataset probe
ABLATIONS = tuple(m for m in TRAINED_METHODS if m != "carl")  # CARL's three ablations, in the paper's order


def ablations_of(reference: str) -> list[str]:
    """The three ablations U1 compares ``reference`` with: :data:`ABLATIONS`, ``hiql+``-prefixed for
    ``hiql+carl`` (a reference not ending in ``carl``, such as ``carl-b1024``, gets the plain ones)."""
    prefix = reference[: -len("carl")] if reference.endswith("carl") else ""
    return [prefix + a for a in ABLATIONS]


def _hdbscan_above(summary: dict, reference: str, ablations: list[str]) -> bool:
    hdbscan = summary[reference].get("hdbscan_ari", {}).get("mean")
    return hdbscan is not None and all(
        (summary[a].get("hdbscan_ari", {}).get("mean") is not None and hdbscan > summary[a]["hdbscan_ari"]["mean"])
        for a in ablations)


def study_verdict(summary: dict, paired: dict, reference: str = "carl") -> dict | None:
    """U1's verdict from one probe's ``summary`` and ``paired`` (module docstring): ``{"verdict",
    "reference", "metric", "per_method", "reference_better_than", "better_than_reference",
    "hdbscan_ari_above_every_ablation"}``; None when the reference or an ablation is missing, or a
    pair has no interval."""
    ablations = ablations_of(reference)
    if reference not in summary or any(a not in paired for a in ablations):
        return None
    verdicts = {a: reference_reading(paired[a][PRIMARY].get("ci95")) for a in ablations}
    if "random" in paired:
        verdicts["random"] = reference_reading(paired["random"][PRIMARY].get("ci95"))
    if "too few seeds" in verdicts.values():
        return None
    beats = [a for a in ablations if verdicts[a] == "reference better"]
    worse = [a for a in ablations if verdicts[a] == "other better"]
    hdbscan_above = _hdbscan_above(summary, reference, ablations)
    if worse:
        text = "contradicted"
    elif len(beats) == len(ablations) and verdicts.get("random") == "reference better" and hdbscan_above:
        text = "supported"
    elif beats:
        text = "partly supported"
    else:
        text = "not supported"
    return {"verdict": text, "reference": reference, "metric": PRIMARY, "per_method": verdicts,
            "reference_better_than": beats, "better_than_reference": worse,
            "hdbscan_ari_above_every_ablation": hdbscan_above}


def verdict_of(metrics: dict, reference: str = "carl") -> dict | None:
    """:func:`study_verdict` on :data:`PROBE` of a metrics.json record (None without that probe)."""
    if PROBE not in metrics.get("summary", {}) or PROBE not in metrics.get("paired", {}):
        return None
    return study_verdict(metrics["summary"][PROBE], metrics["paired"][PROBE], reference)
