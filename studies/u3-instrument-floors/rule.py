"""U3's pre-registered floor rule (``preregistration.md`` beside this file): the constants and the reading.

A criterion's value m becomes the headroom score q = (m - chance) / (best - chance). The random encoder
fails a criterion when q <= :data:`RANDOM_MAX_Q` on every one of :data:`RANDOM_SEEDS`; the deciding oracle
passes it when q >= :data:`ORACLE_MIN_Q`; a criterion is valid (may decide a verdict) only when both hold.
"""

from __future__ import annotations

import math

DATASET = "pointmaze-medium-navigate-v0"
DATASET_SHA256 = "79dbbb5489b82ac76f84e81c750cc79ac0b6a566f887d648dc1d7e26675382f5"
K = 25  # U2's runs' k
PER_DIRECTION = 500  # U2's probe set
PROBE_SEED = 0
PROBE = "dataset"
RANDOM_SEEDS = (0, 1, 2)
UMAP_SEEDS = (0, 1, 2, 3, 4)
DECIDING_ORACLE = "direction"  # (g - s)_xy / |(g - s)_xy|
REPORTED_ORACLES = ("onehot",)  # the 4-way one-hot of the nearest cardinal direction
RANDOM_MAX_Q = 0.5  # (a) random fails: q <= 0.5 on every seed
ORACLE_MIN_Q = 0.9  # (b) the oracle passes: q >= 0.9
KNN_K = 10
FAR_CELLS = {"C6": 1.0, "C7": 2.0}  # maze units

LN4 = math.log(4)
CRITERIA = {  # id -> (name, chance, best)
    "C1": ("tight φ: silhouette_embedding (cosine)", 0.0, 1.0),
    "C2": ("tight plane: silhouette_umap (euclidean, mean of 5 UMAP seeds)", 0.0, 1.0),
    "C3": ("disjoint φ: minus held-out-cell log loss of the linear probe", -LN4, 0.0),
    "C4": ("disjoint plane: the same on the UMAP plane (mean of 5 UMAP seeds)", -LN4, 0.0),
    "C5": ("held-out-cell 10-NN cosine vote in φ (neighbours in other GroupKFold(5) folds)", 0.25, 1.0),
    "C6": ("far agreement: 10-NN cosine vote, neighbours starting >= 1 maze unit away", 0.25, 1.0),
    "C7": ("far agreement: 10-NN cosine vote, neighbours starting >= 2 maze units away", 0.25, 1.0),
}
REPLACEMENT_ORDER = ("C5", "C6", "C7")  # the first valid one replaces C3
TO_VALIDATE = {"C8": "N1 agreement (humanoid): needs the fixed-step protocol (N2) with random x 3 and the oracle"}


def headroom(value: float, chance: float, best: float) -> float:
    """q = (value - chance) / (best - chance): 0 at chance, 1 at the best possible."""
    return (value - chance) / (best - chance)


def floor_reading(random_q: list[float], oracle_q: float) -> dict:
    """``{"random_fails", "oracle_passes", "valid", "reading"}`` for one criterion's headroom scores."""
    random_fails = all(q <= RANDOM_MAX_Q for q in random_q)
    oracle_passes = oracle_q >= ORACLE_MIN_Q
    if random_fails and oracle_passes:
        word = "valid (random fails, oracle passes)"
    elif not random_fails and not oracle_passes:
        word = "not valid: random passes it and the oracle fails it"
    elif not random_fails:
        word = "not valid: random passes it"
    else:
        word = "not valid: the oracle fails it"
    return {"random_fails": random_fails, "oracle_passes": oracle_passes, "valid": random_fails and oracle_passes,
            "reading": word}


def replacement(valid: dict[str, bool]) -> str | None:
    """The first valid criterion of :data:`REPLACEMENT_ORDER`, or None."""
    return next((c for c in REPLACEMENT_ORDER if valid.get(c)), None)
