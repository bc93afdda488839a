"""Leave-one-out on S2's and S2-ext's committed per-seed differences: the paired t interval and its reading with each
seed dropped in turn. Writes ``studies/s2-hiql100-carl/leave-one-out.json`` (the one studies/README.md cites).

    .venv/bin/python studies/s2-hiql100-carl/leave_one_out.py

Each study is read as its report reads it: its committed trials (``probe.experiments.report.find_trials``), the
success at its final step (5,000), the paired difference of its spec's compare pair
(``probe.stats.paired.paired_difference``), and the verdict words of ``probe.stats.verdicts.read`` against the
paper's effect from its spec's ``[paper]`` block. A post-hoc robustness check: it decides nothing.
"""

from __future__ import annotations

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from probe.core import io as pio  # noqa: E402
from probe.experiments.report import find_trials, value_of  # noqa: E402
from probe.experiments.sweep_spec import load_spec  # noqa: E402
from probe.stats import verdicts  # noqa: E402
from probe.stats.paired import paired_difference  # noqa: E402

STUDIES = ("s2-hiql100-carl", "s2ext-hiql100-carl")
OUT = ROOT / "studies" / "s2-hiql100-carl" / "leave-one-out.json"


def per_seed(study: str) -> tuple[dict, dict, tuple[str, str], float, int]:
    """A study's per-seed success (%) of arm A and arm B at their last shared step, its compare pair (A, B), the
    paper's effect A − B, and the step."""
    spec = load_spec(ROOT / "studies" / study / "spec.toml")
    a, b = spec.compare
    trials = find_trials([ROOT / "studies" / study / "trials"])
    step = max(set.intersection(*(set(t["evals"]) for t in trials)))
    values = {arm: {t["seed"]: value_of(t["evals"][step]) for t in trials if t["arm"] == arm} for arm in (a, b)}
    return values[a], values[b], (a, b), spec.paper[a][0] - spec.paper[b][0], step


def leave_one_out(study: str) -> dict:
    """The study's full paired difference and, per dropped seed, the 15- or 7-seed interval and its reading."""
    xa, xb, (a, b), effect, step = per_seed(study)
    full = paired_difference(xa, xb)
    rows = []
    for seed in sorted(set(xa) & set(xb)):
        d = paired_difference({s: v for s, v in xa.items() if s != seed}, {s: v for s, v in xb.items() if s != seed})
        rows.append({"dropped": seed, "difference": round(xa[seed] - xb[seed], 6), "mean": d["mean"],
                     "t_ci": d["t_ci"], "verdict": verdicts.read(d["t_ci"], effect, a, b)})
    full_verdict = verdicts.read(full["t_ci"], effect, a, b)
    return {"a": a, "b": b, "step": step, "paper_effect": effect, "seeds": full["seeds"],
            "differences": full["differences"], "mean": full["mean"], "t_ci": full["t_ci"], "verdict": full_verdict,
            "drop_one": rows,
            "verdict_changes_without": [r["dropped"] for r in rows if r["verdict"] != full_verdict],
            "verdict_kept_without": [r["dropped"] for r in rows if r["verdict"] == full_verdict]}


def main() -> int:
    """Compute both studies' leave-one-out, write the JSON, print one line per study."""
    out = {"what": "paired t interval (95 %) of A − B at the final step with each seed dropped in turn; "
                   "post hoc, decides nothing", "studies": {s: leave_one_out(s) for s in STUDIES}}
    pio.write_json_atomic(OUT, out)
    for name, r in out["studies"].items():
        print(f"{name}: {r['verdict']} {r['t_ci']}; changes without seeds {r['verdict_changes_without']}, "
              f"kept without {r['verdict_kept_without']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
