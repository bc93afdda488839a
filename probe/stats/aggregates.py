"""Aggregates over tasks × seeds, with rliable's definitions (Agarwal et al., "Deep RL at the edge of the
statistical precipice"), written on numpy and scipy.stats.

A study's scores for one arm are a matrix ``(runs, tasks)``: one row per training seed, one column per
evaluation task. On it:

- :func:`iqm`: the interquartile mean, ``scipy.stats.trim_mean(scores, 0.25, axis=None)``: the mean of the
  scores pooled over runs × tasks once the lowest and the highest ``int(0.25 · N)`` of the N are cut
  (whole scores, no fractional weights);
- :func:`probability_of_improvement`: P(X > Y), per task the Mann–Whitney U statistic of X's runs against Y's
  (ties count a half) over ``n_x · n_y``, averaged over the tasks;
- :func:`score_profile`: the performance profile (rliable's score distribution), the fraction of all
  runs × tasks with a score strictly above each threshold τ.

Their 95 % intervals are rliable's stratified percentile bootstrap: each resample draws the runs with
replacement within every task separately (one draw per cell of the matrix, so the tasks stay fixed and the seeds
vary), and the interval is ``np.percentile`` of the resampled statistic at 2.5 and 97.5. For the probability of
improvement the two arms are resampled independently of each other, as rliable does: it ignores any pairing of
seeds between the arms. The draws come from ``numpy.random.RandomState(seed)``, whose stream numpy keeps fixed
across versions, and they are the draws rliable 1.2.0 makes after ``numpy.random.seed(seed)`` (its bootstrap reads
the global legacy generator), so the intervals equal rliable's to rounding.
"""

from __future__ import annotations

import numpy as np

from probe.stats.intervals import CONFIDENCE

IQM_RESAMPLES = 50_000  # rliable's default for interval estimates
PROFILE_RESAMPLES = 2_000  # rliable's default for performance profiles
AGGREGATE_SEED = 0
_CHUNK = 2_000  # resamples evaluated at once (bounds the memory of the pairwise comparisons)


def _matrix(scores) -> np.ndarray:
    """``scores`` as a float (runs, tasks) matrix; ValueError when it is not one with at least one cell."""
    x = np.asarray(scores, dtype=float)
    if x.ndim != 2 or x.size == 0:
        raise ValueError(f"scores must be a non-empty (runs, tasks) matrix, got shape {x.shape}")
    return x


def iqm(scores) -> float:
    """The interquartile mean of a (runs, tasks) matrix: ``scipy.stats.trim_mean(scores, 0.25, axis=None)``."""
    # scipy.stats (~0.5 s) on the path that computes an interval: the stats constants are imported without it
    from scipy import stats

    return float(stats.trim_mean(_matrix(scores), 0.25, axis=None))


def probability_of_improvement(x, y) -> float:
    """P(X > Y) of two (runs, tasks) matrices over the same tasks: per task the share of the ``n_x · n_y`` pairs
    of runs in which X's score is above Y's (a tie counts a half: the Mann–Whitney U over ``n_x · n_y``),
    averaged over the tasks."""
    x, y = _matrix(x), _matrix(y)
    if x.shape[1] != y.shape[1]:
        raise ValueError(f"X has {x.shape[1]} tasks and Y {y.shape[1]}: the probability of improvement needs both "
                         "on the same tasks")
    return float(_improvement(x[None], y[None])[0])


def _improvement(xb: np.ndarray, yb: np.ndarray) -> np.ndarray:
    """The probability of improvement of every resample: ``xb`` (R, n_x, M) against ``yb`` (R, n_y, M)."""
    above = (xb[:, :, None, :] > yb[:, None, :, :]).mean(axis=(1, 2))
    ties = (xb[:, :, None, :] == yb[:, None, :, :]).mean(axis=(1, 2))
    return (above + 0.5 * ties).mean(axis=1)


def score_profile(scores, taus) -> np.ndarray:
    """The performance profile: for each τ in ``taus``, the fraction of all runs × tasks scoring above τ."""
    x = _matrix(scores)
    return (x.reshape(-1)[None, :] > np.asarray(taus, dtype=float)[:, None]).mean(axis=1)


def stratified_indices(rs: np.random.RandomState, runs: int, tasks: int, reps: int) -> np.ndarray:
    """``reps`` stratified resamples of the run indices, shape (reps, runs, tasks): cell (r, n, m) is the run whose
    task-m score stands in row n of resample r, drawn uniformly with replacement for every cell."""
    return rs.randint(0, runs, size=(reps, runs, tasks))


def percentile_interval(values, confidence: float = CONFIDENCE) -> list[float]:
    """The two-sided percentile interval of bootstrap ``values`` (1-D): ``np.percentile`` at the tails."""
    tail = 100 * (1 - confidence) / 2
    lo, hi = np.percentile(np.asarray(values, dtype=float), [tail, 100 - tail])
    return [float(lo), float(hi)]


def iqm_interval(scores, reps: int = IQM_RESAMPLES, seed: int = AGGREGATE_SEED,
                 confidence: float = CONFIDENCE) -> dict:
    """``{"iqm", "ci", "runs", "tasks"}``: the IQM of a (runs, tasks) matrix and its stratified percentile bootstrap
    interval over ``reps`` resamples drawn from ``RandomState(seed)``."""
    # scipy.stats (~0.5 s) on the path that computes an interval: the stats constants are imported without it
    from scipy import stats

    x = _matrix(scores)
    runs, tasks = x.shape
    rs = np.random.RandomState(seed)
    boot = np.empty(reps)
    cols = np.arange(tasks)
    for start in range(0, reps, _CHUNK):
        idx = stratified_indices(rs, runs, tasks, min(_CHUNK, reps - start))
        boot[start:start + len(idx)] = stats.trim_mean(x[idx, cols].reshape(len(idx), -1), 0.25, axis=1)
    return {"iqm": iqm(x), "ci": percentile_interval(boot, confidence), "runs": runs, "tasks": tasks}


def improvement_interval(x, y, reps: int = IQM_RESAMPLES, seed: int = AGGREGATE_SEED,
                         confidence: float = CONFIDENCE) -> dict:
    """``{"probability", "ci", "runs_x", "runs_y", "tasks"}``: P(X > Y) (:func:`probability_of_improvement`) and its
    percentile interval over ``reps`` resamples in which X and Y are each resampled by task, independently of each
    other (per resample X's draw, then Y's, from one ``RandomState(seed)``)."""
    point = probability_of_improvement(x, y)
    x, y = _matrix(x), _matrix(y)
    (nx, tasks), ny = x.shape, y.shape[0]
    rs = np.random.RandomState(seed)
    cols = np.arange(tasks)
    boot = np.empty(reps)
    for start in range(0, reps, _CHUNK):
        count = min(_CHUNK, reps - start)
        ix, iy = np.empty((count, nx, tasks), dtype=int), np.empty((count, ny, tasks), dtype=int)
        for r in range(count):  # X's draw, then Y's, resample by resample
            ix[r] = rs.randint(0, nx, size=(nx, tasks))
            iy[r] = rs.randint(0, ny, size=(ny, tasks))
        boot[start:start + count] = _improvement(x[ix, cols], y[iy, cols])
    return {"probability": point, "ci": percentile_interval(boot, confidence), "runs_x": nx, "runs_y": ny,
            "tasks": tasks}


def profile_interval(scores, taus, reps: int = PROFILE_RESAMPLES, seed: int = AGGREGATE_SEED,
                     confidence: float = CONFIDENCE) -> dict:
    """``{"tau", "fraction", "ci_low", "ci_high"}``: the performance profile (:func:`score_profile`) at ``taus``
    with a pointwise stratified percentile bootstrap band over ``reps`` resamples from ``RandomState(seed)``."""
    x = _matrix(scores)
    taus = np.asarray(taus, dtype=float)
    runs, tasks = x.shape
    rs = np.random.RandomState(seed)
    idx = stratified_indices(rs, runs, tasks, reps)
    flat = x[idx, np.arange(tasks)].reshape(reps, -1)
    boot = np.stack([(flat > tau).mean(axis=1) for tau in taus], axis=1)
    tail = 100 * (1 - confidence) / 2
    lo, hi = np.percentile(boot, [tail, 100 - tail], axis=0)
    return {"tau": taus.tolist(), "fraction": score_profile(x, taus).tolist(), "ci_low": lo.tolist(),
            "ci_high": hi.tolist()}


def aggregates(scores: dict[str, np.ndarray], pairs: list[tuple[str, str]], taus,
               confidence: float = CONFIDENCE) -> dict:
    """Every aggregate of the arms' (runs, tasks) ``scores``: per arm the IQM with its interval and the performance
    profile at ``taus``; per (A, B) in ``pairs`` (both among the arms, on the same number of tasks) P(A > B) with
    its interval. Each statistic draws from its own ``RandomState`` at :data:`AGGREGATE_SEED`, so adding an arm
    changes no other arm's numbers."""
    out = {"definitions": "rliable", "confidence": confidence, "iqm_resamples": IQM_RESAMPLES,
           "profile_resamples": PROFILE_RESAMPLES, "seed": AGGREGATE_SEED,
           "iqm": {arm: iqm_interval(s, confidence=confidence) for arm, s in scores.items()},
           "improvement": [], "profile": {arm: profile_interval(s, taus, confidence=confidence)
                                          for arm, s in scores.items()}}
    for a, b in pairs:
        if a in scores and b in scores and scores[a].shape[1] == scores[b].shape[1]:
            out["improvement"].append({"a": a, "b": b, **improvement_interval(scores[a], scores[b],
                                                                             confidence=confidence)})
    return out
