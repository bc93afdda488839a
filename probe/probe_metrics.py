"""Cluster metrics of `probe umap`: how well embeddings of the probe sets separate by direction.

Every rule below was fixed before any method was compared with it (issue 3); they are
written into ``metrics.json`` through :func:`rules`. Labels are direction ids 0..3
(:data:`probe.probe_sets.DIRECTIONS`), so chance is 0.25 for the votes.
"""

from __future__ import annotations

import numpy as np

# --- metric rules (fixed before looking at any method) -------------------------------
KNN_K = 10  # neighbours for kNN accuracy and far-neighbour agreement
FAR_MIN_CELLS = 1.0  # far neighbours start at least this many maze cells (euclidean, start xy) away
UMAP_PARAMS = dict(n_components=2, n_neighbors=15, min_dist=0.1, metric="cosine", compatibility_layout=True)
# The ordering of the methods is read off the cosine silhouette in embedding space
# (the primary metric); the UMAP-plane silhouette and far-neighbour agreement are
# secondary; kNN accuracy is reported but is known to be saturated by locality.
PRIMARY_METRIC = "silhouette_embedding"
METRICS = ("knn_accuracy", "far_agreement", "silhouette_embedding", "silhouette_umap")


def rules() -> dict:
    """The metric and UMAP rules, as written into ``metrics.json`` (after the probe rules)."""
    return {
        "metrics": {
            "knn_accuracy": f"leave-one-out majority vote of the {KNN_K} nearest by cosine in embedding space; "
                            "ties go to the tied class with the nearest neighbour",
            "far_agreement": f"the same vote, neighbours restricted to pairs whose start is at least "
                             f"{FAR_MIN_CELLS} maze cell away from the query's start",
            "silhouette_embedding": "sklearn silhouette_score by direction, metric cosine, embedding space",
            "silhouette_umap": "sklearn silhouette_score by direction, euclidean, in the 2-D UMAP plane",
            "knn_k": KNN_K,
            "far_min_cells": FAR_MIN_CELLS,
            "chance": {"knn_accuracy": 0.25, "far_agreement": 0.25, "silhouette": 0.0},
            "primary": PRIMARY_METRIC,
        },
        "umap": dict(UMAP_PARAMS, random_state="--seed"),
    }


def _unit_rows(x: np.ndarray) -> np.ndarray:
    x = np.asarray(x, dtype=np.float64)
    return x / np.maximum(np.linalg.norm(x, axis=1, keepdims=True), 1e-12)


def knn_vote_accuracy(emb: np.ndarray, labels: np.ndarray, k: int = KNN_K, allowed: np.ndarray | None = None) -> float:
    """Leave-one-out kNN accuracy by cosine similarity, majority vote.

    ``allowed`` (n, n) bool restricts which pairs may be neighbours (the diagonal is
    always excluded). Ties go to the tied class holding the nearest neighbour. Queries
    with no allowed neighbour are skipped.
    """
    labels = np.asarray(labels)
    z = _unit_rows(emb)
    n = len(z)
    n_classes = int(labels.max()) + 1
    correct = total = 0
    for lo in range(0, n, 1024):
        sim = z[lo:lo + 1024] @ z.T
        rows = np.arange(lo, min(lo + 1024, n))
        mask = np.ones_like(sim, dtype=bool) if allowed is None else np.asarray(allowed[lo:lo + 1024], dtype=bool).copy()
        mask[np.arange(len(rows)), rows] = False
        sim = np.where(mask, sim, -np.inf)
        kk = min(k, n - 1)
        nn = np.argpartition(-sim, kk - 1, axis=1)[:, :kk]
        nn_sim = np.take_along_axis(sim, nn, axis=1)
        order = np.argsort(-nn_sim, axis=1, kind="stable")
        nn, nn_sim = np.take_along_axis(nn, order, axis=1), np.take_along_axis(nn_sim, order, axis=1)
        valid = np.isfinite(nn_sim)
        nn_lab = labels[nn]
        votes = np.zeros((len(rows), n_classes))
        for c in range(n_classes):
            votes[:, c] = ((nn_lab == c) & valid).sum(axis=1)
        # tie-break: among the classes with the most votes, the one whose first neighbour comes first
        first_pos = np.full((len(rows), n_classes), np.inf)
        for c in range(n_classes):
            hit = (nn_lab == c) & valid
            first_pos[:, c] = np.where(hit.any(axis=1), hit.argmax(axis=1), np.inf)
        top = votes == votes.max(axis=1, keepdims=True)
        pred = np.where(top, first_pos, np.inf).argmin(axis=1)
        has = valid.any(axis=1)
        correct += int((pred[has] == labels[rows][has]).sum())
        total += int(has.sum())
    return correct / total if total else float("nan")


def far_mask(start_xy: np.ndarray, min_distance: float) -> np.ndarray:
    """(n, n) True where two pairs start at least ``min_distance`` apart (euclidean)."""
    xy = np.asarray(start_xy, dtype=np.float64)
    d2 = ((xy[:, None, :] - xy[None, :, :]) ** 2).sum(-1)
    return d2 >= min_distance ** 2


def silhouette(x: np.ndarray, labels: np.ndarray, metric: str) -> float:
    """sklearn's mean silhouette by label (``metric`` cosine or euclidean)."""
    from sklearn.metrics import silhouette_score

    labels = np.asarray(labels)
    if len(np.unique(labels)) < 2:
        return float("nan")
    return float(silhouette_score(np.asarray(x, dtype=np.float64), labels, metric=metric))


def cluster_metrics(emb: np.ndarray, labels: np.ndarray, start_xy: np.ndarray, maze_unit: float,
                    umap_xy: np.ndarray | None = None) -> dict:
    """kNN accuracy, far-neighbour agreement, cosine silhouette and (given ``umap_xy``) the UMAP silhouette."""
    out = {
        "knn_accuracy": knn_vote_accuracy(emb, labels, KNN_K),
        "far_agreement": knn_vote_accuracy(emb, labels, KNN_K, far_mask(start_xy, FAR_MIN_CELLS * maze_unit)),
        "silhouette_embedding": silhouette(emb, labels, "cosine"),
    }
    out["silhouette_umap"] = silhouette(umap_xy, labels, "euclidean") if umap_xy is not None else None
    return out


def fit_umap(emb: np.ndarray, seed: int) -> np.ndarray:
    """2-D UMAP of embeddings with :data:`UMAP_PARAMS` and ``random_state=seed`` (single-threaded, exact)."""
    import warnings

    import umap

    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=".*n_jobs.*")
        reducer = umap.UMAP(random_state=seed, **UMAP_PARAMS)
        return reducer.fit_transform(np.asarray(emb, dtype=np.float32)).astype(np.float32)
