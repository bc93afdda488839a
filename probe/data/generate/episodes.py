"""The generators' one episode pool: per-episode seeds, a resumable work dir, worker processes.

Each episode is a pure function of (seed, split, index) (:func:`episode_seed`), written
atomically to ``<out_dir>/<name>.work/<split>_<index>.npz`` when it finishes, so which worker
runs it, how many workers there are and whether the run was interrupted and resumed do not
change its bytes; the generator stacks the files in episode order. Episodes run in worker
processes (fresh interpreters) whose glibc uses its baseline libm (:data:`BASELINE_LIBM`), so that the CPU's
features do not pick the rounding of the ``exp``, ``sin``, ``cos`` ... that MuJoCo calls.
"""

from __future__ import annotations

import importlib
import json
import math
import os
import pathlib
import queue as queue_mod
import subprocess
import sys
import threading

import numpy as np
from tqdm import tqdm

from probe.core import io as pio
from probe.core.errors import ProbeError

# glibc's libm picks, per CPU at load time, an FMA+AVX2, FMA4, AVX or baseline (SSE2) variant of exp, log, pow,
# sin, cos, atan2 and others, and they round differently; MuJoCo's physics calls them (the humanoid's rotations
# do). A process started with these features masked runs the baseline variants, which every x86-64 CPU has: the
# bytes then depend on the glibc version, not the CPU (studies/README.md, "Machines and datasets").
BASELINE_LIBM = "glibc.cpu.hwcaps=-AVX2,-FMA,-AVX,-FMA4"
LIBM = f"glibc baseline variants in every worker (GLIBC_TUNABLES={BASELINE_LIBM})"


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
    """Create the work dir for a run with ``params``, or check that the one there holds the same run and remove
    the temp files of an episode whose write was killed (the episode itself is run again); ProbeError (nothing
    written) if it holds a run with other parameters."""
    work.mkdir(parents=True, exist_ok=True)
    params_path = work / "params.json"
    if params_path.exists():
        old = json.loads(params_path.read_text())
        if old != params:
            diff = sorted(k for k in set(old) | set(params) if old.get(k) != params.get(k))
            raise ProbeError(f"{work} holds a run with different parameters ({', '.join(diff)}); "
                             "use another --out or delete it")
        for stale in work.glob(".*.tmp"):  # the atomic writer's temp name: killed between its write and rename
            if stale.is_symlink() or stale.is_file():
                stale.unlink(missing_ok=True)
    else:
        pio.write_json_atomic(params_path, params)


def run_pool(job: dict, plan: list[tuple[str, int]], runner, *, workers: int, progress: bool,
             unit: str = "step", baseline_libm: bool = True, lengths: dict | None = None) -> None:
    """Run the episodes of ``plan`` that are not yet in ``job["work"]``.

    ``runner(job, tasks, on_steps)`` is a module-level function that runs ``tasks`` [(split, index)],
    writes each episode to :func:`episode_path` and calls ``on_steps(n)`` as it goes; ``job`` is
    JSON. ``workers`` worker processes with glibc's baseline libm take every ``workers``-th task;
    with ``baseline_libm=False`` and one worker the runner runs in this process, under this
    process' libm (the tests of the pool itself). One progress bar counts the steps of all of them:
    ``job["episode_steps"]`` per episode, or ``lengths[(split, index)]`` when episodes differ in length.
    """
    work = pathlib.Path(job["work"])
    todo = [t for t in plan if not episode_path(work, *t).exists()]
    if not todo:
        return
    def steps(tasks):
        return sum(lengths[t] for t in tasks) if lengths is not None else len(tasks) * job["episode_steps"]

    workers = max(1, min(int(workers), len(todo)))
    bar = None
    if progress:
        bar = tqdm(total=steps(plan), initial=steps(plan) - steps(todo), unit=unit,
                   desc=f"{job['name']} ({workers} worker{'s' * (workers > 1)})", dynamic_ncols=True, smoothing=0.05)
    try:
        if workers == 1 and not baseline_libm:
            runner(job, todo, bar.update if bar is not None else (lambda n: None))
        else:
            _run_processes(job, todo, runner, workers, bar, baseline_libm)
    finally:
        if bar is not None:
            bar.close()


_STEPS = "probe-episode-steps "  # a worker's progress line on its stdout: the prefix, then a step count


def worker_main() -> None:
    """A worker process' entry (``python -c``): read {runner, job, tasks} as JSON on stdin, run the
    runner, and report steps on stdout as ``probe-episode-steps N`` lines."""
    spec = json.loads(sys.stdin.read())
    module, name = spec["runner"].split(":")
    runner = getattr(importlib.import_module(module), name)
    parent = os.getppid()

    def on_steps(n):
        # An orphaned worker (parent killed) stops instead of racing a resumed run.
        if os.getppid() != parent:
            os._exit(3)
        print(f"{_STEPS}{int(n)}", flush=True)

    runner(spec["job"], [tuple(t) for t in spec["tasks"]], on_steps)


def worker_env(baseline_libm: bool = True) -> dict:
    """The environment of a worker process: this one's, with glibc's baseline libm appended to
    GLIBC_TUNABLES (a later setting of a tunable wins, so a user's own hwcaps cannot undo the mask)."""
    env = dict(os.environ)
    if baseline_libm:
        old = env.get("GLIBC_TUNABLES")
        env["GLIBC_TUNABLES"] = f"{old}:{BASELINE_LIBM}" if old else BASELINE_LIBM
    return env


def _pump(proc, out: queue_mod.Queue) -> None:
    """Forward a worker's progress lines to ``out`` (and any other output to this stdout)."""
    for line in proc.stdout:
        if line.startswith(_STEPS):
            out.put(int(line[len(_STEPS):]))
        else:
            sys.stdout.write(line)


def _run_processes(job: dict, todo: list, runner, workers: int, bar, baseline_libm: bool = True) -> None:
    # Fresh interpreters (not multiprocessing): their glibc reads GLIBC_TUNABLES at exec, and they never
    # re-import the caller's __main__, so a script needs no `if __name__ == "__main__"` guard.
    target = f"{runner.__module__}:{runner.__qualname__}"
    env = worker_env(baseline_libm)
    code = "from probe.data.generate.episodes import worker_main; worker_main()"
    progress: queue_mod.Queue = queue_mod.Queue()
    procs, pumps = [], []
    try:
        for w in range(workers):
            proc = subprocess.Popen([sys.executable, "-c", code], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                    env=env, text=True)
            procs.append(proc)
            proc.stdin.write(json.dumps({"runner": target, "job": job, "tasks": todo[w::workers]}))
            proc.stdin.close()
            pumps.append(threading.Thread(target=_pump, args=(proc, progress), daemon=True))
            pumps[-1].start()
        while any(t.is_alive() for t in pumps) or not progress.empty():
            try:
                n = progress.get(timeout=0.5)
            except queue_mod.Empty:
                continue
            if bar is not None:
                bar.update(n)
    except BaseException:
        for proc in procs:
            proc.terminate()
        raise
    finally:
        for proc in procs:
            try:
                proc.wait(timeout=5)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
    failed = [proc.returncode for proc in procs if proc.returncode]
    if failed:
        raise RuntimeError(f"{job['name']} generation worker failed (exit codes {failed}); rerun to resume")
