"""What ``probe umap`` writes: the ``metrics.json`` record, ``umap.png`` and ``umap.rrd``, and the embeddings in
TensorBoard projector format."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from probe.analysis import projector
from probe.analysis.umap import metrics as probe_metrics
from probe.analysis.umap import probe_sets
from probe.analysis.umap import seeds as umap_seeds
from probe.analysis.umap.captions import ABBREVIATIONS, READING, SATURATED, figure_title, seeds_note
from probe.analysis.umap.models import dataset_steps
from probe.analysis.umap.options import UmapOptions
from probe.data import datasets
from probe.stats.intervals import CONFIDENCE
from viz.figures import umap_figure
from viz.rerun_umap import write_umap_recording

CONFIG_KEYS = ("k", "temperature", "batch_size", "steps", "interior", "seed", "lr")  # of each run, into metrics.json


def report(ref: datasets.DatasetRef, options: UmapOptions, models: dict[str, tuple], chosen: dict[str, Path],
           warnings: list[str], result: dict, k: int) -> dict:
    """The ``metrics.json`` record of a study: dataset, rules, probe sets, per-method config and
    metrics, and the metrics saturated for every method (:func:`saturated_metrics`)."""
    record = {
        "dataset": {"name": ref.name, "path": str(ref.train_path), "source": ref.source, "steps": dataset_steps(ref)},
        "runs_dir": str(options.out), "k": k, "seed": options.seed, "per_direction_requested": options.per_direction,
        "positions": result["positions"],  # where the (x, y) of the directions were read
        "rules": {**probe_sets.rules(result["positions"]), **probe_metrics.rules()},
        "probes": {name: {"n": len(p), **p.info} for name, p in result["probes"].items()},
        "methods": {},
        "warnings": warnings,
    }
    for method, (enc, cfg) in models.items():
        record["methods"][method] = {
            "run_dir": str(chosen[method]) if method in chosen else None, "step": cfg.get("step"),
            "config": {key: cfg.get(key) for key in CONFIG_KEYS},
            "probes": {name: result["panels"][(name, method)]["metrics"] for name in result["probes"]}}
        if enc.external:
            record["methods"][method]["encoder"] = dict(enc.provenance, out_dim=enc.out_dim)
    record["saturated"] = {"threshold": SATURATED, "metrics": saturated_metrics(result["panels"])}
    return record


def add_seeds(record: dict, per_seed: dict[int, tuple[dict, dict]], result: dict, options: UmapOptions,
              reference: str | None, stats: dict) -> None:
    """Complete :func:`report`'s ``record`` with the seeds: the rules over seeds, per method its run of every
    training seed and every cell's metrics, and the mean ± sd and paired differences
    (:func:`probe.analysis.umap.study.seed_summary`'s ``stats``)."""
    seed = options.seed
    record["seeds"] = {"run_seeds": sorted(per_seed), "umap_seeds": list(range(seed, seed + options.umap_seeds)),
                       "reference": reference, **seed_rules()}
    for m, entry in record["methods"].items():
        entry["runs"] = {str(s): {"run_dir": str(per_seed[s][1][m]) if m in per_seed[s][1] else None,
                                  "step": per_seed[s][0][m].config.get("step")}
                         for s in sorted(per_seed) if m in per_seed[s][0]}
        entry["cells"] = {p: {str(s): {str(u): v for u, v in by_u.items()}
                              for s, by_u in result["cells"][(p, m)].items()} for p in result["probes"]}
    record["summary"], record["paired"] = stats["summary"], stats["paired"]


def saturated_metrics(panels: dict) -> dict[str, list[str]]:
    """Per probe, the metrics at or above :data:`SATURATED` for every method drawn (random
    included): they cannot order the methods."""
    out: dict[str, list[str]] = {}
    for probe in dict.fromkeys(p for p, _m in panels):
        rows = [v["metrics"] for (p, _m), v in panels.items() if p == probe]
        out[probe] = [key for key in probe_metrics.METRICS
                      if rows and all(r.get(key) is not None and r[key] >= SATURATED for r in rows)]
    return out


def write_figures(dest: Path, ref: datasets.DatasetRef, models: dict[str, tuple], result: dict,
                  k: int) -> tuple[Path, Path]:
    """``umap.png`` (a panel per method and probe) and ``umap.rrd`` (the same points) in ``dest``."""
    methods, which = list(models), list(result["probes"])
    png, rrd = dest / "umap.png", dest / "umap.rrd"
    title = figure_title(ref, models, k, dataset_steps(ref))
    saturated = saturated_metrics(result["panels"])
    sat_note = "; ".join(f"{p}: {', '.join(v)} saturated for every method, random included"
                         for p, v in saturated.items() if v)
    caption = READING + ".\n" + ABBREVIATIONS + (f". {sat_note}" if sat_note else "")
    if result.get("cells"):
        run_seeds = sorted({s for by_seed in result["cells"].values() for s in by_seed})
        u_seeds = sorted({u for by_seed in result["cells"].values() for c in by_seed.values() for u in c})
        caption += (f". Drawn: each method's lowest training seed, UMAP seed {u_seeds[0]}; metrics.json holds every "
                    f"cell; {seeds_note(len(run_seeds), len(u_seeds))}")
    umap_figure(result["panels"], methods, which, png, probe_sets.DIRECTIONS, probe_sets.DIRECTION_COLORS,
                suptitle=title, caption=caption, primary=umap_seeds.STUDY_PRIMARY, saturated=SATURATED)
    write_umap_recording(rrd, result["panels"], methods, which, probe_sets.DIRECTIONS, probe_sets.DIRECTION_COLORS, png,
                         title=title, caption=caption, primary=umap_seeds.STUDY_PRIMARY)
    return png, rrd


def write_projector(dest: str | Path, models: dict, result: dict, seed: int = 0) -> dict:
    """The drawn cell's embeddings of every method (both probe sets, in the inputs file's row order) with their
    probe, direction and segment, in TensorBoard projector format (:func:`probe.analysis.projector.write_projector`)."""
    which = list(result["probes"])
    tensors = {m: np.concatenate([result["panels"][(p, m)]["emb"] for p in which]) for m in models}
    sets = result["probes"]
    metadata = {"probe": [p for p in which for _ in range(len(sets[p]))],
                "direction": [probe_sets.DIRECTIONS[int(d)] for p in which for d in sets[p].labels],
                "segment": [int(i) for p in which for i in sets[p].start_index]}
    return projector.write_projector(dest, tensors, metadata, seed=seed)


def seed_rules() -> dict:
    """The aggregation rules over seeds (pre-registered, ``studies/u1-umap-seeds/preregistration.md``)."""
    return {"aggregation": "per (method, probe, training seed) the mean over UMAP seeds; mean and sd (ddof 1) over "
                           "training seeds of those; sd_cells over every cell",
            "paired": f"reference minus method per training seed, two-sided {CONFIDENCE:.0%} Student t "
                      "interval (scipy.stats.t, n - 1 df)",
            "verdict": "reference better: lower bound > 0; other better: upper bound < 0; else not shown",
            "study_primary": umap_seeds.STUDY_PRIMARY,
            "random_encoder": "seeded by the training seed"}
