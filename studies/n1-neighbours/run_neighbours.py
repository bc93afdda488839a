"""N1 measurements (studies/n1-neighbours.md): `probe neighbours --reference backward-walk` on the
runs studies/n1-neighbours/train.py made, per seed and setting, and the pre-registered seed summary.

    nice -n 10 .venv/bin/python studies/n1-neighbours/run_neighbours.py [--root runs/n1] [--seeds 0,1,2]
        [--settings a,b]

Settings: ``val-best`` (each seed's validation-best step, from its budget run's metrics),
``budget`` (3,000 steps), ``drop-xy`` (CARL with drop_xy at its own validation-best step,
against its own random encoder, which drops (x, y) too), ``ablations`` (CARL and the three
ablations, each at its own validation-best step, in one search per seed: secondary 4), and
``data-size`` (CARL seed 0 on the first 10 and 20 trajectories, ``carl-first10`` and
``carl-first20`` runs, at their validation-best step: secondary 5), where those runs exist.
Each search is :func:`probe.analysis.neighbours.find.find_neighbours` given the map of its
runs (``{method: the stage copy at that method's step}``), writing into
``<root>/results/<setting>/seed<S>``. Merges into ``<root>/results/n1.json`` (one entry per
setting, with the verdict of the study's rule, rule.py beside this file) and prints markdown
tables.
"""

from __future__ import annotations

import argparse
import json
import runpy
from pathlib import Path
from types import SimpleNamespace

import numpy as np

LABEL = "backward-walk"
METHODS = ["carl", "random", "oracle"]
ABLATIONS = ["single-action-carl", "multi-action-idm", "single-action-idm"]
DATASET = "humanoidmaze-medium-navigate-v0"
SETTINGS = ("val-best", "budget", "drop-xy", "ablations", "data-size")
SIZES = (10, 20)
HERE = Path(__file__).resolve().parent


def load_rule() -> SimpleNamespace:
    """This study's ``rule.py``, run from its path (the study folders are not packages): its names as attributes,
    as the studies' readers load theirs."""
    return SimpleNamespace(**runpy.run_path(str(HERE / "rule.py")))


def val_best(budget_run: Path) -> tuple[int, float]:
    """(step, validation loss) of the lowest validation loss after step 0 in a run's metrics
    (:func:`probe.training.runs.read_metrics`)."""
    from probe.training.runs import read_metrics

    rows = read_metrics(budget_run / "metrics.jsonl", 1 << 62)
    vals = [(r["step"], r["val_loss"]) for r in rows if r.get("val_loss") is not None and r["step"] > 0]
    return min(vals, key=lambda sv: (sv[1], sv[0]))


def budget_run(root: Path, name: str, method: str, seed: int, dataset: str = DATASET) -> Path:
    """The budget run of ``method`` under ``root/<name>/budget`` (train.py's layout)."""
    from probe.training.runs import run_dir

    return run_dir(root / name / "budget", dataset, method, seed)


def stage_copy(root: Path, name: str, method: str, seed: int, step: int, dataset: str = DATASET) -> Path:
    """train.py's copy of a run at ``step``: ``root/<name>/step<S>/<dataset>/<method>/seed<S>``."""
    from probe.training.runs import run_dir

    return run_dir(root / name / f"step{step}", dataset, method, seed)


def per_reference(report: dict, method: str) -> np.ndarray:
    """Per-reference agreement of a method in a neighbours.json (NaN where undefined)."""
    a = report["methods"][method]["label_agreement"][LABEL]["per_reference"]
    return np.array([np.nan if v is None else v for v in a], np.float64)


def run_setting(root: Path, setting: str, name: str, seeds: list[int], step_of) -> dict:
    """find_neighbours per seed on CARL's stage copy at ``step_of(budget run)``; the reports by
    seed (missing runs skipped)."""
    reports = {}
    for s in seeds:
        budget = budget_run(root, name, "carl", s)
        if not (budget / "metrics.jsonl").exists():
            print(f"{name} seed {s}: no run")
            continue
        step = step_of(budget)
        copy = stage_copy(root, name, "carl", s, step)
        if not (copy / "checkpoint.pt").exists():
            print(f"{name} seed {s}: no copy at step {step} (train it: studies/n1-neighbours/train.py --stages {step})")
            continue
        reports[s] = search(root, setting, s, METHODS, {"carl": copy}, {"carl": step})
    return reports


def search(root: Path, setting: str, seed: int, methods: list[str], runs: dict[str, Path], steps: dict,
           dataset: Path | None = None) -> dict:
    """One ``probe neighbours`` search (find_neighbours) over ``methods``, the trained ones from
    ``runs``; writes into ``root/results/<setting>/seed<S>`` and returns the report, ``n1_steps``
    added."""
    from probe.analysis.neighbours.find import find_neighbours
    from probe.analysis.neighbours.options import NeighbourOptions

    r = find_neighbours(NeighbourOptions(LABEL, dataset=dataset, methods=methods, top=30, bin_option="auto",
                                         references=None, seed=seed, out=root, runs=runs, video=False,
                                         dest=root / "results" / setting.replace(" ", "-") / f"seed{seed}"))
    r["report"]["n1_step"] = steps.get("carl")
    r["report"]["n1_steps"] = steps
    c = {f"{x['a']}-{x['b']}": x for x in r["report"]["comparisons"][LABEL]}
    print(f"{setting} seed {seed} steps {steps}: carl-random {c['carl-random']['difference']} "
          f"{c['carl-random']['ci95']}", flush=True)
    return r["report"]


def run_ablations(root: Path, seeds: list[int]) -> dict:
    """Secondary 4: CARL and each ablation at its own validation-best step, one search per seed
    over the map of their stage copies; seeds missing any method are skipped."""
    methods = ["carl", *ABLATIONS]
    reports = {}
    for s in seeds:
        budgets = {m: budget_run(root, m, m, s) for m in methods}
        missing = [m for m, b in budgets.items() if not (b / "metrics.jsonl").exists()]
        if missing:
            print(f"ablations seed {s}: no run of {', '.join(missing)}")
            continue
        steps = {m: best_step(b) for m, b in budgets.items()}
        runs = {m: stage_copy(root, m, m, s, step) for m, step in steps.items()}
        for m, copy in runs.items():
            if not (copy / "checkpoint.pt").exists():
                raise SystemExit(f"{m} seed {s}: no copy at step {steps[m]} "
                                 f"(train it: studies/n1-neighbours/train.py --stages {steps[m]})")
        reports[s] = search(root, "ablations", s, [*methods, "random", "oracle"], runs, steps)
    return reports


def run_data_size(root: Path, sizes=SIZES, seed: int = 0) -> dict:
    """Secondary 5: CARL seed 0 trained on the first N trajectories (``root/carl-first<N>``), at its
    validation-best step, searched on that same sub-sample; the reports by N."""
    from probe.data import datasets

    reports = {}
    for n in sizes:
        name = f"{DATASET}-first{n}"
        budget = budget_run(root, f"carl-first{n}", "carl", seed, name)
        if not (budget / "metrics.jsonl").exists():
            print(f"data size {n}: no run ({budget})")
            continue
        path = Path(json.loads((budget / "config.json").read_text())["dataset_path"])
        if not path.exists():
            path = datasets.data_dir() / f"{name}.npz"
        step = best_step(budget)
        runs = {"carl": stage_copy(root, f"carl-first{n}", "carl", seed, step, name)}
        reports[n] = search(root, f"data-size first{n}", seed, METHODS, runs, {"carl": step}, dataset=path)
    return reports


def budget_step(_run: Path) -> int:
    """The budget (3,000 steps)."""
    return 3000


def best_step(run: Path) -> int:
    """The validation-best step of a run."""
    return val_best(run)[0]


def summarise(reports: dict, methods: list[str] = METHODS) -> dict:
    """The pre-registered seed summary of one setting: per method agreement, carl − random,
    oracle − random, and carl − / − random of every other trained method, pooled over seeds, the
    verdict of the study's rule (rule.py), and each trained method's gap fraction."""
    from probe.analysis.neighbours import stats as ns
    from probe.stats import clustered

    seeds = sorted(reports)
    first = reports[seeds[0]]
    clusters = np.array(first["methods"]["carl"]["label_agreement"][LABEL]["reference_trajectories"])
    for s in seeds:  # the same references in every seed (they depend on the labels only)
        assert reports[s]["methods"]["carl"]["label_agreement"][LABEL]["reference_indices"] == \
            first["methods"]["carl"]["label_agreement"][LABEL]["reference_indices"]
    arr = {m: [per_reference(reports[s], m) for s in seeds] for m in methods}
    # per reference, the mean over seeds (references defined in every seed)
    mean = {m: np.where(np.isfinite(np.vstack(arr[m])).all(axis=0), np.vstack(arr[m]).mean(axis=0), np.nan)
            for m in methods}
    out = dict(seeds=seeds, steps={s: reports[s]["n1_step"] for s in seeds},
               steps_by_method={s: reports[s].get("n1_steps", {"carl": reports[s]["n1_step"]}) for s in seeds},
               references=int(len(clusters)), trajectories=int(len(set(clusters.tolist()))),
               base_rate=first["labels"]["base_rates"][LABEL])
    out["agreement"] = {m: dict(per_seed=[reports[s]["methods"][m]["label_agreement"][LABEL]["mean"] for s in seeds],
                                ci95_per_seed=[reports[s]["methods"][m]["label_agreement"][LABEL]["ci95"]
                                               for s in seeds],
                                excluded_per_seed=[reports[s]["methods"][m]["label_agreement"][LABEL]["excluded"]
                                                   for s in seeds],
                                pooled=clustered.cluster_mean(mean[m], clusters))
                        for m in methods}
    trained = [m for m in methods if m not in ("random", "oracle")]
    pairs = [("carl", "random"), ("oracle", "random"), ("oracle", "carl")]
    pairs += [("carl", m) for m in trained if m != "carl"] + [(m, "random") for m in trained if m != "carl"]
    diffs = {f"{a}-{b}": ns.pooled_over_seeds([x - y for x, y in zip(arr[a], arr[b])], clusters) for a, b in pairs}
    out["differences"] = diffs
    head = diffs["carl-random"]
    out["verdict"] = load_rule().verdict(head["pooled"]["low"], head["pooled"]["high"], head["per_seed"])
    ceiling = diffs["oracle-random"]["pooled"]
    has_ceiling = ceiling["low"] is not None and ceiling["low"] > 0
    out["gap_fraction"] = {m: (clustered.gap_fraction(mean[m], mean["random"], mean["oracle"], clusters) if has_ceiling
                               else dict(note="no ceiling above random")) for m in trained}
    out["gap_fraction_carl"] = out["gap_fraction"]["carl"]
    out["precision_at_k"] = {m: np.nanmean([reports[s]["methods"][m]["label_agreement"][LABEL]["precision_at_k"]
                                            for s in seeds], axis=0).round(4).tolist() for m in methods}
    return out


def paired_settings(a: dict, b: dict, method: str = "carl") -> dict | None:
    """``method`` of setting a − setting b, per reference averaged over the seeds both have."""
    from probe.analysis.neighbours import stats as ns

    seeds = sorted(set(a) & set(b))
    if not seeds:
        return None
    clusters = np.array(a[seeds[0]]["methods"][method]["label_agreement"][LABEL]["reference_trajectories"])
    return dict(seeds=seeds, **ns.pooled_over_seeds([per_reference(a[s], method) - per_reference(b[s], method)
                                                    for s in seeds], clusters))


def fmt(ci: dict) -> str:
    """``estimate [low, high]`` (probe.analysis.neighbours.stats.interval_text)."""
    from probe.analysis.neighbours.stats import interval_text

    return interval_text(ci)


def main() -> None:
    """Run the settings, summarise, merge into n1.json, print the tables."""
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--root", default="runs/n1")
    p.add_argument("--seeds", default="0,1,2")
    p.add_argument("--settings", default=",".join(SETTINGS), help=f"comma-separated, of {', '.join(SETTINGS)}")
    args = p.parse_args()
    root = Path(args.root)
    seeds = [int(s) for s in args.seeds.split(",")]
    chosen = args.settings.split(",")
    unknown = sorted(set(chosen) - set(SETTINGS))
    if unknown:
        raise SystemExit(f"unknown setting(s) {', '.join(unknown)} (known: {', '.join(SETTINGS)})")
    path = root / "results" / "n1.json"
    results = json.loads(path.read_text()) if path.exists() else {}
    reports = {}
    for setting, name, step_of in (("val-best", "carl", best_step), ("budget", "carl", budget_step),
                                   ("drop-xy val-best", "carl-drop-xy", best_step)):
        if setting.split(" ")[0] not in chosen:
            continue
        reports[setting] = run_setting(root, setting, name, seeds, step_of)
        if reports[setting]:
            results[setting] = summarise(reports[setting])
            if setting != "val-best":  # secondary settings carry no verdict of their own (pre-registration)
                results[setting]["verdict"] = f"(secondary; rule would read: {results[setting]['verdict']})"
    if "val-best" in reports and "budget" in reports:
        results["budget - val-best (carl)"] = paired_settings(reports["budget"], reports["val-best"])
    if "val-best" in reports and "drop-xy val-best" in reports:
        results["drop-xy - plain (carl, val-best)"] = paired_settings(reports["drop-xy val-best"], reports["val-best"])
    if "ablations" in chosen:
        abl = run_ablations(root, seeds)
        if abl:
            results["ablations val-best"] = summarise(abl, ["carl", *ABLATIONS, "random", "oracle"])
            results["ablations val-best"]["verdict"] = \
                f"(secondary; rule would read: {results['ablations val-best']['verdict']})"
    if "data-size" in chosen:
        for n, report in run_data_size(root).items():
            key = f"data-size first{n}"
            results[key] = summarise({0: report})
            results[key]["verdict"] = f"(secondary; rule would read: {results[key]['verdict']})"
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(results, indent=2, default=float) + "\n")
    tmp.replace(path)
    print_tables(results)


def print_tables(results: dict) -> None:
    """Markdown: one row per setting and trained method (agreement, − random, carl − it, gap closed)."""
    print("\n| setting | method | seeds (steps) | refs (traj.) | agreement | random | oracle | − random [95 % CI] | "
          "per seed | carl − method [95 % CI] | gap closed |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for setting, r in results.items():
        if not r or "agreement" not in r:
            continue
        ag = {m: v["pooled"] for m, v in r["agreement"].items()}
        for m in (x for x in r["agreement"] if x not in ("random", "oracle")):
            d = r["differences"][f"{m}-random"]
            vs = r["differences"].get(f"carl-{m}")
            g = r.get("gap_fraction", {"carl": r["gap_fraction_carl"]}).get(m, {})
            steps = ",".join(str(v.get(m)) for v in r.get("steps_by_method", {}).values()) or \
                ",".join(str(v) for v in r["steps"].values())
            print(f"| {setting} | {m} | {','.join(map(str, r['seeds']))} ({steps}) | {r['references']} "
                  f"({r['trajectories']}) | {fmt(ag[m])} | {fmt(ag['random'])} | {fmt(ag['oracle'])} | "
                  f"{fmt(d['pooled'])} | {', '.join(f'{v:+.3f}' for v in d['per_seed'])} | "
                  f"{fmt(vs['pooled']) if vs else '-'} | {fmt(g) if 'estimate' in g else g.get('note', '-')} |")
    for key in ("budget - val-best (carl)", "drop-xy - plain (carl, val-best)"):
        if results.get(key):
            print(f"\n{key}: {fmt(results[key]['pooled'])} over seeds {results[key]['seeds']}, per seed "
                  f"{results[key]['per_seed']}")
    for setting, r in results.items():
        if r and "verdict" in r:
            print(f"{setting}: {r['verdict']}")


if __name__ == "__main__":
    main()
