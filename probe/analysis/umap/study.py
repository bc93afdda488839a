"""The paper's cluster figure (Q3) as a library: probe sets, embeddings, UMAPs, metrics, outputs.

:func:`run_umap` is the one entry point (``probe umap`` calls it): it builds the
cardinal-direction probe sets (:mod:`probe.analysis.umap.probe_sets`), embeds them with φ of every
trained method found under ``out`` plus the random encoder, fits a 2-D UMAP per method and
probe, scores them (:mod:`probe.analysis.umap.metrics`) and writes ``umap.png``, ``umap.rrd`` and
``metrics.json`` into ``<out>/<dataset>/umap/`` (or ``dest``). The steps it is made of
(:func:`load_models`, :func:`resolve_k`, :func:`build_probe_sets`, :func:`study`,
:func:`report`) are public, for notebooks.

Seeds (``studies/u1-umap-seeds/preregistration.md``): every training seed found (or the
ones asked for) is embedded, each with ``umap_seeds`` UMAP/k-means seeds; metrics.json holds every
cell, the mean ± sd per method (:mod:`probe.analysis.umap.seeds`) and the paired difference to the
reference method with its 95 % t interval. The figures show one cell: each method's lowest
training seed and the first UMAP seed. Study U1's verdict is not computed here: its rule is
``studies/u1-umap-seeds/rule.py``, and ``studies/u1-umap-seeds/read.py`` reads metrics.json by it.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Callable

from models import TRAINED_METHODS
from probe.analysis.umap import metrics as probe_metrics
from probe.analysis.umap import probe_sets
from probe.core import io as pio
from probe.core.errors import ProbeError
from probe.data import datasets
from probe.envs.maze import Maze

MAZE_FAMILIES = ("pointmaze", "antmaze")  # observations start with (x, y)
CONFIG_KEYS = ("k", "temperature", "batch_size", "steps", "interior", "seed", "lr")  # of each run, into metrics.json
SATURATED = 0.99  # a metric at or above this leaves no room to separate methods
ABBREVIATIONS = ("ARI: k-means (4 clusters) on φ/‖φ‖ scored against the direction by adjusted Rand index, "
                 "study U1's primary metric (*); HDB ARI: HDBSCAN clusters in the UMAP plane, the same score; "
                 "sil emb: silhouette of the directions in embedding space (cosine); "
                 "umap: silhouette in the 2-D UMAP plane; chance: ARI and silhouette 0. "
                 "Not drawn, in metrics.json: kNN (leave-one-out 10-NN direction vote) and far (the same vote among "
                 f"starts at least one maze cell away), which saturate; (sat) >= {SATURATED}, at ceiling")


def train_command(method: str, cfg: dict | None, out: str | Path, env: str = "pointmaze",
                  dataset: str | Path | None = None) -> str:
    """The command that creates a missing run (train-ablations, or probe train for an agent),
    with the training options of ``cfg`` (a run it should match) when given."""
    from probe.config import defaults as config

    data = f"--dataset {dataset}" if dataset else f"--env {env}"
    if method in config.AGENTS:
        return f"probe train {data} --agent {method} --out {out}"
    extra = ""
    if cfg and not cfg.get("agent"):
        extra = (f" --k {cfg['k']} --steps {cfg['steps']} --batch-size {cfg['batch_size']}"
                 f" --temperature {cfg['temperature']}")
        if not cfg.get("interior", True):
            extra += " --surface"
        extra += f" --seeds {cfg['seed']}"
    return f"probe train-ablations {data} --methods {method}{extra} --out {out}"


def select_runs(runs: dict[str, list[Path]], methods: list[str], run_seed: int | None) -> dict[str, Path]:
    """One run directory per method: the one of ``run_seed`` (``seed<S>``), else the lowest seed."""
    chosen = {}
    for method in methods:
        dirs = runs.get(method, [])
        if not dirs:
            continue
        if run_seed is not None:
            match = [d for d in dirs if d.name == f"seed{run_seed}"]
            if match:
                chosen[method] = match[0]
            continue
        chosen[method] = sorted(dirs, key=lambda d: int(d.name.removeprefix("seed")) if d.name[4:].isdigit()
                                else 1 << 30)[0]
    return chosen


def default_methods(runs: dict[str, list[Path]]) -> list[str]:
    """The four trained methods, any other method found among ``runs``, and random."""
    return list(TRAINED_METHODS) + sorted(m for m in runs if m not in TRAINED_METHODS and m != "random") + ["random"]


def check_methods(methods: list[str] | None, runs: dict[str, list[Path]]) -> None:
    """ProbeError for a method that is neither known (the trained methods, random, the agents)
    nor found among ``runs``, or listed twice: checked before anything is loaded or written."""
    from models import METHODS
    from probe.config import defaults as config

    if not methods:
        return
    known = list(METHODS) + list(config.AGENTS) + sorted(m for m in runs if m not in METHODS)
    unknown = [m for m in methods if m not in known]
    if unknown:
        raise ProbeError(f"unknown method {unknown[0]!r}: choose from {', '.join(known)}")
    if len(set(methods)) != len(methods):
        raise ProbeError(f"--methods lists a method twice: {','.join(methods)}")


def dataset_steps(ref: datasets.DatasetRef) -> int:
    """Transitions (steps) in the train file of ``ref`` (reads only its ``terminals``)."""
    import numpy as np

    with np.load(ref.train_path) as raw:
        return int(len(raw["terminals"]))


def load_models(ref: datasets.DatasetRef, out: str | Path, methods: list[str] | None = None,
                run_seed: int | None = None, seed: int = 0, env: str = "pointmaze",
                dataset: str | Path | None = None, encoders: list | None = None
                ) -> tuple[dict[str, tuple], dict[str, Path], list[str]]:
    """Trained methods (and the random encoder) to embed with, as ``{method: encoder}``
    (:class:`probe.analysis.encoders.base.Encoder`, which unpacks as ``(encoder, cfg)``), then the
    external ``encoders`` (``--encoder``, loaded by the caller); the run directory of each trained
    one; warnings for missing runs and foreign datasets.

    Encoder runs (train-ablations) and agent runs (probe train, embedding with the agent's
    subgoal representation φ) both load through :func:`probe.training.runs.load_method`
    (:class:`probe.analysis.encoders.run_dir.RunEncoder`). The random encoder copies the
    architecture of the first encoder run (:func:`probe.analysis.embed.random_config`);
    ``env``/``dataset`` only word the training hints.
    """
    from probe.analysis.embed import random_config
    from probe.analysis.encoders.random_init import RandomEncoder
    from probe.analysis.encoders.run_dir import RunEncoder
    from probe.training.runs import find_runs

    root = Path(out) / ref.name
    runs = find_runs(Path(out), ref.name)
    check_methods(methods, runs)
    if not runs and encoders:
        return external_only(ref, root, methods, seed, encoders)
    if not runs:
        raise ProbeError(f"no trained runs for {ref.name} under {root}; train them first with "
                         f"`{train_command(','.join(TRAINED_METHODS), None, out, env, dataset)}`")
    methods = list(methods) if methods else default_methods(runs)
    chosen = select_runs(runs, [m for m in methods if m != "random"], run_seed)
    models = {m: RunEncoder(chosen[m], m) for m in methods if m != "random" and m in chosen}
    if not models:
        seed_note = f" with seed {run_seed}" if run_seed is not None else ""
        named = ", ".join(m for m in methods if m != "random") or "any trained method"
        raise ProbeError(f"no runs{seed_note} of {named} "
                         f"under {root} (found: {', '.join(sorted(runs))})")
    encoder_cfgs = [cfg for _m, cfg in models.values() if not cfg.get("agent")]
    ref_cfg = encoder_cfgs[0] if encoder_cfgs else next(iter(models.values()))[1]
    warnings = [f"no run of {m} under {root}; create it with `{train_command(m, ref_cfg, out, env, dataset)}`"
                for m in methods if m != "random" and m not in chosen]
    sha = pio.sha256_file(ref.train_path)
    warnings += [f"{m} was trained on another {ref.name} file (sha256 {str(cfg.get('dataset_sha256'))[:12]}...)"
                 for m, (_x, cfg) in models.items() if cfg.get("dataset_sha256") not in (None, sha)]
    if "random" in methods:
        models["random"] = RandomEncoder(random_config(family_config(ref), ref_cfg), ref_cfg["obs_dim"],
                                         ref_cfg["action_dim"], seed)
    ordered = {m: models[m] for m in methods if m in models}
    for enc in encoders or []:
        enc.check_width(ref_cfg["obs_dim"], ref.name)
        ordered[enc.name] = enc
    return ordered, chosen, warnings


def family_config(ref: datasets.DatasetRef) -> dict:
    """The default training config of the dataset's env family ({} for a family probe has no defaults for)."""
    from probe.config import defaults as config

    family = datasets.env_family(ref.name)
    return config.config_for(family) if family in config.FAMILIES else {}


def external_only(ref: datasets.DatasetRef, root: Path, methods: list[str] | None, seed: int,
                  encoders: list) -> tuple[dict[str, tuple], dict[str, Path], list[str]]:
    """:func:`load_models` without any trained run: the ``--encoder`` encoders beside the random encoder of the env
    family's default config (its k is the probe horizon unless ``--k`` is given); a method that needs a trained run
    is a ProbeError."""
    from probe.analysis.encoders.random_init import RandomEncoder

    methods = list(methods) if methods else ["random"]
    trained = [m for m in methods if m != "random"]
    if trained:
        raise ProbeError(f"no trained runs for {ref.name} under {root}, so {', '.join(trained)} cannot be probed; "
                         f"list only random in --methods to probe the --encoder encoders alone")
    family = datasets.env_family(ref.name)
    family_cfg = family_config(ref)
    headers = datasets.npz_headers(ref.train_path)
    obs_dim, action_dim = int(headers["observations"][0][1]), int(headers["actions"][0][1])
    for enc in encoders:
        enc.check_width(obs_dim, ref.name)
    models = {"random": RandomEncoder(dict(family_cfg), obs_dim, action_dim, seed)} if "random" in methods else {}
    models.update({enc.name: enc for enc in encoders})
    note = (f"no trained runs for {ref.name} under {root}: probing the --encoder encoders"
            + (" and random" if "random" in models else "") + f" with the {family} defaults (k {family_cfg.get('k')})")
    return models, {}, [note]


def resolve_k(models: dict[str, tuple], k: int | None = None) -> int:
    """The probe horizon: ``k`` when given, else the k the trained runs agree on (without any trained run, the random
    encoder's: the env family's default, :func:`external_only`)."""
    if k is not None:
        if k < 1:
            raise ProbeError(f"--k must be at least 1, got {k}")
        return k
    ks = {m: cfg["k"] for m, (_x, cfg) in models.items() if m != "random" and cfg.get("k") is not None}
    random_k = [cfg.get("k") for m, (_x, cfg) in models.items() if m == "random"]
    if not ks and random_k and random_k[0] is not None:
        return int(random_k[0])
    if not ks:
        raise ProbeError("the runs record no k; pass --k")
    if len(set(ks.values())) > 1:
        raise ProbeError(f"the runs disagree on k ({', '.join(f'{m} {v}' for m, v in ks.items())}); pass --k")
    return int(next(iter(ks.values())))


def probe_names(probe: str) -> list[str]:
    """The probe sets of a ``--probe`` choice (``dataset``, ``fixed`` or ``both``)."""
    return list(probe_sets.PROBES) if probe == "both" else [probe]


def build_probe_sets(ref: datasets.DatasetRef, k: int, per_direction: int, seed: int,
                     which: list[str] | tuple[str, ...] = probe_sets.PROBES) -> tuple[dict, Maze]:
    """The probe sets named in ``which`` on the dataset of ``ref`` ({name: ProbeSet}) and its maze."""
    from probe.data.segments import SegmentIndex

    data = datasets.load_dataset(ref.train_path)
    maze = Maze.from_env(datasets.env_name_for(ref.name))
    index = SegmentIndex(data, k, 1)
    sets = probe_sets.build_probes(data["observations"], index.starts, index.end_of, k, maze, per_direction, seed,
                                   tuple(which))
    return sets, maze


def study(ref: datasets.DatasetRef, models: dict[str, tuple], which: list[str], per_direction: int, seed: int,
          k: int, device: str = "cpu", progress: bool = False) -> dict:
    """Probe sets, embeddings, UMAPs and metrics for loaded ``models`` ({method: encoder}, :func:`load_models`).

    Returns ``{"probes": {name: ProbeSet}, "panels": {(probe, method): {...}}, "maze": Maze}``;
    each panel has ``emb``, ``xy`` (UMAP), ``labels``, ``segment``, ``start_xy``, ``metrics``.
    """
    from tqdm import tqdm

    from probe.analysis.encoders.inputs import umap_pairs

    sets, maze = build_probe_sets(ref, k, per_direction, seed, which)
    pairs = umap_pairs(sets)
    panels = {}
    jobs = [(p, m) for p in which for m in models]
    for probe_name, method in tqdm(jobs, desc="umap", unit="panel", disable=not progress):
        probe = sets[probe_name]
        emb = models[method].embed_pairs(pairs[probe_name], device)
        xy = probe_metrics.fit_umap(emb, seed)
        metrics = probe_metrics.cluster_metrics(emb, probe.labels, probe.start_xy, maze.unit, xy,
                                                cells=maze.cell_id(probe.start_xy), seed=seed)
        panels[(probe_name, method)] = {"emb": emb, "xy": xy, "labels": probe.labels, "segment": probe.start_index,
                                        "start_xy": probe.start_xy, "metrics": metrics}
    return {"probes": sets, "panels": panels, "maze": maze}


def probe_warnings(result: dict) -> list[str]:
    """The probe sets' own warnings (short directions), prefixed by the probe's name."""
    return [f"{p.name} probe: {w}" for p in result["probes"].values() for w in p.info.get("warnings", [])]

# what the printed numbers measure, so that a reader does not take the picture for the metric
READING = ("What the numbers measure: ARI (kmeans_ari) and sil emb (silhouette_embedding) score φ itself, before any "
           "UMAP; the picture is one 2-D UMAP projection of φ (scored by umap, silhouette_umap): a tidy picture need "
           "not mean a high ARI")


def seeds_note(run_seeds: int, umap_seeds: int) -> str:
    """How many seeds the printed numbers stand for: ``1 training seed, 1 UMAP seed: no spread`` for one of each,
    else ``mean ± sd over N training seed(s) x M UMAP seed(s)``."""
    if run_seeds == 1 and umap_seeds == 1:
        return "1 training seed, 1 UMAP seed: no spread"
    runs, umaps = (f"{n} {what} seed{'s' if n != 1 else ''}" for n, what in ((run_seeds, "training"),
                                                                              (umap_seeds, "UMAP")))
    return f"mean ± sd over {runs} x {umaps}"


COLUMNS_LEGEND = ("knn_accuracy: leave-one-out 10-NN direction vote in φ (cosine); far_agreement: the same vote "
                  "among starts at least one maze cell away; silhouette_embedding / silhouette_umap: silhouette "
                  "of the directions in φ (cosine) / in the UMAP plane; kmeans_ari, kmeans_nmi: k-means (4 "
                  "clusters) on φ/‖φ‖ against the direction (ARI: study U1's primary); hdbscan_clusters, "
                  "hdbscan_ari: HDBSCAN's clusters in the plane (noise excluded) and their ARI; knn_purity_umap: "
                  "share of the 15 nearest in the plane with the same direction; trustworthiness: of the plane "
                  "against φ; far_map: mean average precision of the same direction among far starts; "
                  "position_r2: ridge R² of the start (x, y) from φ on held-out cells (high: φ encodes position); "
                  "chance: 0.25 for the votes, 0 for ARI and silhouette; " + probe_metrics.SYMMETRIC_LEGEND
                  + "; the rules in metrics.json. " + READING)


def seed_span(first: int, count: int) -> str:
    """``seed 0`` for one seed, ``seeds 0-4`` for several: the header's words for a run of seeds."""
    return f"seed {first}" if count == 1 else f"seeds {first}-{first + count - 1}"


def table_rows(models: dict[str, tuple], result: dict) -> list[dict]:
    """One row per method and probe: method, probe, step and every metric of the drawn cell."""
    probes_done = list(result["probes"])
    keys = probe_metrics.METRICS + probe_metrics.SEPARATION_METRICS
    return [{"method": method, "probe": name, "step": cfg.get("step"),
             **{key: result["panels"][(name, method)]["metrics"].get(key) for key in keys}}
            for method, (_model, cfg) in models.items() for name in probes_done]


def report(ref: datasets.DatasetRef, out: str | Path, models: dict[str, tuple], chosen: dict[str, Path],
           warnings: list[str], result: dict, k: int, seed: int, per_direction: int) -> dict:
    """The ``metrics.json`` record of a study: dataset, rules, probe sets, per-method config and
    metrics, and the metrics saturated for every method (:func:`saturated_metrics`)."""
    record = {
        "dataset": {"name": ref.name, "path": str(ref.train_path), "source": ref.source, "steps": dataset_steps(ref)},
        "runs_dir": str(out), "k": k, "seed": seed, "per_direction_requested": per_direction,
        "rules": {**probe_sets.rules(), **probe_metrics.rules()},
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


def saturated_metrics(panels: dict) -> dict[str, list[str]]:
    """Per probe, the metrics at or above :data:`SATURATED` for every method drawn (random
    included): they cannot order the methods."""
    out: dict[str, list[str]] = {}
    for probe in dict.fromkeys(p for p, _m in panels):
        rows = [v["metrics"] for (p, _m), v in panels.items() if p == probe]
        out[probe] = [key for key in probe_metrics.METRICS
                      if rows and all(r.get(key) is not None and r[key] >= SATURATED for r in rows)]
    return out


def figure_title(ref: datasets.DatasetRef, models: dict[str, tuple], k: int, steps_in_data: int) -> str:
    """The PNG's title: dataset (source, size), k, and each trained method's batch size and steps."""
    trained = {m: cfg for m, (enc, cfg) in models.items() if m != "random" and not enc.external}
    batches = sorted({cfg.get("batch_size") for cfg in trained.values()} - {None})
    per = ", ".join(f"{m} {cfg.get('step')}" for m, cfg in trained.items())
    external = [f"{m} ({enc.provenance['kind']})" for m, (enc, _c) in models.items() if enc.external]
    per += f" · encoders: {', '.join(external)}" if external else ""
    return (f"{ref.name} ({ref.source}, {steps_in_data:,} steps) · k={k} · batch "
            f"{'/'.join(str(b) for b in batches) or '-'} · training steps: {per}")


def write_figures(dest: Path, ref: datasets.DatasetRef, models: dict[str, tuple], result: dict,
                  k: int) -> tuple[Path, Path]:
    """``umap.png`` (a panel per method and probe) and ``umap.rrd`` (the same points) in ``dest``."""
    from probe.analysis.umap import seeds as umap_seeds
    from viz.figures import umap_figure
    from viz.rerun_umap import write_umap_recording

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


def found_seeds(runs: dict[str, list[Path]], methods: list[str] | None) -> list[int]:
    """Every training seed (``seed<S>`` directory) among the runs of ``methods`` (all runs: None)."""
    names = [m for m in (methods or list(runs)) if m != "random"]
    return sorted({int(d.name[4:]) for m in names for d in runs.get(m, []) if d.name[4:].isdigit()})


def load_seeded_models(ref: datasets.DatasetRef, out: str | Path, methods: list[str] | None,
                       run_seeds: list[int] | None, env: str = "pointmaze", dataset: str | Path | None = None,
                       encoders: list | None = None) -> tuple[dict[int, tuple[dict, dict]], list[str]]:
    """:func:`load_models` for every training seed: ``{seed: (models, chosen)}`` and the warnings
    (once each). ``run_seeds`` None: every seed found; the random encoder of seed S is seeded by S;
    the external ``encoders`` are the same in every seed."""
    from probe.training.runs import find_runs

    runs = find_runs(Path(out), ref.name)
    check_methods(methods, runs)
    seeds = list(run_seeds) if run_seeds else found_seeds(runs, methods) or [0]
    per_seed, warnings = {}, []
    for s in seeds:
        models, chosen, warn = load_models(ref, out, methods, s, s, env, dataset, encoders)
        per_seed[s] = (models, chosen)
        warnings += [w for w in warn if w not in warnings]
    return per_seed, warnings


def reference_method(methods: list[str], reference: str | None = None) -> str | None:
    """The method every other is compared with: ``reference`` when given, else carl, else the first trained one."""
    if reference is not None:
        if reference not in methods:
            raise ProbeError(f"--reference {reference!r} is not among the methods ({', '.join(methods)})")
        return reference
    trained = [m for m in methods if m != "random"]
    return "carl" if "carl" in trained else (trained[0] if trained else None)


def seeded_study(ref: datasets.DatasetRef, per_seed: dict[int, tuple[dict, dict]], which: list[str],
                 per_direction: int, seed: int, k: int, umap_seeds: int = 1, device: str = "cpu",
                 progress: bool = False) -> dict:
    """Probe sets (drawn once, with ``seed``), then per training seed and method one embedding,
    scored with UMAP/k-means seeds ``seed .. seed + umap_seeds - 1``.

    Returns ``{"probes", "maze", "panels", "cells"}``: ``panels`` as :func:`study` (each method's
    lowest training seed, UMAP seed ``seed``) and ``cells[(probe, method)][run_seed][umap_seed]``
    every cell's metrics.
    """
    from tqdm import tqdm

    from probe.analysis.encoders.inputs import umap_pairs

    sets, maze = build_probe_sets(ref, k, per_direction, seed, which)
    pairs = umap_pairs(sets)
    u_seeds = list(range(seed, seed + umap_seeds))
    cells: dict = {}
    panels: dict = {}
    jobs = [(s, p, m) for s, (models, _c) in per_seed.items() for p in which for m in models]
    # external encoders embed first (the same in every seed): a bad one is refused before any UMAP is fitted
    external = {(p, m): enc.embed_pairs(pairs[p], device) for models, _c in per_seed.values()
                for m, enc in models.items() if enc.external for p in which}
    for run_seed, probe_name, method in tqdm(jobs, desc="umap", unit="embedding", disable=not progress):
        probe = sets[probe_name]
        emb = external.get((probe_name, method))
        if emb is None:
            emb = per_seed[run_seed][0][method].embed_pairs(pairs[probe_name], device)
        fixed = probe_metrics.embedding_metrics(emb, probe.labels, probe.start_xy, maze.unit,
                                                cells=maze.cell_id(probe.start_xy))
        by_umap = cells.setdefault((probe_name, method), {}).setdefault(run_seed, {})
        for u in u_seeds:
            xy = probe_metrics.fit_umap(emb, u)
            metrics = dict(fixed, **probe_metrics.seeded_metrics(emb, probe.labels, xy, u,
                                                                 cells=maze.cell_id(probe.start_xy)))
            by_umap[u] = {key: metrics[key] for key in probe_metrics.METRICS + probe_metrics.SEPARATION_METRICS}
            if (probe_name, method) not in panels:  # the first cell drawn: lowest training seed, first UMAP seed
                panels[(probe_name, method)] = {"emb": emb, "xy": xy, "labels": probe.labels,
                                                "segment": probe.start_index, "start_xy": probe.start_xy,
                                                "metrics": by_umap[u]}
    return {"probes": sets, "panels": panels, "maze": maze, "cells": cells}


def seed_summary(result: dict, methods: list[str], reference: str | None) -> dict:
    """``{"summary": {probe: {method: mean ± sd per metric}}, "paired": {probe: {method: reference − method}}}``
    from a :func:`seeded_study`'s cells (:mod:`probe.analysis.umap.seeds`)."""
    from probe.analysis.umap import seeds as umap_seeds
    from probe.stats.verdicts import reference_reading

    keys = probe_metrics.METRICS + probe_metrics.SEPARATION_METRICS
    summary, pairs = {}, {}
    for probe in result["probes"]:
        summary[probe] = {m: umap_seeds.summarize(result["cells"][(probe, m)], keys)
                          for m in methods if (probe, m) in result["cells"]}
        if reference in summary[probe]:
            pairs[probe] = {}
            for m in summary[probe]:
                if m == reference:
                    continue
                diff = umap_seeds.paired(summary[probe][reference], summary[probe][m], keys)
                for entry in diff.values():
                    entry["verdict"] = reference_reading(entry["ci95"])
                pairs[probe][m] = diff
    return {"summary": summary, "paired": pairs}


def summary_rows(summary: dict, paired: dict, reference: str | None) -> list[dict]:
    """One row per method and probe: seeds, every metric as mean ± sd, and the study's primary
    metric's paired difference to the reference with its 95 % t interval."""
    from probe.analysis.umap import seeds as umap_seeds

    keys = probe_metrics.METRICS + probe_metrics.SEPARATION_METRICS
    primary = umap_seeds.STUDY_PRIMARY
    rows = []
    for probe, per_method in summary.items():
        for method, entry in per_method.items():
            diff = paired.get(probe, {}).get(method, {}).get(primary)
            rows.append({"method": method, "probe": probe, "seeds": entry[primary]["n_seeds"],
                         **{key: _mean_sd(key, entry[key]) for key in keys},
                         f"{reference}-minus ({primary})": umap_seeds.diff_text(diff) if diff else "-"})
    return rows


def _mean_sd(key: str, entry: dict) -> str:
    """A summary cell: counts (HDBSCAN's clusters) with one decimal, a whole count alone as an integer."""
    from probe.analysis.umap import seeds as umap_seeds

    if key != "hdbscan_clusters":
        return umap_seeds.mean_sd_text(entry)
    if entry.get("sd") is None and entry.get("mean") is not None and float(entry["mean"]).is_integer():
        return str(int(entry["mean"]))
    return umap_seeds.mean_sd_text(entry, digits=1)


def run_umap(env: str = "pointmaze", dataset: str | Path | None = None, out: str | Path = "runs",
             methods: list[str] | None = None, probe: str = "both", per_direction: int = 500, seed: int = 0,
             run_seed: int | None = None, k: int | None = None, dest: str | Path | None = None,
             device: str = "cpu", progress: bool = False, log: Callable[[str], None] | None = None,
             run_seeds: list[int] | None = None, umap_seeds: int = 1, reference: str | None = None,
             encoders: list[str] | None = None, projector: str | Path | None = None) -> dict:
    """Build probes, embed, fit UMAPs, compute metrics; write umap.png, umap.rrd, metrics.json.

    ``methods`` None: the four trained methods, any other found (an arm such as
    ``carl-b1024``), and random; ``run_seeds`` (or the single ``run_seed``) None: every training
    seed found; ``umap_seeds``: UMAP/k-means seeds per embedding (``seed`` onwards); ``reference``:
    the method the paired differences start from (default carl); ``k`` None: the runs' k;
    ``encoders``: ``--encoder NAME=PATH`` specs (:func:`probe.analysis.encoders.load.load_encoders`), methods
    like the others in the figure, the recording, metrics.json and the paired intervals; ``projector``: a
    directory for the drawn cell's embeddings in TensorBoard projector format (:func:`write_projector`).
    ``log`` receives each warning as it arises. Returns ``{"metrics": <metrics.json record>,
    "paths": {"png", "rrd", "metrics"}, "rows": <one row per method and probe, the displayed
    cell>, "summary_rows": <mean ± sd rows>, "result": <the study>}``.
    """
    log = log or (lambda _line: None)
    if per_direction < 2:
        raise ProbeError(f"--per-direction must be at least 2, got {per_direction}")
    if umap_seeds < 1:
        raise ProbeError(f"--umap-seeds must be at least 1, got {umap_seeds}")
    if run_seed is not None and run_seeds:
        raise ProbeError("give --run-seed or --run-seeds, not both")
    start = time.perf_counter()
    ref = datasets.resolve_dataset(env, dataset)
    if datasets.env_family(ref.name) not in MAZE_FAMILIES:
        raise ProbeError(f"probe umap needs a maze env whose observations start with (x, y) "
                         f"({', '.join(MAZE_FAMILIES)}); got {ref.name}")
    log(f"dataset {ref.name} ({ref.source}): {dataset_steps(ref)} steps from {ref.train_path}")
    externals = external_encoders(ref, out, methods, encoders, device)
    per_seed, warnings = load_seeded_models(ref, out, methods, [run_seed] if run_seed is not None else run_seeds,
                                            env, dataset, externals)
    for w in warnings:
        log(f"warning: {w}")
    method_order = list(dict.fromkeys(m for models, _c in per_seed.values() for m in models))
    reference = reference_method(method_order, reference)
    # the displayed models: each method's lowest training seed
    models, chosen = {}, {}
    for s in sorted(per_seed):
        for m, entry in per_seed[s][0].items():
            models.setdefault(m, entry)
            if m in per_seed[s][1]:
                chosen.setdefault(m, per_seed[s][1][m])
    models = {m: models[m] for m in method_order}
    k = seeded_k(per_seed, k)
    log(f"training seeds {', '.join(map(str, sorted(per_seed)))}; UMAP and k-means {seed_span(seed, umap_seeds)}")
    result = seeded_study(ref, per_seed, probe_names(probe), per_direction, seed, k, umap_seeds, device, progress)
    for w in probe_warnings(result):
        log(f"warning: {w}")
    dest = Path(dest) if dest else Path(out) / ref.name / "umap"
    dest.mkdir(parents=True, exist_ok=True)
    png, rrd = write_figures(dest, ref, models, result, k)
    record = report(ref, out, models, chosen, warnings, result, k, seed, per_direction)
    stats = seed_summary(result, method_order, reference)
    record["seeds"] = {"run_seeds": sorted(per_seed), "umap_seeds": list(range(seed, seed + umap_seeds)),
                       "reference": reference, **seed_rules()}
    for m, entry in record["methods"].items():
        entry["runs"] = {str(s): {"run_dir": str(per_seed[s][1][m]) if m in per_seed[s][1] else None,
                                  "step": per_seed[s][0][m].config.get("step")}
                         for s in sorted(per_seed) if m in per_seed[s][0]}
        entry["cells"] = {p: {str(s): {str(u): v for u, v in by_u.items()}
                              for s, by_u in result["cells"][(p, m)].items()} for p in result["probes"]}
    record["summary"], record["paired"] = stats["summary"], stats["paired"]
    record["wall_s"] = round(time.perf_counter() - start, 2)
    pio.write_json_atomic(dest / "metrics.json", record)
    paths = {"png": png, "rrd": rrd, "metrics": dest / "metrics.json"}
    if projector is not None:
        paths["projector"] = write_projector(projector, models, result, seed)["dir"]
    return {"metrics": record, "paths": paths,
            "rows": table_rows(models, result),
            "summary_rows": summary_rows(stats["summary"], stats["paired"], reference), "result": result}


def write_projector(dest: str | Path, models: dict, result: dict, seed: int = 0) -> dict:
    """The drawn cell's embeddings of every method (both probe sets, in the inputs file's row order) with their
    probe, direction and segment, in TensorBoard projector format (:func:`probe.analysis.projector.write_projector`)."""
    import numpy as np

    from probe.analysis import projector

    which = list(result["probes"])
    tensors = {m: np.concatenate([result["panels"][(p, m)]["emb"] for p in which]) for m in models}
    sets = result["probes"]
    metadata = {"probe": [p for p in which for _ in range(len(sets[p]))],
                "direction": [probe_sets.DIRECTIONS[int(d)] for p in which for d in sets[p].labels],
                "segment": [int(i) for p in which for i in sets[p].start_index]}
    return projector.write_projector(dest, tensors, metadata, seed=seed)


def seeded_k(per_seed: dict[int, tuple[dict, dict]], k: int | None = None) -> int:
    """The probe horizon of :func:`load_seeded_models`' runs (:func:`resolve_k` over every seed's)."""
    return resolve_k({(m if m == "random" else f"{m}/seed{s}"): e
                      for s, (ms, _c) in per_seed.items() for m, e in ms.items()}, k)


def write_inputs(dest: str | Path, env: str = "pointmaze", dataset: str | Path | None = None,
                 out: str | Path = "runs", methods: list[str] | None = None, probe: str = "both",
                 per_direction: int = 500, seed: int = 0, k: int | None = None,
                 run_seeds: list[int] | None = None) -> dict:
    """``probe inputs umap``: the (s, g) pairs :func:`run_umap` embeds with the same options, into the inputs file
    ``dest`` (:func:`probe.analysis.encoders.inputs.umap_members`: ``s``, ``g``, ``probe``, ``label``, ``segment``,
    ``start_xy``). ``k`` None: the runs' k, as :func:`run_umap` resolves it. Returns the file's facts (path,
    sha256, rows per probe, obs_dim, k)."""
    from probe.analysis.encoders.inputs import umap_members
    from probe.analysis.encoders.inputs import write_inputs as write_file
    from probe.config import defaults as config
    from probe.training.runs import find_runs

    if per_direction < 2:
        raise ProbeError(f"--per-direction must be at least 2, got {per_direction}")
    ref = datasets.resolve_dataset(env, dataset)
    if datasets.env_family(ref.name) not in MAZE_FAMILIES:
        raise ProbeError(f"probe umap needs a maze env whose observations start with (x, y) "
                         f"({', '.join(MAZE_FAMILIES)}); got {ref.name}")
    if k is None and not find_runs(Path(out), ref.name):
        k = int(config.config_for(datasets.env_family(ref.name))["k"])  # the k external_only probes with
    if k is None:
        k = seeded_k(load_seeded_models(ref, out, methods, run_seeds, env, dataset)[0])
    k = resolve_k({}, k)
    sets, _maze = build_probe_sets(ref, k, per_direction, seed, probe_names(probe))
    members = umap_members(sets)
    sha = write_file(dest, members)
    return {"path": str(dest), "sha256": sha, "rows": {name: len(p) for name, p in sets.items()},
            "obs_dim": int(members["s"][0][1]), "k": k, "dataset": ref.name}


def external_encoders(ref: datasets.DatasetRef, out: str | Path, methods: list[str] | None,
                      specs: list[str] | None, device: str = "cpu") -> list:
    """The ``--encoder`` encoders (:func:`probe.analysis.encoders.load.load_encoders`), their names checked against
    every method name (known, found under ``out``, or listed), before anything is embedded or written."""
    if not specs:
        return []
    from models import METHODS
    from probe.analysis.encoders.load import load_encoders
    from probe.config import defaults as config
    from probe.training.runs import find_runs

    taken = list(METHODS) + list(config.AGENTS) + list(find_runs(Path(out), ref.name)) + list(methods or [])
    return load_encoders(specs, taken, device)


def seed_rules() -> dict:
    """The aggregation rules over seeds (pre-registered, ``studies/u1-umap-seeds/preregistration.md``)."""
    from probe.analysis.umap import seeds as umap_seeds
    from probe.stats.intervals import CONFIDENCE

    return {"aggregation": "per (method, probe, training seed) the mean over UMAP seeds; mean and sd (ddof 1) over "
                           "training seeds of those; sd_cells over every cell",
            "paired": f"reference minus method per training seed, two-sided {CONFIDENCE:.0%} Student t "
                      "interval (scipy.stats.t, n - 1 df)",
            "verdict": "reference better: lower bound > 0; other better: upper bound < 0; else not shown",
            "study_primary": umap_seeds.STUDY_PRIMARY,
            "random_encoder": "seeded by the training seed"}


def best_by(rows: list[dict], metric: str = probe_metrics.PRIMARY_METRIC) -> dict[str, dict]:
    """Per probe, the row with the highest ``metric``."""
    probes_done = dict.fromkeys(r["probe"] for r in rows)
    return {p: max((r for r in rows if r["probe"] == p), key=lambda r: r[metric]) for p in probes_done}
