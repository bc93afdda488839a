"""``probe umap``: the paper's cluster figure (Q3) as a PNG, a rerun recording and numbers.

Builds the cardinal-direction probe sets (:mod:`probe.probes`), embeds them with φ of
every trained method found under ``--out`` plus the random encoder, fits a 2-D UMAP per
method and probe, and writes ``umap.png``, ``umap.rrd`` and ``metrics.json`` into
``<out>/<dataset>/umap/`` (or ``--dest``).
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from models import TRAINED_METHODS
from probe import datasets, probes
from probe.commands._common import add_data_options, add_run_options, parse_list, print_table
from probe.errors import ProbeError
from probe import io as pio

NAME = "umap"
HELP = "UMAP of cardinal-direction probe pairs per method (pointmaze): umap.png, umap.rrd, metrics.json"
MAZE_FAMILIES = ("pointmaze", "antmaze")  # observations start with (x, y)
EMBED_BATCH = 4096


def configure(p) -> None:
    """Options of ``probe umap``."""
    add_data_options(p)
    p.add_argument("--methods", default=None,
                   help="comma-separated methods (default: the four trained methods, any other method found "
                        "in the runs directory, and random)")
    p.add_argument("--probe", default="both", choices=["dataset", "fixed", "both"], help="which probe set(s)")
    p.add_argument("--per-direction", type=int, default=500, help="probe pairs per cardinal direction")
    p.add_argument("--seed", type=int, default=0, help="seed of the probe sampling, UMAP and the random encoder")
    p.add_argument("--run-seed", type=int, default=None, help="training seed of the runs to use (default: the lowest found)")
    p.add_argument("--k", type=int, default=None, help="probe horizon (default: the runs' k, which must agree)")
    p.add_argument("--dest", default=None, metavar="DIR", help="output directory (default: <out>/<dataset>/umap)")
    add_run_options(p)


def _train_command(args, ref, method: str, cfg: dict | None) -> str:
    """The command that creates a missing run (train-ablations, or probe train for an agent)."""
    from probe import config

    data = f"--dataset {args.dataset}" if args.dataset else f"--env {args.env}"
    if method in config.AGENTS:
        return f"probe train {data} --agent {method} --out {args.out}"
    extra = ""
    if cfg and not cfg.get("agent"):
        extra = f" --k {cfg['k']} --steps {cfg['steps']} --batch-size {cfg['batch_size']} --tau {cfg['tau']}"
        if not cfg.get("interior", True):
            extra += " --surface"
        extra += f" --seeds {cfg['seed']}"
    return f"probe train-ablations {data} --methods {method}{extra} --out {args.out}"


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
        chosen[method] = sorted(dirs, key=lambda d: int(d.name.removeprefix("seed")) if d.name[4:].isdigit() else 1 << 30)[0]
    return chosen


def load_run(directory: Path) -> tuple:
    """(module with ``embed(s, g)``, config) of a run: an encoder run (train-ablations) or an agent run (probe train).

    Agent runs (HIQL+CARL and friends) are recognised by ``agent`` in their config and
    embed with the agent's subgoal representation φ.
    """
    import json

    from probe.runs import load_method

    cfg_path = Path(directory) / "config.json"
    try:
        is_agent = bool(json.loads(cfg_path.read_text()).get("agent")) if cfg_path.exists() else False
    except json.JSONDecodeError:
        is_agent = False
    if is_agent:
        from probe.runs import load_encoder

        return load_encoder(directory)
    return load_method(directory)


def embed(model, s: np.ndarray, g: np.ndarray, device: str = "cpu") -> np.ndarray:
    """φ(s, g) of a trained method for arrays of states and goals, in batches; (n, rep_dim) float32."""
    import torch

    model = model.to(device)
    out = []
    for lo in range(0, len(s), EMBED_BATCH):
        st = torch.as_tensor(s[lo:lo + EMBED_BATCH], dtype=torch.float32, device=device)
        gt = torch.as_tensor(g[lo:lo + EMBED_BATCH], dtype=torch.float32, device=device)
        out.append(model.embed(st, gt).float().cpu().numpy())
    return np.concatenate(out) if out else np.zeros((0, 0), dtype=np.float32)


def study(ref: datasets.DatasetRef, models: dict[str, tuple], which: list[str], per_direction: int, seed: int,
          k: int, device: str = "cpu", progress: bool = False) -> dict:
    """Probe sets, embeddings, UMAPs and metrics for loaded ``models`` ({method: (model, cfg)}).

    Returns ``{"probes": {name: ProbeSet}, "panels": {(probe, method): {...}}, "maze": Maze}``;
    each panel has ``emb``, ``xy`` (UMAP), ``labels``, ``segment``, ``start_xy``, ``metrics``.
    """
    from tqdm import tqdm

    from probe.segments import SegmentIndex

    data = datasets.load_dataset(ref.train_path)
    maze = probes.Maze.from_env(datasets.env_name_for(ref.name))
    index = SegmentIndex(data, k, 1)
    probe_sets = probes.build_probes(data["observations"], index.starts, index.end_of, k, maze, per_direction, seed,
                                     tuple(which))
    for probe in probe_sets.values():
        for w in probe.info.get("warnings", []):
            print(f"warning: {probe.name} probe: {w}")
    panels = {}
    jobs = [(p, m) for p in which for m in models]
    for probe_name, method in tqdm(jobs, desc="umap", unit="panel", disable=not progress):
        probe = probe_sets[probe_name]
        model, _cfg = models[method]
        emb = embed(model, probe.s, probe.g, device)
        xy = probes.fit_umap(emb, seed)
        metrics = probes.cluster_metrics(emb, probe.labels, probe.start_xy, maze.unit, xy)
        panels[(probe_name, method)] = {"emb": emb, "xy": xy, "labels": probe.labels, "segment": probe.start_index,
                                        "start_xy": probe.start_xy, "metrics": metrics}
    return {"probes": probe_sets, "panels": panels, "maze": maze}


def load_models(args, ref) -> tuple[dict[str, tuple], dict[str, Path], list[str]]:
    """Trained methods (and the random encoder) to embed with; warnings for missing runs."""
    from probe import config
    from probe.runs import find_runs, random_encoder

    runs = find_runs(Path(args.out), ref.name)
    if not runs:
        raise ProbeError(f"no trained runs for {ref.name} under {Path(args.out) / ref.name}; train them first with "
                         f"`{_train_command(args, ref, ','.join(TRAINED_METHODS), None)}`")
    if args.methods:
        methods = parse_list(args.methods, "method")
    else:
        methods = list(TRAINED_METHODS) + sorted(m for m in runs if m not in TRAINED_METHODS and m != "random") + ["random"]
    chosen = select_runs(runs, [m for m in methods if m != "random"], args.run_seed)
    models, warnings = {}, []
    for method in methods:
        if method == "random" or method not in chosen:
            continue
        models[method] = load_run(chosen[method])
    if not models:
        seed_note = f" with seed {args.run_seed}" if args.run_seed is not None else ""
        raise ProbeError(f"no runs{seed_note} of {', '.join(m for m in methods if m != 'random') or 'any trained method'} "
                         f"under {Path(args.out) / ref.name} (found: {', '.join(sorted(runs))})")
    encoder_cfgs = [cfg for _m, cfg in models.values() if not cfg.get("agent")]
    ref_cfg = encoder_cfgs[0] if encoder_cfgs else next(iter(models.values()))[1]
    for method in methods:
        if method != "random" and method not in chosen:
            msg = f"no run of {method} under {Path(args.out) / ref.name}; create it with `{_train_command(args, ref, method, ref_cfg)}`"
            warnings.append(msg)
            print(f"warning: {msg}")
    sha = pio.sha256_file(ref.train_path)
    for method, (_m, cfg) in models.items():
        if cfg.get("dataset_sha256") not in (None, sha):
            msg = f"{method} was trained on another {ref.name} file (sha256 {str(cfg.get('dataset_sha256'))[:12]}...)"
            warnings.append(msg)
            print(f"warning: {msg}")
    if "random" in methods:
        family = datasets.env_family(ref.name)
        family_cfg = config.config_for(family) if family in config.FAMILIES else {}
        family_cfg.update({key: ref_cfg[key] for key in ("k", "stride", "tau", "phi_hidden", "psi_hidden", "head_hidden",
                                                         "rep_dim", "layer_norm") if key in ref_cfg})
        models["random"] = random_encoder(family_cfg, ref_cfg["obs_dim"], ref_cfg["action_dim"], args.seed)
    ordered = {m: models[m] for m in methods if m in models}
    return ordered, chosen, warnings


def _resolve_k(args, models: dict[str, tuple]) -> int:
    if args.k is not None:
        if args.k < 1:
            raise ProbeError(f"--k must be at least 1, got {args.k}")
        return args.k
    ks = {m: cfg["k"] for m, (_x, cfg) in models.items() if m != "random" and cfg.get("k") is not None}
    if not ks:
        raise ProbeError("the runs record no k; pass --k")
    if len(set(ks.values())) > 1:
        raise ProbeError(f"the runs disagree on k ({', '.join(f'{m} {v}' for m, v in ks.items())}); pass --k")
    return int(next(iter(ks.values())))


def run(args) -> int:
    """Build probes, embed, fit UMAPs, compute metrics; write umap.png, umap.rrd, metrics.json."""
    from viz.figures import umap_figure
    from viz.rerun_umap import write_umap_recording

    if args.per_direction < 2:
        raise ProbeError(f"--per-direction must be at least 2, got {args.per_direction}")
    start = time.perf_counter()
    ref = datasets.resolve_dataset(args.env, args.dataset, generate_if_missing=False)
    family = datasets.env_family(ref.name)
    if family not in MAZE_FAMILIES:
        raise ProbeError(f"probe umap needs a maze env whose observations start with (x, y) "
                         f"({', '.join(MAZE_FAMILIES)}); got {ref.name}")
    models, chosen, warnings = load_models(args, ref)
    k = _resolve_k(args, models)
    which = list(probes.PROBES) if args.probe == "both" else [args.probe]
    result = study(ref, models, which, args.per_direction, args.seed, k, args.device, progress=not args.no_progress)
    dest = Path(args.dest) if args.dest else Path(args.out) / ref.name / "umap"
    dest.mkdir(parents=True, exist_ok=True)
    methods = list(models)
    png, rrd, mjs = dest / "umap.png", dest / "umap.rrd", dest / "metrics.json"
    steps = {m: cfg.get("step") for m, (_x, cfg) in models.items()}
    umap_figure(result["panels"], methods, which, png, probes.DIRECTIONS, probes.DIRECTION_COLORS,
                suptitle=f"{ref.name} · k={k} · steps " + ", ".join(f"{m} {s}" for m, s in steps.items() if m != "random"))
    write_umap_recording(rrd, result["panels"], methods, which, probes.DIRECTIONS, probes.DIRECTION_COLORS, png)
    rows = []
    out = {
        "dataset": {"name": ref.name, "path": str(ref.train_path), "source": ref.source},
        "runs_dir": str(args.out), "k": k, "seed": args.seed, "per_direction_requested": args.per_direction,
        "rules": probes.rules(),
        "probes": {name: {"n": len(p), **p.info} for name, p in result["probes"].items()},
        "methods": {},
        "warnings": warnings,
    }
    for method, (_model, cfg) in models.items():
        entry = {"run_dir": str(chosen[method]) if method in chosen else None, "step": cfg.get("step"),
                 "config": {key: cfg.get(key) for key in ("k", "tau", "batch_size", "steps", "interior", "seed", "lr")},
                 "probes": {}}
        for probe_name in which:
            metrics = result["panels"][(probe_name, method)]["metrics"]
            entry["probes"][probe_name] = metrics
            rows.append({"method": method, "probe": probe_name, "step": cfg.get("step"),
                         **{key: metrics[key] for key in probes.METRICS}})
        out["methods"][method] = entry
    out["wall_s"] = round(time.perf_counter() - start, 2)
    pio.write_json_atomic(mjs, out)
    print("\nwrote:")
    for path in (png, rrd, mjs):
        print(f"  {path}")
    print()
    print_table(rows, ["method", "probe", "step", *probes.METRICS])
    return 0
