"""The prose of ``probe umap``'s figure, recording and table: what each metric measures, how many seeds the
numbers stand for, and the figure's title."""

from __future__ import annotations

from probe.analysis.umap import metrics as probe_metrics
from probe.data import datasets

SATURATED = 0.99  # a metric at or above this leaves no room to separate methods


ABBREVIATIONS = ("ARI: k-means (4 clusters) on φ/‖φ‖ scored against the direction by adjusted Rand index, "
                 "study U1's primary metric (*); HDB ARI: HDBSCAN clusters in the UMAP plane, the same score; "
                 "sil emb: silhouette of the directions in embedding space (cosine); "
                 "umap: silhouette in the 2-D UMAP plane; chance: ARI and silhouette 0. "
                 "Not drawn, in metrics.json: kNN (leave-one-out 10-NN direction vote) and far (the same vote among "
                 f"starts at least one maze cell away), which saturate; (sat) >= {SATURATED}, at ceiling")


# what the printed numbers measure, so that a reader does not take the picture for the metric
READING = ("What the numbers measure: ARI (kmeans_ari) and sil emb (silhouette_embedding) score φ itself, before any "
           "UMAP; the picture is one 2-D UMAP projection of φ (scored by umap, silhouette_umap): a tidy picture need "
           "not mean a high ARI")


COLUMNS_LEGEND = ("knn_accuracy: leave-one-out 10-NN direction vote in φ (cosine); far_agreement: the same vote "
                  "among starts at least one maze cell away; silhouette_embedding / silhouette_umap: silhouette "
                  "of the directions in φ (cosine) / in the UMAP plane; kmeans_ari, kmeans_nmi: k-means (4 "
                  "clusters) on φ/‖φ‖ against the direction (ARI: study U1's primary); hdbscan_clusters, "
                  "hdbscan_ari: HDBSCAN's clusters in the plane (noise excluded) and their ARI; knn_purity_umap: "
                  "share of the 15 nearest in the plane with the same direction; trustworthiness: of the plane "
                  "against φ; far_map: mean average precision of the same direction among far starts; "
                  "position_r2: ridge R² of the start (x, y) from φ on held-out cells (high: φ encodes position); "
                  "chance: 0.25 for the votes, 0 for ARI and silhouette; " + probe_metrics.SYMMETRIC_LEGEND
                  + "; the rules in metrics.json. " + READING)


def seeds_note(run_seeds: int, umap_seeds: int) -> str:
    """How many seeds the printed numbers stand for: ``1 training seed, 1 UMAP seed: no spread`` for one of each,
    else ``mean ± sd over N training seed(s) x M UMAP seed(s)``."""
    if run_seeds == 1 and umap_seeds == 1:
        return "1 training seed, 1 UMAP seed: no spread"
    runs, umaps = (f"{n} {what} seed{'s' if n != 1 else ''}" for n, what in ((run_seeds, "training"),
                                                                              (umap_seeds, "UMAP")))
    return f"mean ± sd over {runs} x {umaps}"


def seed_span(first: int, count: int) -> str:
    """``seed 0`` for one seed, ``seeds 0-4`` for several: the header's words for a run of seeds."""
    return f"seed {first}" if count == 1 else f"seeds {first}-{first + count - 1}"


def figure_title(ref: datasets.DatasetRef, models: dict[str, tuple], k: int, steps_in_data: int) -> str:
    """The PNG's title: dataset (source, size), k, and each trained method's batch size and steps."""
    trained = {m: cfg for m, (enc, cfg) in models.items() if m != "random" and not enc.external}
    batches = sorted({cfg.get("batch_size") for cfg in trained.values()} - {None})
    per = ", ".join(f"{m} {cfg.get('step')}" for m, cfg in trained.items())
    external = [f"{m} ({enc.provenance['kind']})" for m, (enc, _c) in models.items() if enc.external]
    per += f" · encoders: {', '.join(external)}" if external else ""
    return (f"{ref.name} ({ref.source}, {steps_in_data:,} steps) · k={k} · batch "
            f"{'/'.join(str(b) for b in batches) or '-'} · training steps: {per}")
