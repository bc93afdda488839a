"""V1's power analysis (preregistration.md, "Power"), from N1's committed per-seed numbers alone
(studies/n1-neighbours/n1.json, block "ablations val-best": 3 seeds, state CARL and its ablations, each at its own
validation-best step). Prints power.txt.

    .venv/bin/python studies/v1-visual-neighbours/power.py > studies/v1-visual-neighbours/power.txt

For each V1 difference: N1's seed-level SD of D_s (df 2) and the clustered bootstrap SE of the seed-averaged
per-reference difference for 8 seeds, extrapolated from N1's per-seed files (studies/n1-neighbours/ablations/
seed<S>/neighbours.json) as SE^2(n) = A + B / n, with A and B solved from the mean one-seed SE^2 and the 3-seed
SE^2 (A: the part of the per-reference noise that more seeds do not remove). Power of the seed-level paired t
interval (8 seeds, noncentral t) and of the bootstrap interval (normal approximation), at the comparison's level
(95 % for carl - random, 1 - 0.05/3 for each ablation). The rule reads a
direction only when both intervals exclude 0, so the joint power lies between max(0, p_t + p_boot - 1) and
min(p_t, p_boot); the table gives that lower bound.
"""

from __future__ import annotations

import json
import runpy
from pathlib import Path

import numpy as np
from scipy import stats

HERE = Path(__file__).resolve().parent
RULE = runpy.run_path(str(HERE / "rule.py"))
N1 = HERE.parent / "n1-neighbours" / "n1.json"
N = len(RULE["SEEDS"])


def power_t(effect: float, sd: float, n: int, alpha: float) -> float:
    """Two-sided power of the one-sample t test of n paired differences with SD sd at a true mean effect."""
    df, nc = n - 1, effect / (sd / np.sqrt(n))
    c = stats.t.ppf(1 - alpha / 2, df)
    p = float(stats.nct.sf(c, df, nc) + stats.nct.cdf(-c, df, nc))
    # scipy's noncentral t gives NaN far in its tail (nc > ~20 here): the normal approximation, 1 to many digits
    return p if np.isfinite(p) else float(stats.norm.sf(c - nc))


def power_z(effect: float, se: float, alpha: float) -> float:
    """Two-sided power of a normal interval with standard error se at a true effect."""
    z = stats.norm.ppf(1 - alpha / 2)
    return float(stats.norm.cdf(effect / se - z) + stats.norm.cdf(-effect / se - z))


def mde_t(sd: float, n: int, alpha: float, target: float = 0.8) -> float:
    """The smallest true effect the t interval detects with power ``target``."""
    lo, hi = 0.0, 20 * sd
    for _ in range(80):
        mid = (lo + hi) / 2
        lo, hi = (mid, hi) if power_t(mid, sd, n, alpha) < target else (lo, mid)
    return hi


def per_reference(seed: int) -> dict:
    """{method: per-reference agreement} of N1's ablations search of one seed, and the references' trajectories."""
    r = json.loads((HERE.parent / "n1-neighbours" / "ablations" / f"seed{seed}" / "neighbours.json").read_text())
    out = {m: np.array([np.nan if v is None else v for v in e["label_agreement"]["backward-walk"]["per_reference"]])
           for m, e in r["methods"].items()}
    return out, np.array(r["methods"]["carl"]["label_agreement"]["backward-walk"]["reference_trajectories"])


def se_at(a: str, b: str, n: int) -> tuple[float, float, float]:
    """(one-seed SE, 3-seed SE, extrapolated n-seed SE) of the clustered bootstrap of a − b (N1's per-seed files)."""
    from probe.stats import clustered

    runs = [per_reference(s) for s in (0, 1, 2)]
    clusters = runs[0][1]
    diffs = [r[a] - r[b] for r, _ in runs]
    one = float(np.mean([clustered.cluster_mean(x, clusters)["standard_error"] ** 2 for x in diffs]))
    three = clustered.cluster_mean(np.mean(diffs, axis=0), clusters)["standard_error"] ** 2
    b_part = max(0.0, (one - three) * 3 / 2)
    a_part = max(0.0, three - b_part / 3)
    return one ** 0.5, three ** 0.5, (a_part + b_part / n) ** 0.5


def main() -> None:
    """Print the table."""
    d = json.loads(N1.read_text())["ablations val-best"]["differences"]
    print(f"V1 power from {N1.relative_to(HERE.parents[1])} ('ablations val-best', seeds 0-2), {N} seeds in V1")
    rows = [("carl-random", RULE["DELTA_RANDOM"], 1 - RULE["CONFIDENCE"])]
    rows += [(f"carl-{m}", RULE["DELTA_METHODS"], 1 - RULE["ABLATION_CONFIDENCE"]) for m in RULE["ABLATIONS"]]
    for key, delta, alpha in rows:
        per_seed = np.array(d[key]["per_seed"])
        sd = float(per_seed.std(ddof=1))
        se1, se3, se = se_at(*key.split("-", 1), N)
        print(f"{key}: N1 per seed {np.round(per_seed, 4).tolist()}, mean {per_seed.mean():+.4f}, seed SD {sd:.4f}; "
              f"bootstrap SE one seed {se1:.4f}, 3 seeds {se3:.4f}, {N} seeds (extrapolated) {se:.4f}; "
              f"alpha {alpha:.4f}")
        for effect, what in ((abs(per_seed.mean()), "N1's |mean|"), (delta, "δ")):
            for k in (1, 2, 3):
                pt, pb = power_t(effect, k * sd, N, alpha), power_z(effect, k * se, alpha)
                print(f"   effect {effect:.4f} ({what}), {k} x N1's SD and SE: t {pt:.3f}, bootstrap {pb:.3f}, "
                      f"both >= {max(0.0, pt + pb - 1):.3f}")
        print(f"   80 % power of the t interval at: {mde_t(sd, N, alpha):.4f} (N1's SD), {mde_t(2 * sd, N, alpha):.4f} "
              f"(2 x), {mde_t(3 * sd, N, alpha):.4f} (3 x); of the bootstrap at "
              f"{(stats.norm.ppf(1 - alpha / 2) + stats.norm.ppf(0.8)) * se:.4f} (the {N}-seed SE)")


if __name__ == "__main__":
    main()
