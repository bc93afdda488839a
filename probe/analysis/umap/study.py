"""The study loops of ``probe umap``: the cardinal-direction probe sets (:mod:`probe.analysis.umap.probe_sets`),
one embedding per training seed and method, scored with every UMAP/k-means seed
(:mod:`probe.analysis.umap.metrics`), and the mean ± sd and paired differences over seeds
(:mod:`probe.analysis.umap.seeds`)."""

from __future__ import annotations

import numpy as np
from tqdm import tqdm

from probe.analysis.encoders.inputs import umap_pairs
from probe.analysis.umap import metrics as probe_metrics
from probe.analysis.umap import probe_sets
from probe.analysis.umap import seeds as umap_seeds
from probe.analysis.umap.models import QPOS_FAMILIES
from probe.analysis.umap.options import UmapOptions
from probe.config.defaults import base_family, is_visual
from probe.core.errors import ProbeError
from probe.core.runtime import Runtime
from probe.data import datasets
from probe.envs.maze import Maze
from probe.stats.verdicts import reference_reading

OBSERVATION_POSITIONS, QPOS_POSITIONS = probe_sets.POSITION_RULES  # a state maze's positions, a visual maze's


def probe_names(probe: str | None, family: str = "pointmaze") -> list[str]:
    """The probe sets of a ``--probe`` choice (``dataset``, ``fixed`` or ``both``; None: both, or the dataset probe
    alone on a visual ``family``). ProbeError for the fixed probe on a visual family: its goals s + L·u are
    constructed states, and no frame can be constructed for them."""
    if not is_visual(family):
        return list(probe_sets.PROBES) if probe in (None, "both") else [probe]
    if probe in ("fixed", "both"):
        raise fixed_refusal(probe, family)
    return ["dataset"]


def fixed_refusal(probe: str, family: str) -> ProbeError:
    """The one line that refuses the fixed probe (``--probe fixed`` or ``both``) on a visual ``family``."""
    return ProbeError(f"--probe {probe}: the fixed probe's goals s + L·u are constructed states and no {family} "
                      f"frame can be made for them; use --probe dataset (the default on a visual family)")


def maze_positions(data: dict, ref: datasets.DatasetRef) -> tuple[np.ndarray | None, str]:
    """The (x, y) of every dataset row and where they come from: None (the observations' first two columns) for a
    state maze, qpos[:, :2] for a visual maze (:data:`probe.analysis.umap.models.QPOS_FAMILIES`); ProbeError for
    a visual maze file without qpos."""
    if datasets.env_family(ref.name) not in QPOS_FAMILIES:
        return None, OBSERVATION_POSITIONS
    qpos = data.get("qpos")
    if qpos is None or qpos.ndim != 2 or qpos.shape[1] < 2:
        raise ProbeError(f"{ref.train_path}: no qpos of (steps, >= 2), where probe umap reads a visual maze's "
                         f"positions (qpos[:, :2], the agent's x, y); its frames hold no coordinates")
    return np.asarray(qpos[:, :2], dtype=np.float64), QPOS_POSITIONS


def build_probe_sets(ref: datasets.DatasetRef, k: int, per_direction: int, seed: int,
                     which: list[str] | tuple[str, ...] = probe_sets.PROBES) -> tuple[dict, Maze]:
    """The probe sets named in ``which`` on the dataset of ``ref`` ({name: ProbeSet}) and its maze; each set's
    ``info["positions"]`` names where its positions were read (:func:`maze_positions`). A visual maze has the
    dataset probe only (:func:`probe_names`), its pairs the frames of its rows and its maze its state twin's."""
    # torch (~0.7 s) only on this path: the command imports this module and refuses bad options before torch loads
    from probe.data.segments import SegmentIndex

    data = datasets.load_dataset(ref.train_path)
    family = datasets.env_family(ref.name)
    maze = Maze.from_env(datasets.env_name_for(ref.name).replace(family, base_family(family), 1))
    index = SegmentIndex(data, k, 1)
    positions, source = maze_positions(data, ref)
    if positions is None:
        sets = probe_sets.build_probes(data["observations"], index.starts, index.end_of, k, maze, per_direction,
                                       seed, tuple(which))
    else:  # the dataset probe of build_probes (the same seeded draws), on the given positions
        if "fixed" in which:
            raise fixed_refusal("fixed", family)
        sets = {"dataset": probe_sets.dataset_probe(data["observations"], index.starts, index.end_of, k, maze,
                                                    per_direction, np.random.default_rng(seed), positions)}
    for p in sets.values():
        p.info["positions"] = source
    return sets, maze


def seeded_study(ref: datasets.DatasetRef, per_seed: dict[int, tuple[dict, dict]], options: UmapOptions, k: int,
                 runtime: Runtime | None = None) -> dict:
    """Probe sets (``options.probe``, ``options.per_direction`` pairs per direction, drawn once with
    ``options.seed``), then per training seed and method one embedding, scored with UMAP/k-means seeds
    ``seed .. seed + umap_seeds - 1``; ``per_seed`` is :func:`probe.analysis.umap.models.load_seeded_models`'.

    Returns ``{"probes", "maze", "panels", "cells"}``: ``panels[(probe, method)]`` the drawn cell (each method's
    lowest training seed, UMAP seed ``seed``: ``emb``, ``xy`` (UMAP), ``labels``, ``segment``, ``start_xy``,
    ``metrics``) and ``cells[(probe, method)][run_seed][umap_seed]`` every cell's metrics.
    """
    runtime = runtime or Runtime(progress=False)
    device, which, seed = runtime.device, probe_names(options.probe, datasets.env_family(ref.name)), options.seed
    sets, maze = build_probe_sets(ref, k, options.per_direction, seed, which)
    pairs = umap_pairs(sets)
    u_seeds = list(range(seed, seed + options.umap_seeds))
    cells: dict = {}
    panels: dict = {}
    jobs = [(s, p, m) for s, (models, _c) in per_seed.items() for p in which for m in models]
    # external encoders embed first (the same in every seed): a bad one is refused before any UMAP is fitted
    external = {(p, m): enc.embed_pairs(pairs[p], device) for models, _c in per_seed.values()
                for m, enc in models.items() if enc.external for p in which}
    for run_seed, probe_name, method in tqdm(jobs, desc="umap", unit="embedding", disable=not runtime.progress,
                                             position=runtime.position):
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
    return {"probes": sets, "panels": panels, "maze": maze, "cells": cells,
            "positions": next(iter(sets.values())).info["positions"]}


def seed_summary(result: dict, methods: list[str], reference: str | None) -> dict:
    """``{"summary": {probe: {method: mean ± sd per metric}}, "paired": {probe: {method: reference − method}}}``
    from a :func:`seeded_study`'s cells (:mod:`probe.analysis.umap.seeds`)."""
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


def probe_warnings(result: dict) -> list[str]:
    """The probe sets' own warnings (short directions), prefixed by the probe's name."""
    return [f"{p.name} probe: {w}" for p in result["probes"].values() for w in p.info.get("warnings", [])]
