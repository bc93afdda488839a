"""S4's pre-registered secondary: the trend of the paired difference against log10(steps), from the committed files.

    .venv/bin/python studies/s4-hiql100-carl-budget/trend.py [TRIALS_DIR]

Reads TRIALS_DIR/<arm>/seed<S>/{trial.json, eval_step<N>.json} (default: this study's trials/), the files
`probe sweep` copies there, and nothing else: stdlib, numpy and scipy, no probe import, so that later changes to
the library cannot change this reading. The rule (spec.toml, decision_rule, "Secondary"):

- d_s(t) = 100 * (overall_success of hiql+carl - overall_success of hiql-rep100) at step t, seed s, for
  t in 5,000, 10,000, 15,000, 20,000 (points of success);
- b_s = the ordinary least-squares slope of d_s(t) on log10(t) over those four steps (points per decade of steps);
- the two-sided 95 % one-sample Student t interval of the mean of b_s over the pre-registered seeds 0-7;
- 'the gap opens with training' if its lower bound > 0, 'the gap closes with training' if its upper bound < 0,
  'no trend detected' if it covers 0, 'degenerate' if every seed gives the same slope; followed by the budget.

A seed counts only when both arms' trial.json say "done" and hold all four evaluations. With fewer than the 8
pre-registered seeds the reading is marked interim and gives no verdict.
"""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import numpy as np
from scipy import stats

ARMS = ("hiql+carl", "hiql-rep100")  # A, B: the difference is A - B
SEEDS = tuple(range(8))
STEPS = (5000, 10000, 15000, 20000)
BUDGET = ("over 5,000-20,000 steps x 256, at 0.5-2 % of the paper's steps (1,000,000 x 1,024; "
          "0.12-0.5 % of its samples)")
CONFIDENCE = 0.95


def read_seed(trials: Path, arm: str, seed: int) -> dict[int, float] | None:
    """{step: success in %} of one finished trial, or None when it has not finished."""
    d = trials / arm / f"seed{seed}"
    try:
        record = json.loads((d / "trial.json").read_text())
    except (OSError, ValueError):
        return None
    if not isinstance(record, dict) or record.get("status") != "done":
        return None
    out = {}
    for step in STEPS:
        try:
            row = json.loads((d / f"eval_step{step}.json").read_text())
        except (OSError, ValueError):
            return None
        row = row if isinstance(row, dict) else {}
        value = row.get("overall_success")
        if row.get("step") != step or not isinstance(value, (int, float)) or not 0.0 <= value <= 1.0:
            raise SystemExit(f"{d}/eval_step{step}.json: not an evaluation at step {step} with a success in [0, 1]")
        out[step] = 100.0 * value
    return out


def slope(x: np.ndarray, y: np.ndarray) -> float:
    """OLS slope of y on x."""
    xc = x - x.mean()
    return float(np.dot(xc, y - y.mean()) / np.dot(xc, xc))


def t_interval(values: np.ndarray) -> tuple[float, float, float, float]:
    """(mean, sd, lower, upper) of the two-sided Student t interval of the mean."""
    n = len(values)
    mean, sd = float(np.mean(values)), float(np.std(values, ddof=1))
    half = float(stats.t.ppf(0.5 + CONFIDENCE / 2, n - 1)) * sd / math.sqrt(n)
    return mean, sd, mean - half, mean + half


def reading(lo: float, hi: float) -> str:
    """The pre-registered words for an interval of the mean slope."""
    if lo == hi:
        return "degenerate (every seed gives the same slope: a zero-width interval supports no inference)"
    if lo > 0:
        return "the gap opens with training (the slope's interval lies above 0)"
    if hi < 0:
        return "the gap closes with training (the slope's interval lies below 0)"
    return "no trend detected (the slope's interval covers 0)"


def main(argv: list[str]) -> int:
    trials = Path(argv[1]) if len(argv) > 1 else Path(__file__).resolve().parent / "trials"
    x = np.log10(np.array(STEPS, dtype=float))
    rows = []
    for seed in SEEDS:
        a, b = (read_seed(trials, arm, seed) for arm in ARMS)
        if a is None or b is None:
            continue
        d = np.array([a[t] - b[t] for t in STEPS])
        rows.append((seed, d, slope(x, d)))
    print(f"s4-hiql100-carl-budget, secondary: {ARMS[0]} - {ARMS[1]} against log10(steps), "
          f"{len(rows)} of {len(SEEDS)} paired seeds finished")
    print("seed  " + "  ".join(f"d@{t:>5}" for t in STEPS) + "  slope (points per decade)")
    for seed, d, b in rows:
        print(f"{seed:>4}  " + "  ".join(f"{v:+7.1f}" for v in d) + f"  {b:+.1f}")
    if len(rows) < 2:
        print("interim: fewer than 2 paired seeds; no interval")
        return 0
    diffs = np.array([d for _, d, _ in rows])
    for j, t in enumerate(STEPS):
        m, _, lo, hi = t_interval(diffs[:, j])
        print(f"paired difference at {t:,}: {m:+.1f} [{lo:+.1f}, {hi:+.1f}] (paired t 95 % CI)")
    m, sd, lo, hi = t_interval(np.array([b for _, _, b in rows]))
    print(f"mean slope {m:+.1f} points per decade of steps, SD {sd:.1f}; one-sample t 95 % CI [{lo:+.1f}, {hi:+.1f}]")
    print("  (a slope of 10 points per decade is +6.0 points from 5,000 to 20,000 steps, "
          "+23 from 5,000 to the paper's 1,000,000)")
    words = reading(lo, hi)
    if len(rows) < len(SEEDS):
        print(f"interim: {len(rows)} of {len(SEEDS)} pre-registered seeds finished; no verdict until all have "
              f"(the interval so far reads: {words})")
    else:
        print(f"verdict (secondary): {words}, {BUDGET}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
