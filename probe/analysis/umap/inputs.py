"""``probe inputs umap``: the (s, g) pairs ``probe umap`` embeds, as an inputs file for an external encoder."""

from __future__ import annotations

from pathlib import Path

from probe.analysis.encoders.inputs import umap_members
from probe.analysis.encoders.inputs import write_inputs as write_file
from probe.analysis.umap.models import load_seeded_models, resolve_k, resolve_maze, seeded_k
from probe.analysis.umap.options import UmapOptions
from probe.analysis.umap.study import build_probe_sets, probe_names
from probe.config import defaults as config
from probe.data import datasets
from probe.data.observations import observation_sizes
from probe.training.runs import find_runs


def write_inputs(dest: str | Path, options: UmapOptions) -> dict:
    """``probe inputs umap``: the (s, g) pairs :func:`probe.analysis.umap.run.run_umap` embeds with the same
    ``options``, into the inputs file ``dest`` (:func:`probe.analysis.encoders.inputs.umap_members`: ``s``, ``g``,
    ``probe``, ``label``, ``segment``, ``start_xy``). ``options.k`` None: the runs' k, as ``run_umap`` resolves it.
    Returns the file's facts (path, sha256, rows per probe, obs_dim, k)."""
    ref = resolve_maze(options.env, options.dataset)
    which = probe_names(options.probe, datasets.env_family(ref.name))  # the fixed probe on frames: refused first
    k = options.k
    if k is None and not find_runs(Path(options.out), ref.name):
        k = int(config.config_for(datasets.env_family(ref.name))["k"])  # the k external_only probes with
    if k is None:
        k = seeded_k(load_seeded_models(ref, options.out, options.methods, options.seeds, options.env,
                                        options.dataset)[0])
    k = resolve_k({}, k)
    sets, _maze = build_probe_sets(ref, k, options.per_direction, options.seed, which)
    members = umap_members(sets)
    sha = write_file(dest, members)
    return {"path": str(dest), "sha256": sha, "rows": {name: len(p) for name, p in sets.items()},
            "obs_dim": observation_sizes(members["s"][0])["obs_dim"], "k": k, "dataset": ref.name}
