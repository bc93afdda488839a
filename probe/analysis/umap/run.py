"""The paper's cluster figure (Q3) as a library: :func:`run_umap`, the one entry point (``probe umap`` and
notebooks/umap.ipynb call it).

It builds the cardinal-direction probe sets (:mod:`probe.analysis.umap.probe_sets`; on a visual maze the dataset
probe of frame pairs, its positions the agent's qpos[:, :2]), embeds them with φ of every
trained method found under the runs directory plus the random encoder (:mod:`probe.analysis.umap.models`), fits a
2-D UMAP per method and probe and scores them (:mod:`probe.analysis.umap.study`,
:mod:`probe.analysis.umap.metrics`), and writes ``umap.png``, ``umap.rrd`` and ``metrics.json``
(:mod:`probe.analysis.umap.outputs`) into ``<out>/<dataset>/umap/`` (or ``dest``).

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

from probe.analysis.umap import models as loading
from probe.analysis.umap import outputs
from probe.analysis.umap.captions import seed_span
from probe.analysis.umap.options import UmapOptions
from probe.analysis.umap.study import probe_names, probe_warnings, seed_summary, seeded_study
from probe.analysis.umap.tables import summary_rows, table_rows
from probe.core import io as pio
from probe.core.runtime import Runtime
from probe.data import datasets


def run_umap(options: UmapOptions, runtime: Runtime | None = None, log: Callable[[str], None] | None = None) -> dict:
    """Build probes, embed, fit UMAPs, compute metrics; write umap.png, umap.rrd, metrics.json.

    ``options`` (:class:`probe.analysis.umap.options.UmapOptions`): ``methods`` None: the four trained methods, any
    other found (an arm such as ``carl-b1024``), and random; ``run_seeds`` (or the single ``run_seed``) None: every
    training seed found; ``umap_seeds``: UMAP/k-means seeds per embedding (``seed`` onwards); ``reference``: the
    method the paired differences start from (default carl); ``k`` None: the runs' k; ``encoders``: ``--encoder
    NAME=PATH`` specs (:func:`probe.analysis.encoders.load.load_encoders`), methods like the others in the figure,
    the recording, metrics.json and the paired intervals; ``projector``: a directory for the drawn cell's embeddings
    in TensorBoard projector format (:func:`probe.analysis.umap.outputs.write_projector`). ``runtime``: the device
    and progress bars (default: cpu, no bars). ``log`` receives each warning as it arises. Returns ``{"metrics":
    <metrics.json record>, "paths": {"png", "rrd", "metrics"}, "rows": <one row per method and probe, the
    displayed cell>, "summary_rows": <mean ± sd rows>, "result": <the study>}``.
    """
    runtime = runtime or Runtime(progress=False)
    log = log or (lambda _line: None)
    start = time.perf_counter()
    ref = loading.resolve_maze(options.env, options.dataset)
    probe_names(options.probe, datasets.env_family(ref.name))  # the fixed probe on frames: refused before any load
    log(f"dataset {ref.name} ({ref.source}): {loading.dataset_steps(ref)} steps from {ref.train_path}")
    externals = loading.external_encoders(ref, options.out, options.methods, options.encoders, runtime.device)
    per_seed, warnings = loading.load_seeded_models(ref, options.out, options.methods, options.seeds, options.env,
                                                    options.dataset, externals)
    for w in warnings:
        log(f"warning: {w}")
    method_order = list(dict.fromkeys(m for models, _c in per_seed.values() for m in models))
    reference = loading.reference_method(method_order, options.reference)
    models, chosen = loading.drawn_models(per_seed, method_order)
    k = loading.seeded_k(per_seed, options.k)
    log(f"training seeds {', '.join(map(str, sorted(per_seed)))}; UMAP and k-means "
        f"{seed_span(options.seed, options.umap_seeds)}")
    result = seeded_study(ref, per_seed, options, k, runtime)
    for w in probe_warnings(result):
        log(f"warning: {w}")
    dest = Path(options.dest) if options.dest else Path(options.out) / ref.name / "umap"
    dest.mkdir(parents=True, exist_ok=True)
    png, rrd = outputs.write_figures(dest, ref, models, result, k)
    record = outputs.report(ref, options, models, chosen, warnings, result, k)
    stats = seed_summary(result, method_order, reference)
    outputs.add_seeds(record, per_seed, result, options, reference, stats)
    record["wall_s"] = round(time.perf_counter() - start, 2)
    pio.write_json_atomic(dest / "metrics.json", record)
    paths = {"png": png, "rrd": rrd, "metrics": dest / "metrics.json"}
    if options.projector is not None:
        paths["projector"] = outputs.write_projector(options.projector, models, result, options.seed)["dir"]
    return {"metrics": record, "paths": paths,
            "rows": table_rows(models, result),
            "summary_rows": summary_rows(stats["summary"], stats["paired"], reference), "result": result}
