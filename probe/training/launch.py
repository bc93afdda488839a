"""Training several encoder methods and seeds at once (the work behind ``probe train-ablations``).

One unit of work is a method with one seed, or with ``vectorize`` a method with all its seeds
as one batched model (:func:`probe.training.loop.train_method_seeds`). Units run in this process, or
with ``jobs`` > 1 in spawned worker processes that load the data themselves and die with
their parent.
"""

from __future__ import annotations

import math
import os
import time
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context
from pathlib import Path

from probe.data import datasets


def loss_kind(method: str, cfg: dict) -> str:
    """The training loss of a method, for the summary table: InfoNCE or an MSE regression (with its reduction)."""
    return "InfoNCE" if method.endswith("carl") else f"MSE ({cfg.get('idm_reduction', 'mean')})"


def loss_legend(kinds: list[str], batch_size: int) -> str:
    """What the loss columns hold for the loss kinds in the table (:func:`loss_kind`), and only those."""
    parts = []
    if "InfoNCE" in kinds:
        parts.append(f"InfoNCE in nats for the CARL variants (chance: ln(batch) = ln {batch_size} = "
                     f"{math.log(batch_size):.2f})")
    if any(k.startswith("MSE") for k in kinds):
        parts.append("the mean squared error of the predicted actions for the IDMs")
    return "; ".join(parts) + ("; the two kinds do not compare" if len(parts) > 1 else "")


def train_methods(methods: list[str], seeds: list[int], base: dict, train_data: dict, val_data: dict | None,
                  out: str | Path, dataset_name: str, arm: str = "{}", jobs: int = 1, vectorize: bool = False,
                  device: str = "cpu", compile: bool = False, progress: bool = True) -> list[dict]:
    """Train every (method, seed) into ``<out>/<dataset>/<arm.format(method)>/seed<S>``; one summary row each.

    ``base`` is the run config shared by every run (its seed is replaced); rows hold the
    method's directory name, seed, loss kind, final losses (with ``wall_s``, the run's training seconds over all
    its sessions) and ``this_run_s``, this call's seconds for the run's unit (data, model set-up, validation and
    checkpoints included; with ``vectorize``, all the method's seeds together).
    """
    from probe.training.runs import final_losses, run_dir

    tasks = [(method, seed) for seed in seeds for method in methods]
    units = [(m, seeds) for m in methods] if vectorize else [(m, [s]) for m, s in tasks]
    jobs = max(1, min(jobs, len(units)))
    unit_dirs = [[run_dir(Path(out), dataset_name, arm.format(m), s) for s in ss] for m, ss in units]
    if jobs == 1:
        unit_times = [_train_one(m, base, ss, d, train_data, val_data, progress, device, None, compile)
                      for (m, ss), d in zip(units, unit_dirs)]
    else:
        threads = max(1, (os.cpu_count() or 1) // jobs)
        with ProcessPoolExecutor(jobs, mp_context=get_context("spawn"), initializer=_worker_init,
                                 initargs=(threads,)) as pool:
            futures = [pool.submit(_train_one, m, base, ss, d, None, None, progress, device, i % jobs, compile)
                       for i, ((m, ss), d) in enumerate(zip(units, unit_dirs))]
            unit_times = [f.result() for f in futures]
    by_run = {(m, s): (d, t) for (m, ss), ds, t in zip(units, unit_dirs, unit_times) for s, d in zip(ss, ds)}
    return [{"method": arm.format(m), "seed": s, "loss_kind": loss_kind(m, base), **final_losses(by_run[(m, s)][0]),
             "this_run_s": by_run[(m, s)][1], "directory": by_run[(m, s)][0]} for m, s in tasks]


def _worker_init(threads: int) -> None:
    """A spawn worker: dies with its parent (probe.training.runs.die_with_parent), ``threads`` torch threads."""
    import torch

    from probe.training.runs import die_with_parent

    die_with_parent()

    torch.set_num_threads(threads)


def _train_one(method, cfg, seeds, directories, train_data, val_data, progress, device, position, compile) -> float:
    """Train one method for ``seeds`` (one seed alone, several as one batched model), in this process or a
    worker, which loads the data itself; wall seconds."""
    from probe.training.loop import train_method, train_method_seeds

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
