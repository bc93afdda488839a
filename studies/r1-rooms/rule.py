"""R1's pre-registered reading (``preregistration.md`` beside this file) of ``probe rooms``' summary.

Per ``<agent>+carl`` arm against its plain arm, on the paired held-out success interval:
**reproduced** when it excludes 0 from above, the arm's own interval lies above the best floor
and it solves at least :data:`PAPER_SOLVED_FRACTION` of the held-out rooms on average; **CARL
helps, below the paper** when it excludes 0 from above otherwise; **not reproduced
(uninformative ...)** when it covers both 0 and the paper's effect (1 − the plain arm's held-out
success); **not reproduced** otherwise; **too few seeds** without an interval.
"""

from __future__ import annotations

from probe.stats import verdicts

PAPER_SOLVED_FRACTION = 0.875  # "solves all held-out rooms": at least 3.5 of 4 on average


def verdict(summary: dict, arm: str, base: str, n_held: int) -> str:
    """The reading of ``arm`` (with CARL) against ``base`` in a rooms-summary record (module docstring)."""
    diff = summary["paired"].get(f"{arm} - {base}", {}).get("held_out_success")
    if not diff or diff["ci95"] is None:
        return "too few seeds"
    best_floor = max(v["mean"] for v in summary["floors"].values())
    mine = summary["arms"][arm]
    paper_effect = 1.0 - summary["arms"][base]["held_out_success"]["mean"]
    if verdicts.sign(diff["ci95"]) == 1:
        ci = mine["held_out_success"]["ci95"]
        if ci and ci[0] > best_floor and mine["held_out_solved"]["mean"] >= PAPER_SOLVED_FRACTION * n_held:
            return "reproduced"
        return "CARL helps, below the paper"
    if verdicts.covers(diff["ci95"], paper_effect):
        return "not reproduced (uninformative: the interval covers 0 and the paper's effect)"
    return "not reproduced"


def study_verdicts(summary: dict) -> dict[str, str]:
    """``{"<arm> vs <base>": reading}`` for every ``+carl`` arm of ``summary`` whose plain arm is there too."""
    out = {}
    for arm in summary["arms"]:
        base = arm.replace("+carl", "")
        if "+carl" in arm and base in summary["arms"]:
            out[f"{arm} vs {base}"] = verdict(summary, arm, base, len(summary["held_out_rooms"]))
    return out
