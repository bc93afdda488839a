"""Power of the two-sided paired t test, from the noncentral t distribution (``scipy.stats.nct``).

The studies' rule reads a paired t interval of A − B over n seeds; the test it inverts rejects
``effect = 0`` at level ``alpha`` with probability :func:`paired_t_power` when the true mean
difference is ``effect`` and the differences' standard deviation is ``sd``.
"""

from __future__ import annotations

import math

from probe.stats.intervals import t_interval

ALPHA = 0.05
TARGET = 0.8


def paired_t_power(effect: float, sd: float, n: int, alpha: float = ALPHA) -> float | None:
    """P(|T| > t_crit) for T noncentral t with n − 1 degrees of freedom and noncentrality
    ``effect / (sd / sqrt(n))``; None under two seeds or for a zero ``sd``."""
    # scipy (~0.5 s) only when a power is computed: probe.stats is imported without it
    from scipy import stats

    if n < 2 or not sd > 0:
        return None
    df, nc = n - 1, effect * math.sqrt(n) / sd
    crit = stats.t.ppf(1 - alpha / 2, df)
    return float(stats.nct.sf(crit, df, nc) + stats.nct.cdf(-crit, df, nc))


def seeds_for_power(effect: float, sd: float, target: float = TARGET, alpha: float = ALPHA, n_min: int = 2,
                    n_max: int = 100_000) -> int | None:
    """The smallest n >= ``n_min`` whose :func:`paired_t_power` reaches ``target`` (None: not within ``n_max``,
    or no effect to detect)."""
    if not sd > 0 or effect == 0:
        return None
    lo = hi = max(2, n_min)
    # double up to the first n with enough power (far past it the noncentral t's tail is not finite), then bisect
    while paired_t_power(effect, sd, hi, alpha) < target:
        if hi >= n_max:
            return None
        lo, hi = hi + 1, min(2 * hi, n_max)
    while lo < hi:  # the power grows with n
        mid = (lo + hi) // 2
        if paired_t_power(effect, sd, mid, alpha) >= target:
            hi = mid
        else:
            lo = mid + 1
    return lo


def detectable_effect(sd: float, n: int, target: float = TARGET, alpha: float = ALPHA) -> float | None:
    """The smallest true mean difference (> 0, in the units of ``sd``) that the paired t test over ``n`` seeds
    detects with power ``target``: where the paper gives no effect size, what a study of n seeds could have
    seen. None under two seeds or for a zero ``sd``."""
    # scipy (~0.5 s) only when a power is computed: probe.stats is imported without it
    from scipy import optimize

    if n < 2 or not sd > 0:
        return None
    hi = sd
    while paired_t_power(hi, sd, n, alpha) < target:  # the power grows with the effect
        hi *= 2
    return float(optimize.brentq(lambda e: paired_t_power(e, sd, n, alpha) - target, 0.0, hi, xtol=1e-12 * hi))


def design_power(differences: list[float], effect: float | None, alpha: float = ALPHA) -> dict:
    """The power of a study's design at ``effect`` (the paper's), taking the sample SD of its own paired
    ``differences`` as the truth (a post-hoc figure: it moves with the SD's own noise), and the seeds
    that 80 % power at that SD would need."""
    n, sd = len(differences), t_interval(differences)["sd"]
    power = None if effect is None or sd is None else paired_t_power(effect, sd, n, alpha)
    return {"n": n, "sd": sd, "effect": effect, "power": power,
            "seeds_for_80": None if power is None else seeds_for_power(effect, sd, TARGET, alpha), "alpha": alpha}


def power_sentence(p: dict | None) -> str | None:
    """:func:`design_power`'s result in words, for reports and readings (None when it has no power)."""
    if not p or p.get("power") is None:
        return None
    need = f"80 % would need {p['seeds_for_80']:,}" if p["seeds_for_80"] else "80 % is out of reach"
    return (f"power of the paired t test at the paper's effect, taking this study's SD of paired differences "
            f"({p['sd']:.1f} points) as the truth (post hoc): {p['power']:.2f} at {p['n']} seeds; {need}")
