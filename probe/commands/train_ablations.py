"""``probe train-ablations``: train CARL and its three ablations on one dataset."""

from __future__ import annotations

import os
import time
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context
from pathlib import Path

from models import TRAINED_METHODS
from probe import config, datasets, drop_xy
from probe.commands._common import (add_data_options, add_run_options, int_at_least, parse_list, positive_float,
                                    positive_int, print_table, seed_list)
from probe.errors import ProbeError
from probe.segments import SegmentIndex

NAME = "train-ablations"
HELP = "train CARL, Single-Action CARL, Multi-Action IDM and Single-Action IDM (resumable)"


def configure(p) -> None:
    """Options of train-ablations."""
    add_data_options(p)
    p.add_argument("--methods", default=",".join(TRAINED_METHODS), help="comma-separated methods to train")
    p.add_argument("--steps", type=positive_int, default=None, help="gradient steps (default: the preset's)")
    p.add_argument("--batch-size", type=int_at_least(2), default=None, help="batch size (default: the preset's)")
    p.add_argument("--seeds", default="0", type=seed_list, help="comma-separated seeds or ranges (0-7)")
    p.add_argument("--vectorize", action="store_true",
                   help="train each method's seeds as one batched model (probe.vectorized); every seed still "
                        "writes its own run directory")
    p.add_argument("--compile", action="store_true", help="run the training loss through torch.compile (opt-in)")
    p.add_argument("--k", type=positive_int, default=None, help="segment horizon k (default: the env family's)")
    p.add_argument("--tau", type=positive_float, default=None, help="InfoNCE temperature (default: the env family's)")
    p.add_argument("--surface", action="store_true", help="goal s_{t+k} only, instead of interior goals i ~ U{1..k}")
    p.add_argument("--drop-xy", action="store_true",
                   help="φ without the observation's global (x, y) (maze envs); trains into <method>-drop-xy/")
    p.add_argument("--preset", default="cpu", choices=config.PRESETS,
                   help="cpu: the measured CPU budget; paper: 1M steps at batch 1024")
    p.add_argument("--precision", default=None, choices=("fp32", "bf16"),
                   help="forward-pass precision (default: the config's; bf16 = autocast, fp32 weights)")
    p.add_argument("--jobs", type=positive_int, default=min(2, os.cpu_count() or 1),
                   help="runs trained at once (with --vectorize: methods), each in its own process with "
                        "cores/jobs torch threads")
    add_run_options(p)


def resolve_methods(text: str) -> list[str]:
    """Validate a comma-separated method list against the trained methods."""
    methods = parse_list(text, "method")
    unknown = [m for m in methods if m not in TRAINED_METHODS]
    if unknown:
        raise ProbeError(f"unknown method {unknown[0]!r}: choose from {', '.join(TRAINED_METHODS)}")
    return methods


def run(args) -> int:
    """Train every requested method and seed; print final losses."""
    from probe.run_config import build_run_config, resolve_run_dataset
    from probe.runs import final_losses, run_dir

    methods = list(dict.fromkeys(resolve_methods(args.methods)))  # carl,carl is one run
    seeds = list(dict.fromkeys(args.seeds))  # checked by seed_list; a repeated seed is one run
    ref, family_name = resolve_run_dataset(args.env, args.dataset, progress=not args.no_progress)
    train_data = datasets.load_dataset(ref.train_path)
    val_data = datasets.load_dataset(ref.val_path) if ref.val_path else None
    if val_data is None:
        print(f"warning: no validation file beside {ref.train_path}; no validation loss will be logged")
    overrides = {key: value for key, value in (("steps", args.steps), ("batch_size", args.batch_size), ("k", args.k),
                                               ("tau", args.tau), ("precision", args.precision)) if value is not None}
    if args.surface:
        overrides["interior"] = False
    # One config per method differs only in the seed; the method itself is not a config key.
    base = build_run_config("method", methods[0], ref, family_name, seed=seeds[0], preset=args.preset,
                            overrides=overrides)
    arm = "{}"
    if args.drop_xy:  # set only when asked, so runs made before the key existed still resume
        drop_xy.check_family(datasets.env_family(family_name))
        base["drop_xy"], arm = True, "{}-drop-xy"
    print(f"dataset {ref.name} ({ref.source}): {len(train_data['observations'])} steps from {ref.train_path}")
    SegmentIndex(train_data, base["k"], base["stride"])  # a k longer than every trajectory fails here, not in a worker
    tasks = [(method, seed) for seed in seeds for method in methods]
    directories = [run_dir(Path(args.out), ref.name, arm.format(m), s) for m, s in tasks]
    progress = not args.no_progress
    # one unit of work: (method, its seeds) batched with --vectorize, else (method, [seed])
    units = [(m, seeds) for m in methods] if args.vectorize else [(m, [s]) for m, s in tasks]
    jobs = max(1, min(args.jobs, len(units)))
    unit_dirs = [[run_dir(Path(args.out), ref.name, arm.format(m), s) for s in ss] for m, ss in units]
    if jobs == 1:
        unit_times = [_train_one(m, base, ss, d, train_data, val_data, progress, args.device, None, args.compile)
                      for (m, ss), d in zip(units, unit_dirs)]
    else:
        threads = max(1, (os.cpu_count() or 1) // jobs)
        with ProcessPoolExecutor(jobs, mp_context=get_context("spawn"), initializer=_worker_init,
                                 initargs=(threads,)) as pool:
            futures = [pool.submit(_train_one, m, base, ss, d, None, None, progress, args.device, i % jobs, args.compile)
                       for i, ((m, ss), d) in enumerate(zip(units, unit_dirs))]
            unit_times = [f.result() for f in futures]
    by_run = {(m, s): t for (m, ss), t in zip(units, unit_times) for s in ss}
    times = [by_run[task] for task in tasks]
    rows = [{"method": arm.format(m), "seed": s, "loss": loss_kind(m, base), **final_losses(d), "this_run_s": t}
            for (m, s), d, t in zip(tasks, directories, times)]
    written = directories
    print("\nwrote:")
    for d in written:
        print(f"  {d}/{{config.json, checkpoint.pt, metrics.jsonl}}")
    print()
    print_table(rows, ["method", "seed", "loss", "step", "train_loss", "val_loss", "wall_s", "this_run_s"])
    print(f"loss: InfoNCE (nats; chance ln(batch) = ln {base['batch_size']}) for the CARL variants, action regression "
          f"(MSE) for the IDMs: the two columns do not compare across kinds. dataset {ref.name} ({ref.source}), "
          f"{len(train_data['observations'])} steps")
    return 0


def loss_kind(method: str, cfg: dict) -> str:
    """The training loss of a method, for the summary table: InfoNCE or an MSE regression (with its reduction)."""
    return "InfoNCE" if method.endswith("carl") else f"MSE ({cfg.get('idm_reduction', 'mean')})"


def _worker_init(threads: int) -> None:
    """A spawn worker: dies with its parent (probe.runs.die_with_parent), ``threads`` torch threads."""
    import torch

    from probe.runs import die_with_parent

    die_with_parent()

    torch.set_num_threads(threads)


def _train_one(method, cfg, seeds, directories, train_data, val_data, progress, device, position, compile) -> float:
    """Train one method for ``seeds`` (one seed alone, several as one batched model), in this process or a
    worker, which loads the data itself; wall seconds."""
    from probe.train import train_method, train_method_seeds

    if train_data is None:
        train_data = datasets.load_dataset(cfg["dataset_path"])
        val_path = datasets.val_path_for(cfg["dataset_path"])
        val_data = datasets.load_dataset(val_path) if val_path.exists() else None
    start = time.perf_counter()
    if len(seeds) == 1:
        train_method(method, train_data, val_data, dict(cfg, seed=seeds[0]), directories[0], progress=progress,
                     device=device, position=position, compile=compile)
    else:
        train_method_seeds(method, train_data, val_data, cfg, seeds, directories, progress=progress, device=device,
                           compile=compile)
    return round(time.perf_counter() - start, 1)
