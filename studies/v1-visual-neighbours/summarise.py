"""V1's summary (preregistration.md, "Metric" and "Decision rule"): the per-seed `probe neighbours` reports of the
visual runs and of the state CARL runs, pooled over the seeds, read by rule.py.

    .venv/bin/python studies/v1-visual-neighbours/summarise.py [--root DIR] [--write]

Reads ``<root>/visual/seed<S>/neighbours.json`` (methods carl, the three ablations, random, oracle) and
``<root>/state/seed<S>/neighbours.json`` (carl, random, oracle on the state sample) for the pre-registered seeds;
root: ``neighbours/`` beside this file, where run.sh copies each search's report. Every report must hold the same
references (they depend on the qpos labels only, and the visual dataset's segments are the state sample's); a
report with other references stops the summary. Per difference A − B: the per-seed means D_s, the seed-level
paired t interval and the trajectory-clustered bootstrap of the seed-averaged per-reference difference (BCa,
9,999 resamples, rng 0), at 95 % and at the ablations' Bonferroni level. With
``--write``, v1.json and reading.txt are written beside this file.
"""

from __future__ import annotations

import argparse
import json
import runpy
from pathlib import Path
from types import SimpleNamespace

import numpy as np

HERE = Path(__file__).resolve().parent
RULE = SimpleNamespace(**runpy.run_path(str(HERE / "rule.py")))
VISUAL_METHODS = ("carl", *RULE.ABLATIONS, "random", "oracle")


def per_reference(report: dict, method: str) -> np.ndarray:
    """Per-reference agreement of ``method`` in one neighbours.json (NaN where undefined)."""
    a = report["methods"][method]["label_agreement"][RULE.LABEL]["per_reference"]
    return np.array([np.nan if v is None else v for v in a], np.float64)


def references(report: dict) -> tuple[list[int], list[int]]:
    """(reference dataset indices, their trajectories) of a report."""
    entry = report["methods"]["random"]["label_agreement"][RULE.LABEL]
    return entry["reference_indices"], entry["reference_trajectories"]


def load_reports(root: Path, kind: str) -> dict[int, dict]:
    """``{seed: neighbours.json}`` of the pre-registered seeds that have one under ``root/<kind>``."""
    out = {}
    for s in RULE.SEEDS:
        path = root / kind / f"seed{s}" / "neighbours.json"
        if path.exists():
            out[s] = json.loads(path.read_text())
    return out


def difference(a: list[np.ndarray], b: list[np.ndarray], clusters: np.ndarray) -> dict:
    """A − B: per-seed means, and at each level the seed-level t interval and the clustered bootstrap."""
    from probe.analysis.neighbours import stats as ns
    from probe.stats import intervals

    diffs = [x - y for x, y in zip(a, b)]
    out = {}
    for level, confidence in (("95", RULE.CONFIDENCE), ("ablation", RULE.ABLATION_CONFIDENCE)):
        pooled = ns.pooled_over_seeds(diffs, clusters, confidence=confidence)
        t = intervals.t_interval(pooled["per_seed"], confidence)
        out["per_seed"] = pooled["per_seed"]
        out["estimate"] = pooled["pooled"]["estimate"]
        out[level] = {"t": t["ci"], "pooled": [pooled["pooled"]["low"], pooled["pooled"]["high"]],
                      "confidence": confidence}
    return out


def summary(visual: dict[int, dict], state: dict[int, dict]) -> dict:
    """The pooled summary rule.study_verdicts reads (seeds: those with a visual report)."""
    from probe.stats import clustered

    seeds = sorted(visual)
    if not seeds:
        return {"seeds": []}
    refs, traj = references(visual[seeds[0]])
    for kind, reports in (("visual", visual), ("state", state)):
        for s, r in reports.items():
            if references(r)[0] != refs:
                raise SystemExit(f"{kind} seed {s}: other references than visual seed {seeds[0]}; the arms are not "
                                 "paired over the same segments")
    clusters = np.asarray(traj)
    arr = {m: [per_reference(visual[s], m) for s in seeds] for m in VISUAL_METHODS}
    out = {"seeds": seeds, "references": len(refs), "trajectories": len(set(traj)),
           "base_rate": visual[seeds[0]]["labels"]["base_rates"][RULE.LABEL], "step": RULE.STEP,
           "agreement": {}, "differences": {}}
    for m in VISUAL_METHODS:
        stack = np.vstack(arr[m])
        mean = np.where(np.isfinite(stack).all(axis=0), stack.mean(axis=0), np.nan)
        out["agreement"][m] = {"per_seed": [visual[s]["methods"][m]["label_agreement"][RULE.LABEL]["mean"]
                                            for s in seeds],
                               **clustered.cluster_mean(mean, clusters)}
    pairs = [("carl", "random"), ("oracle", "random")] + [("carl", m) for m in RULE.ABLATIONS] + \
        [(m, "random") for m in RULE.ABLATIONS]
    for a, b in pairs:
        out["differences"][f"{a}-{b}"] = difference(arr[a], arr[b], clusters)
    both = [s for s in seeds if s in state]
    if both == seeds:
        out["differences"]["visual-carl-state-carl"] = difference(
            arr["carl"], [per_reference(state[s], "carl") for s in seeds], clusters)
        out["state_agreement"] = {m: [state[s]["methods"][m]["label_agreement"][RULE.LABEL]["mean"] for s in seeds]
                                  for m in ("carl", "random")}
    return out


def _ci(ci) -> str:
    return "-" if ci is None or None in ci else f"[{ci[0]:+.3f}, {ci[1]:+.3f}]"


def reading(s: dict, verdicts: dict) -> list[str]:
    """The lines of reading.txt."""
    lines = [f"V1 at step {RULE.STEP:,} x {RULE.BATCH_SIZE}, seeds {s.get('seeds')}, {s.get('references')} "
             f"references in {s.get('trajectories')} trajectories, base rate {s.get('base_rate')}"]
    for m, e in s.get("agreement", {}).items():
        lines.append(f"  {m:20s} agreement {e['estimate']:.3f} [{e['low']:.3f}, {e['high']:.3f}]")
    f = verdicts["floor"]
    lines.append(f"floor: {f['reading']}; random q {[round(q, 3) for q in f['random_q'] if q is not None]}, "
                 f"oracle q {None if f['oracle_q'] is None else round(f['oracle_q'], 3)}; {f['u3_reading']}")
    for key, d in s.get("differences", {}).items():
        lo = d["ablation"] if key.startswith("carl-") and key[5:] in RULE.ABLATIONS else d["95"]
        seeds = [None if x is None else round(x, 4) for x in d["per_seed"]]
        lines.append(f"  {key}: {d['estimate']:+.3f}, t {_ci(lo['t'])}, trajectory bootstrap {_ci(lo['pooled'])} "
                     f"({lo['confidence']:.4f}); per seed {seeds}")
    if "interim" in verdicts:
        lines.append(verdicts["interim"])
    for key, v in verdicts.items():
        if key not in ("floor", "interim"):
            lines.append(f"verdict {key}: {v['verdict']}")
    return lines


def main() -> None:
    """Summarise, read, print; with --write, write v1.json and reading.txt beside this file."""
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--root", default=str(HERE / "neighbours"))
    p.add_argument("--write", action="store_true")
    args = p.parse_args()
    root = Path(args.root)
    s = summary(load_reports(root, "visual"), load_reports(root, "state"))
    verdicts = RULE.study_verdicts(s)
    lines = reading(s, verdicts)
    print("\n".join(lines))
    if args.write:
        from probe.core import io as pio

        pio.write_json_atomic(HERE / "v1.json", {"summary": s, "verdicts": verdicts})
        pio.write_bytes_atomic(HERE / "reading.txt", ("\n".join(lines) + "\n").encode())


if __name__ == "__main__":
    main()
