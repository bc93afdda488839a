"""The rows ``probe umap`` prints: the drawn cell per method and probe, and the mean ± sd over seeds with the
paired difference to the reference."""

from __future__ import annotations

from probe.analysis.umap import metrics as probe_metrics
from probe.analysis.umap import seeds as umap_seeds


def table_rows(models: dict[str, tuple], result: dict) -> list[dict]:
    """One row per method and probe: method, probe, step and every metric of the drawn cell."""
    probes_done = list(result["probes"])
    keys = probe_metrics.METRICS + probe_metrics.SEPARATION_METRICS
    return [{"method": method, "probe": name, "step": cfg.get("step"),
             **{key: result["panels"][(name, method)]["metrics"].get(key) for key in keys}}
            for method, (_model, cfg) in models.items() for name in probes_done]


def summary_rows(summary: dict, paired: dict, reference: str | None) -> list[dict]:
    """One row per method and probe: seeds, every metric as mean ± sd, and the study's primary
    metric's paired difference to the reference with its 95 % t interval."""
    keys = probe_metrics.METRICS + probe_metrics.SEPARATION_METRICS
    primary = umap_seeds.STUDY_PRIMARY
    rows = []
    for probe, per_method in summary.items():
        for method, entry in per_method.items():
            diff = paired.get(probe, {}).get(method, {}).get(primary)
            rows.append({"method": method, "probe": probe, "seeds": entry[primary]["n_seeds"],
                         **{key: _mean_sd(key, entry[key]) for key in keys},
                         f"{reference}-minus ({primary})": umap_seeds.diff_text(diff) if diff else "-"})
    return rows


def _mean_sd(key: str, entry: dict) -> str:
    """A summary cell: counts (HDBSCAN's clusters) with one decimal, a whole count alone as an integer."""
    if key != "hdbscan_clusters":
        return umap_seeds.mean_sd_text(entry)
    if entry.get("sd") is None and entry.get("mean") is not None and float(entry["mean"]).is_integer():
        return str(int(entry["mean"]))
    return umap_seeds.mean_sd_text(entry, digits=1)


def best_by(rows: list[dict], metric: str = probe_metrics.PRIMARY_METRIC) -> dict[str, dict]:
    """Per probe, the row with the highest ``metric``."""
    probes_done = dict.fromkeys(r["probe"] for r in rows)
    return {p: max((r for r in rows if r["probe"] == p), key=lambda r: r[metric]) for p in probes_done}
