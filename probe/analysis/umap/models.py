"""The runs ``probe umap`` embeds with: finding, selecting and loading them per training seed, the random and
external encoders beside them, the probe horizon k they agree on, and the commands that train a missing one."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from models import METHODS, TRAINED_METHODS
from probe.analysis.embed import random_config
from probe.analysis.encoders.load import load_encoders
from probe.analysis.encoders.random_init import RandomEncoder
from probe.analysis.encoders.run_dir import RunEncoder
from probe.config import defaults as config
from probe.config import schema
from probe.core import io as pio
from probe.core.errors import ProbeError
from probe.data import datasets
from probe.training.runs import find_runs

MAZE_FAMILIES = ("pointmaze", "antmaze")  # observations start with (x, y)
# Frames: the agent's (x, y) is qpos[:, :2] (OGBench locomaze's ant and humanoid get_xy, which its success test reads)
QPOS_FAMILIES = ("visual-antmaze", "visual-humanoidmaze")


def resolve_maze(env: str, dataset: str | Path | None) -> datasets.DatasetRef:
    """The dataset of ``env`` / ``dataset`` (:func:`probe.data.datasets.resolve_dataset`); ProbeError unless it is a
    maze with positions: observations that start with (x, y) (:data:`MAZE_FAMILIES`) or frames with the agent's
    (x, y) in qpos (:data:`QPOS_FAMILIES`)."""
    ref = datasets.resolve_dataset(env, dataset)
    family = datasets.env_family(ref.name)
    if family in MAZE_FAMILIES + QPOS_FAMILIES:
        return ref
    known = ", ".join(MAZE_FAMILIES + QPOS_FAMILIES)
    if config.is_visual(family):
        raise ProbeError(f"probe umap labels pairs by the agent's (x, y) displacement, and {family} has no agent "
                         f"position to read (its frames and qpos are a manipulation scene's); it runs on {known}")
    raise ProbeError(f"probe umap needs a maze env whose observations start with (x, y) or a visual maze "
                     f"({known}); got {ref.name}")


def train_command(method: str, cfg: dict | None, out: str | Path, env: str = "pointmaze",
                  dataset: str | Path | None = None) -> str:
    """The command that creates a missing run (train-ablations, or probe train for an agent),
    with the training options of ``cfg`` (a run it should match) when given."""
    data = f"--dataset {dataset}" if dataset else f"--env {env}"
    if method in config.AGENTS:
        return f"probe train {data} --agent {method} --out {out}"
    extra = ""
    if cfg and not schema.is_agent(cfg):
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
    encoder_cfgs = [cfg for _m, cfg in models.values() if not schema.is_agent(cfg)]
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
        enc.check_observations(datasets.npz_headers(ref.train_path)["observations"], ref.name)
        ordered[enc.name] = enc
    return ordered, chosen, warnings


def family_config(ref: datasets.DatasetRef) -> dict:
    """The default training config of the dataset's env family ({} for a family probe has no defaults for)."""
    family = datasets.env_family(ref.name)
    return config.config_for(family) if family in config.FAMILIES else {}


def external_only(ref: datasets.DatasetRef, root: Path, methods: list[str] | None, seed: int,
                  encoders: list) -> tuple[dict[str, tuple], dict[str, Path], list[str]]:
    """:func:`load_models` without any trained run: the ``--encoder`` encoders beside the random encoder of the env
    family's default config (its k is the probe horizon unless ``--k`` is given); a method that needs a trained run
    is a ProbeError."""
    methods = list(methods) if methods else ["random"]
    trained = [m for m in methods if m != "random"]
    if trained:
        raise ProbeError(f"no trained runs for {ref.name} under {root}, so {', '.join(trained)} cannot be probed; "
                         f"list only random in --methods to probe the --encoder encoders alone")
    family = datasets.env_family(ref.name)
    family_cfg = family_config(ref)
    # torch (~0.7 s) with the observations' sizes: this path builds a torch encoder anyway
    from probe.data.observations import observation_sizes

    headers = datasets.npz_headers(ref.train_path)
    sizes = observation_sizes(headers["observations"][0])  # a frame's obs_dim is H·W·C, with its obs_shape
    action_dim = int(headers["actions"][0][1])
    for enc in encoders:
        enc.check_observations(headers["observations"], ref.name)
    models = ({"random": RandomEncoder(dict(family_cfg, **sizes), sizes["obs_dim"], action_dim, seed)}
              if "random" in methods else {})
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
    runs = find_runs(Path(out), ref.name)
    check_methods(methods, runs)
    seeds = list(run_seeds) if run_seeds else found_seeds(runs, methods) or [0]
    per_seed, warnings = {}, []
    for s in seeds:
        models, chosen, warn = load_models(ref, out, methods, s, s, env, dataset, encoders)
        per_seed[s] = (models, chosen)
        warnings += [w for w in warn if w not in warnings]
    return per_seed, warnings


def seeded_k(per_seed: dict[int, tuple[dict, dict]], k: int | None = None) -> int:
    """The probe horizon of :func:`load_seeded_models`' runs (:func:`resolve_k` over every seed's)."""
    return resolve_k({(m if m == "random" else f"{m}/seed{s}"): e
                      for s, (ms, _c) in per_seed.items() for m, e in ms.items()}, k)


def drawn_models(per_seed: dict[int, tuple[dict, dict]], method_order: list[str]
                 ) -> tuple[dict[str, tuple], dict[str, Path]]:
    """The models the figures draw, in ``method_order``: each method's lowest training seed of
    :func:`load_seeded_models`' ``per_seed``, and their run directories."""
    models, chosen = {}, {}
    for s in sorted(per_seed):
        for m, entry in per_seed[s][0].items():
            models.setdefault(m, entry)
            if m in per_seed[s][1]:
                chosen.setdefault(m, per_seed[s][1][m])
    return {m: models[m] for m in method_order}, chosen


def reference_method(methods: list[str], reference: str | None = None) -> str | None:
    """The method every other is compared with: ``reference`` when given, else carl, else the first trained one."""
    if reference is not None:
        if reference not in methods:
            raise ProbeError(f"--reference {reference!r} is not among the methods ({', '.join(methods)})")
        return reference
    trained = [m for m in methods if m != "random"]
    return "carl" if "carl" in trained else (trained[0] if trained else None)


def external_encoders(ref: datasets.DatasetRef, out: str | Path, methods: list[str] | None,
                      specs: list[str] | None, device: str = "cpu") -> list:
    """The ``--encoder`` encoders (:func:`probe.analysis.encoders.load.load_encoders`), their names checked against
    every method name (known, found under ``out``, or listed), before anything is embedded or written."""
    if not specs:
        return []

    taken = list(METHODS) + list(config.AGENTS) + list(find_runs(Path(out), ref.name)) + list(methods or [])
    return load_encoders(specs, taken, device)
