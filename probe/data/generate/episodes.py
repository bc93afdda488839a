"""The generators' one episode pool: per-episode seeds, a resumable work dir, worker processes.

Each episode is a pure function of (seed, split, index) (:func:`episode_seed`), written
atomically to ``<out_dir>/<name>.work/<split>_<index>.npz`` when it finishes, so which worker
runs it, how many workers there are and whether the run was interrupted and resumed do not
change its bytes; the generator stacks the files in episode order.
"""

from __future__ import annotations

import json
import math
import multiprocessing as mp
import os
import pathlib
import queue as queue_mod

import numpy as np

from probe.core import io as pio
from probe.core.errors import ProbeError


def episode_seed(seed: int, split: str, index: int) -> np.random.SeedSequence:
    """The seed sequence of one episode: a pure function of (seed, split, index)."""
    return np.random.SeedSequence([seed, 0 if split == "train" else 1, index])


def episode_plan(train_episodes: int, val_episodes: int) -> list[tuple[str, int]]:
    """Order in which episodes are run: validation episodes interleaved among the training
    ones, so a partial run has both splits."""
    order = []
    every = max(1, math.ceil(train_episodes / max(1, val_episodes)))
    v = 0
    for i in range(train_episodes):
        order.append(("train", i))
        if (i + 1) % every == 0 and v < val_episodes:
            order.append(("val", v))
            v += 1
    order.extend(("val", j) for j in range(v, val_episodes))
    return order


def episode_path(work: pathlib.Path, split: str, index: int) -> pathlib.Path:
    """File of one finished episode in the work dir."""
    return work / f"{split}_{index:05d}.npz"


def default_workers() -> int:
    """The CPU cores this process may run on (the default ``--workers``)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def open_work(work: pathlib.Path, params: dict) -> None:
    """Create the work dir for a run with ``params``, or check that the one there holds the same run;
    ProbeError (nothing written) if it holds a run with other parameters."""
    work.mkdir(parents=True, exist_ok=True)
    params_path = work / "params.json"
    if params_path.exists():
        old = json.loads(params_path.read_text())
        if old != params:
            diff = sorted(k for k in set(old) | set(params) if old.get(k) != params.get(k))
            raise ProbeError(f"{work} holds a run with different parameters ({', '.join(diff)}); "
                             "use another --out or delete it")
    else:
        pio.write_json_atomic(params_path, params)


def _worker(runner, job: dict, tasks: list, q) -> None:
    """Worker process: ``runner(job, tasks, on_steps)``, reporting steps on ``q``."""
    parent = os.getppid()

    def on_steps(n):
        # An orphaned worker (parent killed) stops instead of racing a resumed run.
        if os.getppid() != parent:
            os._exit(3)
        q.put(n)

    runner(job, tasks, on_steps)


def run_pool(job: dict, plan: list[tuple[str, int]], runner, *, workers: int, progress: bool,
             unit: str = "step") -> None:
    """Run the episodes of ``plan`` that are not yet in ``job["work"]``.

    ``runner(job, tasks, on_steps)`` is a module-level function that runs ``tasks`` [(split, index)],
    writes each episode to :func:`episode_path` and calls ``on_steps(n)`` as it goes. With one
    worker it runs in this process; else ``workers`` spawned processes take every ``workers``-th
    task. One progress bar counts the steps of all of them.
    """
    work = pathlib.Path(job["work"])
    todo = [t for t in plan if not episode_path(work, *t).exists()]
    if not todo:
        return
    steps = job["episode_steps"]
    workers = max(1, min(int(workers), len(todo)))
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(plan) * steps, initial=(len(plan) - len(todo)) * steps, unit=unit,
                   desc=f"{job['name']} ({workers} worker{'s' * (workers > 1)})", dynamic_ncols=True, smoothing=0.05)
    try:
        if workers == 1:
            runner(job, todo, bar.update if bar is not None else (lambda n: None))
        else:
            _run_processes(job, todo, runner, workers, bar)
    finally:
        if bar is not None:
            bar.close()


def _run_processes(job: dict, todo: list, runner, workers: int, bar) -> None:
    ctx = mp.get_context("spawn")
    q = ctx.Queue()
    procs = [ctx.Process(target=_worker, args=(runner, job, todo[w::workers], q), daemon=True)
             for w in range(workers)]
    for p in procs:
        p.start()
    try:
        while any(p.is_alive() for p in procs) or not q.empty():
            try:
                n = q.get(timeout=1.0)
            except queue_mod.Empty:
                continue
            if bar is not None:
                bar.update(n)
    except KeyboardInterrupt:
        for p in procs:
            p.terminate()
        raise
    finally:
        for p in procs:
            p.join(timeout=5)
    failed = [p.exitcode for p in procs if p.exitcode]
    if failed:
        raise RuntimeError(f"{job['name']} generation worker failed (exit codes {failed}); rerun to resume")
