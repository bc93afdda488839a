"""V1's pre-registered decision rule (``preregistration.md`` beside this file): the floor gate on the agreement
criterion and the reading of each paired difference. It belongs to the study, not to probe: the library computes
the metrics and intervals (``summarise.py`` gathers them into ``v1.json``), this file reads them. Where this file
and preregistration.md disagree, preregistration.md holds.

A paired difference A − B of agreement is read from two intervals over the same references: the seed-level
paired Student t interval of the per-seed differences D_s (df = seeds − 1) and the bootstrap interval, clustered
by trajectory, of the per-reference difference averaged over the seeds (N1's headline). A direction is read only
when both exclude 0 on the same side, and support and contradiction are read by the same words either way.
"""

from __future__ import annotations

LABEL = "backward-walk"
DATASET = "visual-humanoidmaze-medium-navigate-v0"
STATE_DATASET = "humanoidmaze-medium-navigate-v0"
SEEDS = tuple(range(8))
STEP = 2000  # the one reading step of every method
BATCH_SIZE = 256
PAPER = (1_000_000, 1_024)  # the paper's state budget (steps, batch)
OGBENCH_VISUAL = (500_000, 256)  # OGBench's visual HIQL runs
BUDGET = ("at 0.2 % of the paper's steps (2,000 x 256 against 1,000,000 x 1,024; 0.05 % of its samples), "
          "0.4 % of OGBench's visual steps and samples (500,000 x 256)")
ABLATIONS = ("single-action-carl", "multi-action-idm", "single-action-idm")
CONFIDENCE = 0.95  # the primary, carl − random
ABLATION_CONFIDENCE = 1 - 0.05 / 3  # each of the three carl − ablation readings (Bonferroni over the three)
DELTA_RANDOM = 0.10  # N1's δ (agreement points)
DELTA_METHODS = 0.03  # δ between two trained φ (carl − ablation, visual carl − state carl)
RANDOM_MAX_Q = 0.5  # U3's margin (a): random fails when q <= 0.5 on every seed
U3_ORACLE_MIN_Q = 0.9  # U3's margin (b), reported beside the gate (preregistration.md, "Floors")


def headroom(agreement: float, base_rate: float) -> float:
    """U3's headroom score of an agreement: q = (a − base rate) / (1 − base rate)."""
    return (agreement - base_rate) / (1.0 - base_rate)


def floor_gate(random_agreement: list[float | None], oracle_agreement: float | None, oracle_minus_random_low,
               base_rate: float) -> dict:
    """Whether agreement may decide V1 (``valid``), with the words of the gate and of U3's oracle margin.

    The gate: (a) random's q <= RANDOM_MAX_Q on every seed (U3's random margin; a missing seed fails it) and
    (b) the lower bound of the oracle − random interval (clustered bootstrap, seed-averaged) > 0 (N1's ceiling
    condition). U3's oracle margin (q >= 0.9) is read and reported; it does not gate (preregistration.md)."""
    qs = [None if a is None else headroom(a, base_rate) for a in random_agreement]
    random_fails = bool(qs) and all(q is not None and q <= RANDOM_MAX_Q for q in qs)
    ceiling = oracle_minus_random_low is not None and oracle_minus_random_low > 0
    oracle_q = None if oracle_agreement is None else headroom(oracle_agreement, base_rate)
    u3 = oracle_q is not None and oracle_q >= U3_ORACLE_MIN_Q
    if random_fails and ceiling:
        word = "valid (random fails, the oracle is above random)"
    elif not random_fails and not ceiling:
        word = "not valid: random passes it and there is no ceiling above random"
    elif not random_fails:
        word = "not valid: random passes it"
    else:
        word = "not valid: no ceiling above random"
    return {"valid": random_fails and ceiling, "reading": word, "random_q": qs, "oracle_q": oracle_q,
            "u3_oracle_passes": u3,
            "u3_reading": ("U3's oracle margin holds" if u3 else
                           "under U3's oracle margin (q >= 0.9) agreement would decide nothing")}


def _inside(ci, delta: float) -> bool:
    return -delta < ci[0] and ci[1] < delta


def compare(t_ci, boot_ci, per_seed: list[float | None], a: str, b: str, delta: float) -> str:
    """The words for A − B from its seed-level t interval and its clustered bootstrap interval (each [low, high])."""
    if t_ci is None or boot_ci is None or None in (*t_ci, *boot_ci) or any(d is None for d in per_seed):
        return "no interval"
    if len(set(per_seed)) == 1:
        return "degenerate (every seed gives the same difference)"
    if t_ci[0] > 0 and boot_ci[0] > 0:
        return f"{a} above {b}" + (f", by δ = {delta} or more" if min(t_ci[0], boot_ci[0]) >= delta else "")
    if t_ci[1] < 0 and boot_ci[1] < 0:
        return f"{a} below {b}" + (f", by δ = {delta} or more" if max(t_ci[1], boot_ci[1]) <= -delta else "")
    if _inside(t_ci, delta) and _inside(boot_ci, delta):
        return f"no difference of δ = {delta}'s size"
    if (t_ci[0] > 0 or t_ci[1] < 0) != (boot_ci[0] > 0 or boot_ci[1] < 0):
        return "not resolved (one interval excludes 0, the other does not)"
    return "uninformative"


def hypothesis_word(reading: str, a: str, b: str) -> str:
    """The hypothesis' word for a reading of A − B (the hypothesis is A above B): supported, contradicted,
    not supported (no difference of δ's size), or the reading's own word."""
    if reading.startswith(f"{a} above {b}"):
        return "supported"
    if reading.startswith(f"{a} below {b}"):
        return "contradicted"
    if reading.startswith("no difference"):
        return "not supported"
    return reading.split(" (")[0]


def _comparison(entry: dict | None, a: str, b: str, delta: float, gate: dict, level: str,
                hypothesis: bool = True) -> dict:
    """One difference's reading and verdict (gated by the floor; ``hypothesis`` False: a two-sided secondary)."""
    if entry is None:
        return {"reading": "no interval", "verdict": "no verdict: not run"}
    ci = entry[level]
    reading = compare(ci["t"], ci["pooled"], entry["per_seed"], a, b, delta)
    if not gate["valid"]:
        return {"reading": reading, "verdict": f"no verdict: agreement is {gate['reading']}, {BUDGET}"}
    word = hypothesis_word(reading, a, b) if hypothesis else "secondary, no hypothesis"
    return {"reading": reading, "verdict": f"{word}: {reading}, {BUDGET}"}


def study_verdicts(summary: dict) -> dict:
    """Every pre-registered reading of ``summary`` (summarise.py's ``v1.json``): the floor gate, the primary
    (carl − random), the three carl − ablation readings and the secondary visual carl − state carl. With fewer
    seeds than :data:`SEEDS` in any entry the reading is interim and gives no verdict."""
    seeds = summary.get("seeds", [])
    diffs = summary.get("differences", {})
    agree = summary.get("agreement", {})
    gate = floor_gate(agree.get("random", {}).get("per_seed", []), agree.get("oracle", {}).get("estimate"),
                      (diffs.get("oracle-random", {}).get("95") or {}).get("pooled", [None])[0],
                      summary.get("base_rate", 0.0))
    out = {"floor": gate}
    if sorted(seeds) != list(SEEDS):
        out["interim"] = f"interim: seeds {seeds} of {list(SEEDS)}, no verdict"
        return out
    out["carl-random"] = _comparison(diffs.get("carl-random"), "carl", "random", DELTA_RANDOM, gate, "95")
    for m in ABLATIONS:
        out[f"carl-{m}"] = _comparison(diffs.get(f"carl-{m}"), "carl", m, DELTA_METHODS, gate, "ablation")
    out["visual-carl-state-carl"] = _comparison(diffs.get("visual-carl-state-carl"), "visual carl", "state carl",
                                                DELTA_METHODS, gate, "95", hypothesis=False)
    return out
