"""Study U2's metrics (probe/analysis/umap/metrics.py) on small planted embeddings: the held-out-cell linear
direction probe ("disjoint": minus its pooled held-out log loss) and spectral clustering ARI."""

from __future__ import annotations

import numpy as np
import pytest

from probe.analysis.umap import metrics as pm

N_PER = 50  # rows per direction
N_CELLS = 12


def planted(margin: float, seed: int = 0, dims: int = 6) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(x, labels, cells): 4 unit-noise clusters whose centres lie ``margin`` apart along the axes, rows spread
    at random over :data:`N_CELLS` maze cells."""
    rng = np.random.default_rng(seed)
    labels = np.repeat(np.arange(4), N_PER)
    x = margin * np.eye(dims)[labels] + rng.normal(0, 1, (len(labels), dims))
    return x, labels, rng.integers(0, N_CELLS, len(labels))


def test_folds_never_test_on_a_training_cell():
    """Each fold's test cells are absent from its training rows; the test rows of all folds are every row once."""
    _x, _labels, cells = planted(1.0)
    folds = pm.held_out_cell_folds(cells)
    assert len(folds) == pm.LEAKAGE_FOLDS
    for train, test in folds:
        assert not set(cells[train]) & set(cells[test])
    assert sorted(np.concatenate([test for _train, test in folds]).tolist()) == list(range(len(cells)))
    assert [t.tolist() for _tr, t in folds] == [t.tolist() for _tr, t in pm.held_out_cell_folds(cells)]  # fixed
    assert pm.held_out_cell_folds(np.zeros(10)) == []


def test_probe_learns_nothing_from_features_only_its_test_cell_has():
    """Each (cell, direction) gets its own feature: within a cell the direction is perfectly decodable, across
    cells not at all. A probe scored on the cells it trained on would be perfect; held out, it is at chance."""
    labels = np.tile(np.arange(4), N_CELLS * 10)
    cells = np.repeat(np.arange(N_CELLS), 40)
    x = np.eye(N_CELLS * 4)[cells * 4 + labels]
    score, bacc = pm.disjoint_probe(x, labels, cells)
    assert bacc == pytest.approx(0.25, abs=0.01)
    assert score == pytest.approx(-np.log(4), abs=0.01)


def test_disjoint_is_minus_the_pooled_held_out_log_loss():
    """The score equals sklearn's own pipeline under cross_val_predict on the same folds, negated."""
    from sklearn.linear_model import LogisticRegression
    from sklearn.metrics import balanced_accuracy_score, log_loss
    from sklearn.model_selection import GroupKFold, cross_val_predict
    from sklearn.pipeline import make_pipeline
    from sklearn.preprocessing import StandardScaler

    x, labels, cells = planted(1.5)
    probe = make_pipeline(StandardScaler(), LogisticRegression(C=1.0, max_iter=5000))
    proba = cross_val_predict(probe, x, labels, groups=cells, cv=GroupKFold(5), method="predict_proba")
    score, bacc = pm.disjoint_probe(x, labels, cells)
    assert score == pytest.approx(-log_loss(labels, proba), rel=1e-9)
    assert bacc == pytest.approx(balanced_accuracy_score(labels, proba.argmax(axis=1)))
    assert score < 0


def test_separated_clusters_score_more_disjoint_than_overlapping_ones():
    """Planted clusters with a margin beat overlapping ones in score and balanced accuracy; a wider margin
    scores higher still where the accuracy has saturated (the log loss does not)."""
    overlapping, separated, wider = (pm.disjoint_probe(*planted(m)) for m in (0.3, 6.0, 12.0))
    assert separated[0] > overlapping[0] and separated[1] > overlapping[1]
    assert overlapping[1] < 0.5 and separated[1] == wider[1] == 1.0
    assert wider[0] > separated[0]


def test_a_direction_missing_from_a_training_fold_still_scores_four_labels():
    """A direction seen in one cell only is absent from one fold's training rows: finite, worse than without."""
    x, labels, cells = planted(6.0)
    cells = np.where(labels == 3, N_CELLS, cells)  # direction 3 lives in a cell of its own
    score, bacc = pm.disjoint_probe(x, labels, cells)
    assert np.isfinite(score) and score < pm.disjoint_probe(*planted(6.0))[0]
    assert bacc == pytest.approx(0.75, abs=0.02)  # direction 3 is never predicted when held out


def test_spectral_ari_one_on_separated_clusters_and_zero_on_shuffled_labels():
    x, labels, _cells = planted(12.0)
    assert pm.spectral_agreement(x, labels, seed=0) == 1.0
    shuffled = np.random.default_rng(1).permutation(labels)
    assert abs(pm.spectral_agreement(x, shuffled, seed=0)) < 0.02
    assert pm.spectral_agreement(x, labels, seed=3) == pm.spectral_agreement(x, labels, seed=3)
    assert np.isnan(pm.spectral_agreement(x[:pm.SPECTRAL_NEIGHBOURS], labels[:pm.SPECTRAL_NEIGHBOURS], seed=0))


def test_probe_umap_computes_the_new_metrics_in_both_spaces():
    """embedding_metrics holds the φ probe; seeded_metrics spectral ARI in both spaces and, given the cells,
    the plane's probe; every key is among the written, paired metrics and named by rules()."""
    x, labels, cells = planted(6.0)
    plane = x[:, :2]
    fixed = pm.embedding_metrics(x, labels, np.zeros((len(labels), 2)), 1.0, cells=cells)
    assert (fixed["disjoint_neg_logloss_embedding"], fixed["disjoint_bacc_embedding"]) == pm.disjoint_probe(
        x, labels, cells)
    seeded = pm.seeded_metrics(x, labels, plane, 0, cells=cells)
    assert (seeded["disjoint_neg_logloss_umap"], seeded["disjoint_bacc_umap"]) == pm.disjoint_probe(
        plane, labels, cells)
    assert seeded["spectral_ari_embedding"] == pm.spectral_agreement(x / np.linalg.norm(x, axis=1)[:, None],
                                                                     labels, 0)
    assert seeded["spectral_ari_umap"] == pm.spectral_agreement(plane, labels, 0)
    assert pm.seeded_metrics(x, labels, plane, 0)["disjoint_neg_logloss_umap"] is None
    assert set(pm.SYMMETRIC_METRICS) <= set(pm.SEPARATION_METRICS)
    assert set(pm.SYMMETRIC_METRICS) <= set(fixed) | set(seeded)
    assert set(pm.SYMMETRIC_METRICS) <= set(pm.rules()["metrics"])
