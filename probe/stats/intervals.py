"""The one Student t interval of a mean over seeds, shared by ``probe report``, ``probe umap``'s
seed aggregation, ``probe neighbours``' seed-level line and ``probe rooms``.

``scipy.stats.t.interval`` with n − 1 degrees of freedom at 95 % by default; missing (None)
and non-finite values are left out; fewer than two values give no interval; values that are
all equal give a zero-width one.
"""

from __future__ import annotations

import math

import numpy as np

CONFIDENCE = 0.95


def t_interval(values, confidence: float = CONFIDENCE) -> dict:
    """``{"n", "mean", "sd", "ci": [low, high], "half_width"}`` of the finite ``values``
    (``ci`` [None, None] and ``sd``/``half_width`` None where they do not exist)."""
    # scipy.stats (~0.5 s) on the path that computes an interval: the stats constants are imported without it
    from scipy import stats

    v = np.asarray([float(x) for x in values if x is not None and math.isfinite(float(x))], dtype=np.float64)
    n = len(v)
    if n == 0:
        return {"n": 0, "mean": None, "sd": None, "ci": [None, None], "half_width": None}
    mean = float(v.mean())
    if n < 2:
        return {"n": 1, "mean": mean, "sd": None, "ci": [None, None], "half_width": None}
    sd = float(v.std(ddof=1))
    if sd == 0.0:
        lo = hi = mean
    else:
        lo, hi = stats.t.interval(confidence, n - 1, loc=mean, scale=sd / math.sqrt(n))
    return {"n": n, "mean": mean, "sd": sd, "ci": [float(lo), float(hi)], "half_width": float(hi - mean)}
