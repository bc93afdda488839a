"""N1 measurements (studies/n1-neighbours.md): `probe neighbours --reference backward-walk` on the
runs bench/n1_train.py made, per seed and setting, and the pre-registered seed summary.

    nice -n 10 .venv/bin/python bench/n1_neighbours.py [--root runs/n1] [--seeds 0,1,2]

Settings: ``val-best`` (each seed's validation-best step, from its budget run's metrics),
``budget`` (3,000 steps), ``drop-xy`` (CARL with drop_xy at its own validation-best step,
against its own random encoder, which drops (x, y) too) where those runs exist. Writes
``<root>/results/n1.json`` and each run's neighbours.json beside it, and prints markdown tables.
"""

from __future__ import annotations

import argparse
import json
import shutil
from pathlib import Path

import numpy as np

LABEL = "backward-walk"
METHODS = ["carl", "random", "oracle"]
DATASET = "humanoidmaze-medium-navigate-v0"


def val_best(budget_run: Path) -> tuple[int, float]:
    """(step, validation loss) of the lowest validation loss after step 0 in a run's metrics.jsonl."""
    rows = [json.loads(line) for line in (budget_run / "metrics.jsonl").read_text().splitlines() if line.strip()]
    vals = [(r["step"], r["val_loss"]) for r in rows if r.get("val_loss") is not None and r["step"] > 0]
    return min(vals, key=lambda sv: (sv[1], sv[0]))


def per_reference(report: dict, method: str) -> np.ndarray:
    """Per-reference agreement of a method in a neighbours.json (NaN where undefined)."""
    a = report["methods"][method]["label_agreement"][LABEL]["per_reference"]
    return np.array([np.nan if v is None else v for v in a], np.float64)


def run_setting(root: Path, setting: str, name: str, seeds: list[int], step_of) -> dict:
    """find_neighbours per seed on ``root/<name>/step<S>``; the reports by seed (missing runs skipped)."""
    from probe.neighbours import find_neighbours

    reports = {}
    for s in seeds:
        budget = root / name / "budget" / DATASET / "carl" / f"seed{s}"
        if not (budget / "metrics.jsonl").exists():
            print(f"{name} seed {s}: no run")
            continue
        step = step_of(budget)
        out = root / name / f"step{step}"
        if not (out / DATASET / "carl" / f"seed{s}" / "checkpoint.pt").exists():
            print(f"{name} seed {s}: no copy at step {step} (train it: bench/n1_train.py --stages {step})")
            continue
        r = find_neighbours(LABEL, methods=METHODS, top=30, bin_option="auto", references=None, seed=s, out=out,
                            video=False)
        keep = root / "results" / setting.replace(" ", "-") / f"seed{s}"
        keep.mkdir(parents=True, exist_ok=True)
        shutil.copy(r["json"], keep / "neighbours.json")
        r["report"]["n1_step"] = step
        reports[s] = r["report"]
        c = {f"{x['a']}-{x['b']}": x for x in r["report"]["comparisons"][LABEL]}
        print(f"{name} seed {s} step {step}: carl-random {c['carl-random']['difference']} {c['carl-random']['ci95']}")
    return reports


def budget_step(_run: Path) -> int:
    """The budget (3,000 steps)."""
    return 3000


def best_step(run: Path) -> int:
    """The validation-best step of a run."""
    return val_best(run)[0]


def summarise(reports: dict) -> dict:
    """The pre-registered seed summary of one setting: per method agreement, carl − random and
    oracle − random pooled over seeds, the verdict, and the gap fractions."""
    from probe import neighbour_stats as ns

    seeds = sorted(reports)
    first = reports[seeds[0]]
    clusters = np.array(first["methods"]["carl"]["label_agreement"][LABEL]["reference_trajectories"])
    for s in seeds:  # the same references in every seed (they depend on the labels only)
        assert reports[s]["methods"]["carl"]["label_agreement"][LABEL]["reference_indices"] == \
            first["methods"]["carl"]["label_agreement"][LABEL]["reference_indices"]
    arr = {m: [per_reference(reports[s], m) for s in seeds] for m in METHODS}
    # per reference, the mean over seeds (references defined in every seed)
    mean = {m: np.where(np.isfinite(np.vstack(arr[m])).all(axis=0), np.vstack(arr[m]).mean(axis=0), np.nan)
            for m in METHODS}
    out = dict(seeds=seeds, steps={s: reports[s]["n1_step"] for s in seeds}, references=int(len(clusters)),
               trajectories=int(len(set(clusters.tolist()))), base_rate=first["labels"]["base_rates"][LABEL])
    out["agreement"] = {m: dict(per_seed=[reports[s]["methods"][m]["label_agreement"][LABEL]["mean"] for s in seeds],
                                ci95_per_seed=[reports[s]["methods"][m]["label_agreement"][LABEL]["ci95"]
                                               for s in seeds],
                                excluded_per_seed=[reports[s]["methods"][m]["label_agreement"][LABEL]["excluded"]
                                                   for s in seeds],
                                pooled=ns.cluster_mean(mean[m], clusters))
                        for m in METHODS}
    diffs = {f"{a}-{b}": ns.pooled_over_seeds([x - y for x, y in zip(arr[a], arr[b])], clusters)
             for a, b in (("carl", "random"), ("oracle", "random"), ("oracle", "carl"))}
    out["differences"] = diffs
    head = diffs["carl-random"]
    out["verdict"] = ns.verdict(head["pooled"]["low"], head["pooled"]["high"], head["per_seed"])
    ceiling = diffs["oracle-random"]["pooled"]
    out["gap_fraction_carl"] = (ns.gap_fraction(mean["carl"], mean["random"], mean["oracle"], clusters)
                                if ceiling["low"] is not None and ceiling["low"] > 0 else
                                dict(note="no ceiling above random"))
    out["precision_at_k"] = {m: np.nanmean([reports[s]["methods"][m]["label_agreement"][LABEL]["precision_at_k"]
                                            for s in seeds], axis=0).round(4).tolist() for m in METHODS}
    return out


def paired_settings(a: dict, b: dict, method: str = "carl") -> dict | None:
    """``method`` of setting a − setting b, per reference averaged over the seeds both have."""
    from probe import neighbour_stats as ns

    seeds = sorted(set(a) & set(b))
    if not seeds:
        return None
    clusters = np.array(a[seeds[0]]["methods"][method]["label_agreement"][LABEL]["reference_trajectories"])
    return dict(seeds=seeds, **ns.pooled_over_seeds([per_reference(a[s], method) - per_reference(b[s], method)
                                                    for s in seeds], clusters))


def fmt(ci: dict) -> str:
    """``estimate [low, high]``."""
    if ci.get("estimate") is None:
        return "-"
    lo, hi = ci.get("low"), ci.get("high")
    return f"{ci['estimate']:+.3f} [{lo:+.3f}, {hi:+.3f}]" if lo is not None else f"{ci['estimate']:+.3f}"


def main() -> None:
    """Run the settings, summarise, write n1.json, print the tables."""
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--root", default="runs/n1")
    p.add_argument("--seeds", default="0,1,2")
    args = p.parse_args()
    root = Path(args.root)
    seeds = [int(s) for s in args.seeds.split(",")]
    results, reports = {}, {}
    for setting, name, step_of in (("val-best", "carl", best_step), ("budget", "carl", budget_step),
                                   ("drop-xy val-best", "carl-drop-xy", best_step)):
        reports[setting] = run_setting(root, setting, name, seeds, step_of)
        if reports[setting]:
            results[setting] = summarise(reports[setting])
            if setting != "val-best":  # secondary settings carry no verdict of their own (pre-registration)
                results[setting]["verdict"] = f"(secondary; rule would read: {results[setting]['verdict']})"
    results["budget - val-best (carl)"] = paired_settings(reports["budget"], reports["val-best"])
    results["drop-xy - plain (carl, val-best)"] = paired_settings(reports["drop-xy val-best"], reports["val-best"])
    (root / "results").mkdir(parents=True, exist_ok=True)
    (root / "results" / "n1.json").write_text(json.dumps(results, indent=2, default=float) + "\n")
    print("\n| setting | seeds (steps) | refs (traj.) | carl | random | oracle | carl − random [95 % CI] | "
          "per seed | verdict | gap closed |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for setting, r in results.items():
        if not r or "agreement" not in r:
            continue
        ag = {m: r["agreement"][m]["pooled"] for m in METHODS}
        d = r["differences"]["carl-random"]
        g = r["gap_fraction_carl"]
        print(f"| {setting} | {','.join(map(str, r['seeds']))} ({','.join(str(v) for v in r['steps'].values())}) | "
              f"{r['references']} ({r['trajectories']}) | {fmt(ag['carl'])} | {fmt(ag['random'])} | "
              f"{fmt(ag['oracle'])} | {fmt(d['pooled'])} | {', '.join(f'{v:+.3f}' for v in d['per_seed'])} | "
              f"{r['verdict']} | {fmt(g) if 'estimate' in g else g['note']} |")
    for key in ("budget - val-best (carl)", "drop-xy - plain (carl, val-best)"):
        if results.get(key):
            print(f"\n{key}: {fmt(results[key]['pooled'])} over seeds {results[key]['seeds']}, per seed "
                  f"{results[key]['per_seed']}")


if __name__ == "__main__":
    main()
