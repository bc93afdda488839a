"""Cluster metrics of `probe umap`: how well embeddings of the probe sets separate by direction.

Every rule below was fixed before any method was compared with it; they are
written into ``metrics.json`` through :func:`rules`. Labels are direction ids 0..3
(:data:`probe.analysis.umap.probe_sets.DIRECTIONS`), so chance is 0.25 for the votes.
"""

from __future__ import annotations

import warnings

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
# Metrics that do not saturate, fixed 2026-12-16 before any method was scored with them.
KMEANS_CLUSTERS = 4  # one per cardinal direction
KMEANS_N_INIT = 10
HDBSCAN_MIN_CLUSTER_SIZE = 25  # sklearn's HDBSCAN in the UMAP plane, other parameters at sklearn's defaults
PLANE_K = 15  # neighbours for kNN purity in the plane and for trustworthiness
RIDGE_ALPHA = 1.0  # position-leakage ridge probe
LEAKAGE_FOLDS = 5  # GroupKFold over maze cells: the probe is scored on cells it never saw
# Study U2's metrics (studies/u2-umap-symmetric/preregistration.md), fixed 2026-12-18 before any trained encoder was
# scored with them. "disjoint": a linear direction probe scored on held-out maze cells (the position-leakage probe's
# folds), as minus its log loss so that higher is more disjoint in every space; spectral clustering is reported only.
DISJOINT_C = 1.0  # multinomial LogisticRegression on StandardScaler features, both fitted on the training folds only
DISJOINT_MAX_ITER = 5000
DIRECTION_LABELS = (0, 1, 2, 3)  # log_loss's labels: a fold missing a direction still scores all four
SPECTRAL_NEIGHBOURS = 15  # SpectralClustering(KMEANS_CLUSTERS, affinity nearest_neighbors, assign_labels cluster_qr)
SYMMETRIC_METRICS = ("disjoint_neg_logloss_embedding", "disjoint_bacc_embedding", "disjoint_neg_logloss_umap",
                     "disjoint_bacc_umap", "spectral_ari_embedding", "spectral_ari_umap")
SEPARATION_METRICS = ("kmeans_ari", "kmeans_nmi", "hdbscan_clusters", "hdbscan_ari", "knn_purity_umap",
                      "trustworthiness", "far_map", "position_r2") + SYMMETRIC_METRICS
SYMMETRIC_LEGEND = ("disjoint_neg_logloss_embedding / _umap: minus the pooled held-out log loss of a linear direction "
                    "probe from φ / the plane on held-out maze cells (higher: more disjoint; chance −ln 4 = −1.386); "
                    "disjoint_bacc_*: its balanced accuracy (chance 0.25); spectral_ari_embedding / _umap: spectral "
                    "clustering (4 clusters, 15-NN graph) of φ/‖φ‖ / the plane against the direction (ARI)")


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
            "kmeans_ari": f"sklearn KMeans({KMEANS_CLUSTERS} clusters, n_init {KMEANS_N_INIT}, random_state --seed) "
                          "on φ/‖φ‖, adjusted Rand index against direction",
            "kmeans_nmi": "the same clustering, normalised mutual information against direction",
            "hdbscan_clusters": f"clusters (noise excluded) of sklearn HDBSCAN(min_cluster_size "
                                f"{HDBSCAN_MIN_CLUSTER_SIZE}) in the UMAP plane",
            "hdbscan_ari": "adjusted Rand index of that clustering (noise as one more label) against direction",
            "knn_purity_umap": f"mean share of each point's {PLANE_K} nearest neighbours in the UMAP plane "
                               "(euclidean, leave-one-out) with its direction",
            "trustworthiness": f"sklearn trustworthiness of the UMAP plane against φ, {PLANE_K} neighbours, cosine",
            "far_map": f"mean average precision of cosine retrieval of the same direction, candidates restricted to "
                       f"pairs starting at least {FAR_MIN_CELLS} maze cell away from the query",
            "position_r2": f"R² of a ridge probe (alpha {RIDGE_ALPHA}) from φ to the start (x, y), "
                           f"{LEAKAGE_FOLDS}-fold GroupKFold over maze cells (held-out cells); high = φ encodes "
                           "global position",
            "disjoint_neg_logloss_embedding": _DISJOINT_RULE.format(space="φ (embedding space)"),
            "disjoint_bacc_embedding": "balanced accuracy of the same probe's pooled held-out predictions (argmax), "
                                       "φ; reported, not deciding",
            "disjoint_neg_logloss_umap": _DISJOINT_RULE.format(space="the 2-D UMAP plane's coordinates (per UMAP "
                                                                     "seed)"),
            "disjoint_bacc_umap": "the same balanced accuracy, UMAP plane; reported, not deciding",
            "spectral_ari_embedding": _SPECTRAL_RULE.format(space="φ/‖φ‖"),
            "spectral_ari_umap": _SPECTRAL_RULE.format(space="the UMAP plane's coordinates"),
            "higher_is_better": "disjoint_neg_logloss_* (minus a loss, so that it reads as the silhouettes, ARIs, "
                                "votes and purity do); not position_r2 (high: φ encodes position) nor "
                                "hdbscan_clusters (a count)",
            "chance": {"knn_accuracy": 0.25, "far_agreement": 0.25, "silhouette": 0.0, "kmeans_ari": 0.0,
                       "hdbscan_ari": 0.0, "far_map": "the share of the query's direction among far candidates",
                       "disjoint_neg_logloss": round(-float(np.log(len(DIRECTION_LABELS))), 4),
                       "disjoint_bacc": 0.25, "spectral_ari": 0.0},
            "primary": PRIMARY_METRIC,
        },
        "umap": dict(UMAP_PARAMS, random_state="--seed"),
    }


_DISJOINT_RULE = (f"minus the log loss (sklearn log_loss, labels {list(DIRECTION_LABELS)}) of a linear direction "
                  f"probe from {{space}}: Pipeline(StandardScaler, LogisticRegression(C={DISJOINT_C}, max_iter="
                  f"{DISJOINT_MAX_ITER}), multinomial, lbfgs) fitted per fold of GroupKFold({LEAKAGE_FOLDS}) over the "
                  "maze cells of position_r2 (no shuffling: sklearn's deterministic size-balanced folds), the held-out "
                  "rows of every fold pooled; higher is more disjoint; nan when a training fold holds fewer than 2 "
                  "directions")
_SPECTRAL_RULE = (f"sklearn SpectralClustering(n_clusters={KMEANS_CLUSTERS}, affinity nearest_neighbors, n_neighbors "
                  f"{SPECTRAL_NEIGHBOURS}, assign_labels cluster_qr, random_state <the UMAP seed>) on {{space}}, "
                  "adjusted Rand index against direction (sklearn's warning for a kNN graph in several pieces, "
                  "as well-separated directions give, is silenced); reported, not deciding")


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
        mask = (np.ones_like(sim, dtype=bool) if allowed is None
                else np.asarray(allowed[lo:lo + 1024], dtype=bool).copy())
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
    # scikit-learn (~0.6 s) only in this metric: captions and tables import this module for its names
    from sklearn.metrics import silhouette_score

    labels = np.asarray(labels)
    if len(np.unique(labels)) < 2:
        return float("nan")
    return float(silhouette_score(np.asarray(x, dtype=np.float64), labels, metric=metric))


def kmeans_agreement(emb: np.ndarray, labels: np.ndarray, seed: int = 0) -> tuple[float, float]:
    """(ARI, NMI) of k-means with :data:`KMEANS_CLUSTERS` clusters on φ/‖φ‖ against ``labels``."""
    # scikit-learn (~0.6 s) only in this metric: captions and tables import this module for its names
    from sklearn.cluster import KMeans
    from sklearn.metrics import adjusted_rand_score, normalized_mutual_info_score

    pred = KMeans(KMEANS_CLUSTERS, n_init=KMEANS_N_INIT, random_state=seed).fit_predict(_unit_rows(emb))
    return float(adjusted_rand_score(labels, pred)), float(normalized_mutual_info_score(labels, pred))


def hdbscan_plane(xy: np.ndarray, labels: np.ndarray) -> tuple[int, float]:
    """(cluster count without noise, ARI with noise as one label) of sklearn's HDBSCAN in the plane."""
    # scikit-learn (~0.6 s) only in this metric: captions and tables import this module for its names
    from sklearn.cluster import HDBSCAN
    from sklearn.metrics import adjusted_rand_score

    # copy=False is sklearn 1.9's default, given explicitly: it silences the FutureWarning of the coming change,
    # and the metric stays the one every committed result was computed with
    pred = HDBSCAN(min_cluster_size=HDBSCAN_MIN_CLUSTER_SIZE, copy=False).fit_predict(np.asarray(xy, dtype=np.float64))
    return int(len(set(pred.tolist()) - {-1})), float(adjusted_rand_score(labels, pred))


def knn_purity(xy: np.ndarray, labels: np.ndarray, k: int = PLANE_K) -> float:
    """Mean share of each point's ``k`` nearest neighbours (euclidean, itself excluded) with its label."""
    # scikit-learn (~0.6 s) only in this metric: captions and tables import this module for its names
    from sklearn.neighbors import NearestNeighbors

    labels = np.asarray(labels)
    k = min(k, len(labels) - 1)
    _, idx = NearestNeighbors(n_neighbors=k + 1).fit(xy).kneighbors(xy)
    neighbours = idx[:, 1:]  # the first is the point itself (exact duplicates aside)
    return float((labels[neighbours] == labels[:, None]).mean())


def plane_trustworthiness(emb: np.ndarray, xy: np.ndarray, k: int = PLANE_K) -> float:
    """sklearn's trustworthiness of the 2-D plane against the embedding (cosine), ``k`` neighbours."""
    # scikit-learn (~0.6 s) only in this metric: captions and tables import this module for its names
    from sklearn.manifold import trustworthiness

    return float(trustworthiness(_unit_rows(emb), np.asarray(xy, dtype=np.float64), n_neighbors=k, metric="cosine"))


def far_map(emb: np.ndarray, labels: np.ndarray, allowed: np.ndarray) -> float:
    """Mean average precision of retrieving the query's label by cosine among ``allowed`` candidates.

    ``allowed`` (n, n) bool: which pairs may be retrieved for each query (the diagonal never is).
    Queries without an allowed candidate of their label are skipped.
    """
    # scikit-learn (~0.6 s) only in this metric: captions and tables import this module for its names
    from sklearn.metrics import average_precision_score

    labels = np.asarray(labels)
    z = _unit_rows(emb)
    aps = []
    for q in range(len(z)):
        mask = np.asarray(allowed[q], dtype=bool).copy()
        mask[q] = False
        relevant = labels[mask] == labels[q]
        if not relevant.any():
            continue
        aps.append(average_precision_score(relevant, z[mask] @ z[q]))
    return float(np.mean(aps)) if aps else float("nan")


def held_out_cell_folds(cells: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
    """The (train, test) row indices of ``GroupKFold(min(LEAKAGE_FOLDS, cells))`` over ``cells``: every test row's
    cell is absent from its training rows. sklearn's unshuffled GroupKFold is deterministic (groups by size,
    largest first, each to the lightest fold). Empty under 2 cells."""
    # scikit-learn (~0.6 s) only in this metric: captions and tables import this module for its names
    from sklearn.model_selection import GroupKFold

    cells = np.asarray(cells)
    folds = min(LEAKAGE_FOLDS, len(np.unique(cells)))
    if folds < 2:
        return []
    return list(GroupKFold(folds).split(np.zeros((len(cells), 1)), groups=cells))


def position_leakage(emb: np.ndarray, start_xy: np.ndarray, cells: np.ndarray) -> float:
    """R² of a ridge probe from φ to the start (x, y) on held-out maze cells (:func:`held_out_cell_folds`)."""
    # scikit-learn (~0.6 s) only in this metric: captions and tables import this module for its names
    from sklearn.linear_model import Ridge
    from sklearn.model_selection import cross_val_score

    folds = held_out_cell_folds(cells)
    if not folds:
        return float("nan")
    scores = cross_val_score(Ridge(alpha=RIDGE_ALPHA), np.asarray(emb, dtype=np.float64),
                             np.asarray(start_xy, dtype=np.float64), cv=folds, scoring="r2")
    return float(np.mean(scores))


def disjoint_probe(x: np.ndarray, labels: np.ndarray, cells: np.ndarray) -> tuple[float, float]:
    """(minus the pooled held-out log loss, pooled held-out balanced accuracy) of a linear direction probe from ``x``
    (φ or the plane) on held-out maze cells: per fold of :func:`held_out_cell_folds`, StandardScaler then multinomial
    LogisticRegression fitted on the training rows and applied to the test rows; the test rows of all folds pooled.
    (nan, nan) under 2 cells or when a training fold holds fewer than 2 directions."""
    # scikit-learn (~0.6 s) only in this metric: captions and tables import this module for its names
    from sklearn.linear_model import LogisticRegression
    from sklearn.metrics import balanced_accuracy_score, log_loss
    from sklearn.pipeline import make_pipeline
    from sklearn.preprocessing import StandardScaler

    x, labels = np.asarray(x, dtype=np.float64), np.asarray(labels)
    folds = held_out_cell_folds(cells)
    if not folds or any(len(np.unique(labels[train])) < 2 for train, _test in folds):
        return float("nan"), float("nan")
    proba = np.zeros((len(labels), len(DIRECTION_LABELS)))
    for train, test in folds:
        probe = make_pipeline(StandardScaler(), LogisticRegression(C=DISJOINT_C, max_iter=DISJOINT_MAX_ITER))
        probe.fit(x[train], labels[train])
        # a direction missing from the training rows gets probability 0 (log_loss clips it)
        columns = np.searchsorted(DIRECTION_LABELS, probe.classes_)
        proba[np.ix_(test, columns)] = probe.predict_proba(x[test])
    loss = log_loss(labels, proba, labels=list(DIRECTION_LABELS))
    return -float(loss), float(balanced_accuracy_score(labels, np.asarray(DIRECTION_LABELS)[proba.argmax(axis=1)]))


def spectral_agreement(x: np.ndarray, labels: np.ndarray, seed: int) -> float:
    """ARI against ``labels`` of sklearn's SpectralClustering (:data:`KMEANS_CLUSTERS` clusters, the
    :data:`SPECTRAL_NEIGHBOURS`-nearest-neighbour graph, cluster_qr, ``random_state=seed``) of the rows of ``x``
    (the caller passes φ/‖φ‖ or the plane); nan with too few rows for the graph."""
    # scikit-learn (~0.6 s) only in this metric: captions and tables import this module for its names
    from sklearn.cluster import SpectralClustering
    from sklearn.metrics import adjusted_rand_score

    x = np.asarray(x, dtype=np.float64)
    if len(x) <= SPECTRAL_NEIGHBOURS:
        return float("nan")
    with warnings.catch_warnings():
        # well-separated directions leave the kNN graph in pieces: the expected case here, not a fault (rules())
        warnings.filterwarnings("ignore", message="Graph is not fully connected")
        pred = SpectralClustering(n_clusters=KMEANS_CLUSTERS, affinity="nearest_neighbors",
                                  n_neighbors=SPECTRAL_NEIGHBOURS, assign_labels="cluster_qr",
                                  random_state=seed).fit_predict(x)
    return float(adjusted_rand_score(labels, pred))


def embedding_metrics(emb: np.ndarray, labels: np.ndarray, start_xy: np.ndarray, maze_unit: float,
                      cells: np.ndarray | None = None) -> dict:
    """The metrics of one embedding that no seed changes: kNN accuracy, far-neighbour agreement,
    cosine silhouette, far-pair mAP, position leakage and the held-out-cell direction probe in φ
    (``cells``: the groups of both probes, default a grid of ``maze_unit`` squares)."""
    labels = np.asarray(labels)
    far = far_mask(start_xy, FAR_MIN_CELLS * maze_unit)
    if cells is None:
        cells = np.floor(np.asarray(start_xy) / maze_unit).astype(np.int64) @ np.array([1, 100_003])
    disjoint, bacc = disjoint_probe(emb, labels, cells)
    return {
        "knn_accuracy": knn_vote_accuracy(emb, labels, KNN_K),
        "far_agreement": knn_vote_accuracy(emb, labels, KNN_K, far),
        "silhouette_embedding": silhouette(emb, labels, "cosine"),
        "far_map": far_map(emb, labels, far),
        "position_r2": position_leakage(emb, start_xy, cells),
        "disjoint_neg_logloss_embedding": disjoint,
        "disjoint_bacc_embedding": bacc,
    }


def seeded_metrics(emb: np.ndarray, labels: np.ndarray, umap_xy: np.ndarray | None = None, seed: int = 0,
                   cells: np.ndarray | None = None) -> dict:
    """The metrics that depend on a seed: k-means ARI/NMI and spectral ARI on φ/‖φ‖ (``random_state=seed``)
    and, given the UMAP plane fitted with that seed, its silhouette, HDBSCAN, kNN purity, trustworthiness,
    spectral ARI and, given ``cells`` too (:func:`embedding_metrics`'), the held-out-cell direction probe."""
    labels = np.asarray(labels)
    ari, nmi = kmeans_agreement(emb, labels, seed)
    out = {"kmeans_ari": ari, "kmeans_nmi": nmi,
           "silhouette_umap": silhouette(umap_xy, labels, "euclidean") if umap_xy is not None else None,
           "spectral_ari_embedding": spectral_agreement(_unit_rows(emb), labels, seed),
           "disjoint_neg_logloss_umap": None, "disjoint_bacc_umap": None}
    if umap_xy is not None:
        out["hdbscan_clusters"], out["hdbscan_ari"] = hdbscan_plane(umap_xy, labels)
        out["knn_purity_umap"] = knn_purity(umap_xy, labels)
        out["trustworthiness"] = plane_trustworthiness(emb, umap_xy)
        out["spectral_ari_umap"] = spectral_agreement(umap_xy, labels, seed)
        if cells is not None:
            out["disjoint_neg_logloss_umap"], out["disjoint_bacc_umap"] = disjoint_probe(umap_xy, labels, cells)
    else:
        out.update(hdbscan_clusters=None, hdbscan_ari=None, knn_purity_umap=None, trustworthiness=None,
                   spectral_ari_umap=None)
    return out


def cluster_metrics(emb: np.ndarray, labels: np.ndarray, start_xy: np.ndarray, maze_unit: float,
                    umap_xy: np.ndarray | None = None, cells: np.ndarray | None = None, seed: int = 0) -> dict:
    """Every metric of :func:`rules` for one embedding of one probe set:
    :func:`embedding_metrics` and :func:`seeded_metrics` (the plane's metrics only given ``umap_xy``, its
    direction probe only given ``cells``)."""
    out = embedding_metrics(emb, labels, start_xy, maze_unit, cells)
    out.update(seeded_metrics(emb, labels, umap_xy, seed, cells))
    return {key: out[key] for key in METRICS + SEPARATION_METRICS}


def fit_umap(emb: np.ndarray, seed: int) -> np.ndarray:
    """2-D UMAP of embeddings with :data:`UMAP_PARAMS` and ``random_state=seed`` (single-threaded, exact)."""
    # umap-learn and numba (~2 s) only when a plane is fitted
    import umap

    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=".*n_jobs.*")
        reducer = umap.UMAP(random_state=seed, **UMAP_PARAMS)
        return reducer.fit_transform(np.asarray(emb, dtype=np.float32)).astype(np.float32)
