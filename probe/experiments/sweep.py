"""``probe sweep``: run every trial of a spec (:mod:`probe.experiments.sweep_spec`) as Ray tasks.

Why Ray core tasks rather than Ray Tune: a sweep here is a fixed grid of independent
trials with no search algorithm, scheduler or early stopping, and each trial already is an
ordinary, resumable run directory (:mod:`probe.training.runs`). Tune would add a second experiment
state and checkpoint layout beside ours; one ``@ray.remote(num_cpus=1)`` task per trial
gives the same local and cluster execution (``ray.init(address=...)``) with nothing to
keep in sync.

Per trial (:func:`run_trials`, plain Python, usable without Ray): train to each evaluation
step in turn (resuming the run's checkpoint), evaluate at that step into
``eval_step<N>.json``, and write ``trial.json`` when the budget is reached. A rerun skips
trials whose ``trial.json`` records the same trial key, resumes the others from their
checkpoints, and gives the same files as an uninterrupted sweep. With ``results`` set, each
finished trial's small files (config, metrics, evaluations, trial.json) are copied there, so
that a study can be committed and resumed on a fresh machine from them alone.
"""

from __future__ import annotations

import dataclasses
import json
import os
import sys
import time
from pathlib import Path

from probe.config.defaults import AGENTS
from probe.core import devices
from probe.core import io as pio
from probe.core.errors import ProbeError
from probe.data import datasets
from probe.experiments.ray_cluster import error_line, probe_root, shadowed_pythonpath, start_ray, stop_ray
from probe.experiments.sweep_spec import SweepSpec, Trial, trial_key
from probe.training.run_config import build_run_config, resolve_run_dataset

SMALL_FILES = ("config.json", "metrics.jsonl", "trial.json")  # plus eval_step*.json
LOST_WORKER_ATTEMPTS = 4  # attempts of a trial whose worker or node is lost (the first included)
LOST_LOCK_WAIT_S = 60.0  # how long a resubmitted trial waits for the lost worker's run lock


def dataset_for(spec: SweepSpec, progress: bool = True) -> tuple[datasets.DatasetRef, str]:
    """The spec's dataset (generated once when it is the default pointmaze and missing) and its family name."""
    return resolve_run_dataset(spec.env, spec.dataset, progress)


def trial_dir(trial: Trial, dataset_name: str) -> Path:
    """``<out>/<dataset>/<arm>/seed<S>``: an ordinary run directory."""
    return trial.spec.out / dataset_name / trial.arm.name / f"seed{trial.seed}"


def trial_config(trial: Trial, ref: datasets.DatasetRef, family_name: str, sha256: str) -> dict:
    """The run config of a trial: the agent's or method's defaults, the spec's budget and overrides."""
    spec = trial.spec
    overrides = {"steps": spec.steps, "batch_size": spec.batch_size, **spec.overrides, **trial.arm.overrides}
    return build_run_config(trial.arm.target, ref, family_name, seed=trial.seed, preset=spec.preset,
                            overrides=overrides, sha256=sha256, where=f"arm {trial.arm.name!r}")


def _read_record(path: Path) -> dict | None:
    """The JSON object in a trial's ``path`` (trial.json, eval_step<N>.json), or None when it is missing, torn or
    not an object (the trial redoes that part). ProbeError for a symlink, a FIFO, a device, a directory or a file
    that is not text (:func:`probe.core.io.read_text_bounded`): nothing then runs that would replace it."""
    if not pio.check_regular(path):
        return None
    try:
        record = json.loads(pio.read_text_bounded(path))
    except ValueError:
        return None
    return record if isinstance(record, dict) else None


def _done_record(directory: Path) -> dict | None:
    """The trial.json of a finished trial in ``directory`` (any key), or None (missing, unreadable, unfinished)."""
    record = _read_record(directory / "trial.json")
    return record if record is not None and record.get("status") == "done" else None


def _finished(directory: Path, key: dict) -> dict | None:
    record = _done_record(directory)
    return record if record is not None and record.get("key") == key else None


def finished_trial(trial: Trial, dataset_name: str, sha256: str, results: Path | None) -> dict | None:
    """The trial.json of a finished trial with this key (in the run directory or the results copy), or None."""
    key = trial_key(trial, sha256)
    for root in [trial.spec.out / dataset_name] + ([results] if results is not None else []):
        record = _finished(root / trial.arm.name / f"seed{trial.seed}", key)
        if record is not None:
            return record
    return None


def changed_result(trial: Trial, sha256: str, results: Path | None) -> str | None:
    """Why ``results`` holds a finished trial for this arm and seed under another key (None if it does not).

    Such a copy is a committed result of another dataset or setting: the sweep would retrain the
    trial and overwrite it. A dataset regenerated on another CPU differs bit-for-bit (seen between
    an Intel and an AMD machine, studies/README.md), so its sha256, and every trial key, changes.
    """
    if results is None:
        return None
    directory = Path(results) / trial.arm.name / f"seed{trial.seed}"
    record = _done_record(directory)
    old, key = (record or {}).get("key"), trial_key(trial, sha256)
    if not isinstance(old, dict) or old == key:
        return None
    fields = [f"{k} ({str(old.get(k))[:12]} there, {str(key.get(k))[:12]} here)"
              for k in sorted(set(old) | set(key)) if old.get(k) != key.get(k)]
    return f"{directory} holds a finished trial whose key differs in {', '.join(fields)}"


def refuse_changed_results(trials: list[Trial], sha256: str, results: Path | None) -> None:
    """ProbeError (one line) when any trial's committed result under ``results`` has another key."""
    changed = [why for why in (changed_result(t, sha256, results) for t in trials) if why]
    if changed:
        more = f" (and {len(changed) - 1} more)" if len(changed) > 1 else ""
        raise ProbeError(f"{changed[0]}{more}; nothing ran: a sweep does not overwrite a finished result made under "
                         "another key. "
                         "Run on the dataset file they were made from (spec `dataset`), or give the spec "
                         "another `results` folder")


def _evaluate_step(trial: Trial, directory: Path, step: int) -> dict:
    """The evaluation record at ``step`` of a trial whose checkpoint is at that step."""
    from probe.training.runs import final_losses, load_agent

    spec = trial.spec
    if trial.arm.target not in AGENTS:  # an encoder method: its losses (nothing to roll out)
        return dict(final_losses(directory), step=step)
    from probe.core.runtime import Runtime
    from probe.evaluation.evaluate import EvalOptions, evaluate

    agent, cfg = load_agent(directory)
    if cfg["step"] != step:
        raise ProbeError(f"{directory}: checkpoint at step {cfg['step']}, expected {step}")
    tasks = list(spec.eval_tasks) if spec.eval_tasks else None
    options = EvalOptions(episodes=spec.eval_episodes, tasks=tasks, seed=spec.eval_seed)
    result = evaluate(agent, cfg["env_name"], options, Runtime(progress=False))
    return dict(result, step=step, agent=cfg["agent"], arm=trial.arm.name, train_seed=trial.seed)


def run_trials(trials: list[Trial], ref: datasets.DatasetRef, family_name: str, sha256: str, device: str = "cpu",
               results: Path | None = None) -> list[dict]:
    """Train and evaluate trials to their budget; their trial.json records, in order.

    One trial trains as an ordinary run. Several trials must be seeds of one arm: they train
    as one batched model (:func:`probe.training.loop.train_method_seeds` / ``train_agent_seeds``), each
    seed into its own run directory, and are evaluated one after the other at every step.
    """
    if len({(t.spec.name, t.arm.name) for t in trials}) != 1:
        raise ProbeError("trials trained together must be seeds of one arm of one sweep")
    keys = [trial_key(t, sha256) for t in trials]
    dirs = [trial_dir(t, ref.name) for t in trials]
    done = [_finished(d, k) for d, k in zip(dirs, keys)]
    todo = [i for i, record in enumerate(done) if record is None]
    if not todo:
        return done
    t0 = time.perf_counter()
    started = {i: checkpoint_step(dirs[i]) for i in todo}  # 0, or the checkpoint a resumed trial goes on from
    train_data = datasets.load_dataset(ref.train_path)
    val_data = datasets.load_dataset(ref.val_path) if ref.val_path else None
    spec, arm = trials[0].spec, trials[0].arm
    cfgs = {i: trial_config(trials[i], ref, family_name, sha256) for i in todo}
    evals: dict[int, dict] = {i: {} for i in todo}
    for step in spec.eval_steps():
        _train_to(step, arm, [cfgs[i] for i in todo], [dirs[i] for i in todo], train_data, val_data,
                  device)
        for i in todo:
            evals[i][step] = _evaluation_at(trials[i], dirs[i], step)
    for i in todo:
        done[i] = _finish(trials[i], dirs[i], keys[i], ref, evals[i], time.perf_counter() - t0, results, started[i])
    return done


def _train_to(step: int, arm, cfgs: list, dirs: list[Path], train_data: dict, val_data: dict | None,
              device: str) -> None:
    """Train one run, or several seeds as one batched model, to ``step``."""
    from probe.core.runtime import Runtime
    from probe.training.loop import train

    train([dict(cfg, steps=step, method=arm.target) for cfg in cfgs], dirs, train_data, val_data,
          Runtime(device, progress=False))


def _evaluation_at(trial: Trial, directory: Path, step: int) -> dict:
    """The trial's ``eval_step<step>.json``, evaluated now unless a matching one exists."""
    path = directory / f"eval_step{step}.json"
    record = _read_record(path)
    if record is None or record.get("step") != step or record.get("episodes_per_task", trial.spec.eval_episodes) \
            != trial.spec.eval_episodes:
        record = _evaluate_step(trial, directory, step)
        pio.write_json_atomic(path, record)
    return record


def _finish(trial: Trial, directory: Path, key: dict, ref: datasets.DatasetRef, evals: dict, seconds: float,
            results: Path | None, started: int = 0) -> dict:
    """Write a finished trial's trial.json (and its small files' copy under ``results``); the record.
    ``started``: the checkpoint step this session of the trial resumed from (``resumed_from_step``; 0: from
    scratch)."""
    from probe.training.runs import read_metrics

    rows = read_metrics(directory / "metrics.jsonl", trial.spec.steps)
    final = evals[trial.spec.steps]
    out = {"status": "done", "key": key, "arm": trial.arm.name, "target": trial.arm.target, "seed": trial.seed,
           "steps": trial.spec.steps, "batch_size": trial.spec.batch_size, "dataset": ref.name,
           "final": {k: final.get(k) for k in ("overall_success", "val_loss", "train_loss") if k in final},
           "train_wall_s": rows[-1].get("wall_s") if rows else None,
           "this_run_s": round(seconds, 2), "resumed_from_step": started, "run_dir": str(directory),
           "code": code_version(), "niceness": os.nice(0), "machine": devices.cpu_model(),
           "cpu_flags": devices.cpu_flags()}
    pio.write_json_atomic(directory / "trial.json", out)
    if results is not None:
        copy_small_files(directory, Path(results) / trial.arm.name / f"seed{trial.seed}")
    return out


def code_version() -> dict:
    """Where the running probe package lives and its git commit (None outside a git checkout)."""
    import subprocess

    root = probe_root()

    def git(*args: str) -> str | None:
        try:
            return subprocess.run(["git", "-C", str(root), *args], capture_output=True, text=True,
                                  timeout=10).stdout.strip()
        except (OSError, subprocess.SubprocessError):
            return None

    commit = git("rev-parse", "HEAD") or None
    # tracked files changed since that commit: a trial of a dirty tree did not run the commit it names
    changed = git("status", "--porcelain", "--untracked-files=no") if commit else None
    return {"root": str(root), "commit": commit, "dirty": bool(changed) if changed is not None else None}


def copy_small_files(directory: Path, dest: Path) -> None:
    """Copy a trial's config, metrics, evaluations and trial.json (not its checkpoint) to ``dest``."""
    names = [n for n in SMALL_FILES if pio.check_regular(directory / n)]
    names += sorted(p.name for p in directory.glob("eval_step*.json"))
    for name in names:
        pio.write_bytes_atomic(dest / name, pio.read_bytes_bounded(directory / name, pio.READ_CAPS["metrics"]))


def _ray_trials(trials: list[Trial], ref: datasets.DatasetRef, family_name: str, sha256: str, device: str,
                results: Path | None, attempt: int = 1) -> list[dict]:
    """A Ray task: one torch thread (Ray also sets OMP_NUM_THREADS to the task's one CPU). A resubmitted
    task (``attempt`` > 1, after its worker or node was lost) first waits for the lost worker's hold on each
    run directory to go (:func:`wait_for_run_lock`), then resumes from the checkpoints."""
    import torch

    torch.set_num_threads(1)
    os.environ.setdefault("MUJOCO_GL", "egl")
    if attempt > 1:
        for trial in trials:
            wait_for_run_lock(trial_dir(trial, ref.name), LOST_LOCK_WAIT_S)
    return run_trials(trials, ref, family_name, sha256, device, results)


def wait_for_run_lock(directory: Path, seconds: float) -> None:
    """Return once no process holds ``directory``'s run lock (``.lock``, :func:`probe.training.runs.lock_run`),
    or after ``seconds``: a worker on a lost node may hold it a little longer than its node's raylet
    lives. The training that follows takes the lock itself (and names a holder still there)."""
    import fcntl

    path = Path(directory) / ".lock"
    deadline = time.monotonic() + seconds
    while pio.check_regular(path):
        fd = os.open(path, os.O_RDONLY | os.O_NOFOLLOW)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            return
        except BlockingIOError:
            if time.monotonic() >= deadline:
                return
        finally:
            os.close(fd)
        time.sleep(0.5)


def checkpoint_step(directory: Path) -> int:
    """The step of the checkpoint in a run directory (0 when it has none)."""
    from probe.training.runs import load_checkpoint

    path = Path(directory) / "checkpoint.pt"
    return int(load_checkpoint(path)["step"]) if pio.check_regular(path) else 0


def task_groups(trials: list[Trial], vectorize: bool) -> list[list[Trial]]:
    """The Ray tasks of a sweep: one per trial, or with ``vectorize`` one per arm (its seeds as one batched model)."""
    if not vectorize:
        return [[t] for t in trials]
    by_arm: dict[str, list[Trial]] = {}
    for t in trials:
        by_arm.setdefault(t.arm.name, []).append(t)
    return list(by_arm.values())


def progress_line(name: str, total: int, done: int, failed: int, pending: int, slots: int, elapsed: float,
                  ran: int) -> str:
    """``sweep NAME: D/T done, R running, F failed, ETA …`` (ETA from this session's trials per second)."""
    eta = "-"
    if ran and pending:
        seconds = elapsed / ran * pending
        eta = f"{int(seconds // 3600)}h{int(seconds % 3600 // 60):02d}m" if seconds >= 3600 else \
            f"{int(seconds // 60)}m{int(seconds % 60):02d}s"
    return (f"sweep {name}: {done}/{total} done, {min(pending, slots)} running, {failed} failed, "
            f"{elapsed / 60:.1f} min elapsed, ETA {eta}")


def run_sweep(spec: SweepSpec, address: str | None = None, workers: int | None = None, device: str = "cpu",
              results: Path | None = None, progress: bool = True, vectorize: bool = False,
              dry_run: bool = False) -> dict:
    """Run every unfinished trial of ``spec`` on Ray; returns counts, each trial's record and each failure.

    ``address``: an existing Ray cluster (``auto`` inside a Slurm/Kubernetes allocation whose
    job script started ``ray start``); by default a local Ray instance with ``workers`` CPUs
    (default: every core), one trial per CPU. A trial that fails is reported with its error
    and does not stop the others. ``vectorize``: the unfinished seeds of each arm train as one
    batched model in one task (one CPU; worth it on a GPU, see bench/RESULTS.md), and a
    failure fails that arm's whole group. ``dry_run``: check the spec, the dataset and the
    committed results, and return what would run (``to_run``) without starting Ray.
    """
    import ray

    # Trials may run in another working directory (a local instance's workers run in a private one,
    # probe.experiments.ray_cluster), so every path they get is absolute.
    spec = dataclasses.replace(spec, out=_absolute(spec.out), results=_absolute(spec.results))
    results = _absolute(results) if results is not None else spec.results
    shadowed = shadowed_pythonpath(os.environ)
    if shadowed and progress:
        print(f"warning: {shadowed}", file=sys.stderr, flush=True)
    ref, family_name = dataset_for(spec, progress)
    ref = dataclasses.replace(ref, train_path=_absolute(ref.train_path), val_path=_absolute(ref.val_path))
    sha = pio.sha256_file(ref.train_path)
    trials = spec.trials()
    for trial in trials:  # check every trial's config before any runs
        trial_config(trial, ref, family_name, sha)
    dataset_name = ref.name
    records, failed = {}, {}
    todo = []
    for trial in trials:
        record = finished_trial(trial, dataset_name, sha, results)
        if record is not None:
            records[trial.label] = record
        else:
            todo.append(trial)
    refuse_changed_results(todo, sha, results)
    summary = {"spec": spec.name, "dataset": ref.name, "trials": len(trials), "skipped": len(records), "ran": 0}
    if dry_run:
        return dict(summary, done=len(records), failed={}, to_run=[t.label for t in todo],
                    records=[records[t.label] for t in trials if t.label in records])
    if todo:
        session = start_ray(address, workers)
        try:
            task = ray.remote(num_cpus=1, max_retries=0)(_ray_trials)

            def submit(group: list[Trial], attempt: int):
                return task.remote(group, ref, family_name, sha, device, results, attempt)

            slots = workers or int(ray.cluster_resources().get("CPU", 1))
            if progress:
                print(f"sweep {spec.name}: {len(trials)} trials, {len(records)} already finished, {len(todo)} to run "
                      f"on {slots} CPUs ({'Ray cluster at ' + address if address else 'local Ray'})", flush=True)
            summary["ran"] = _collect(submit, task_groups(todo, vectorize), records, failed,
                                      _Progress(spec.name, len(trials), slots, progress), ref.name)
        finally:
            stop_ray(session)
    summary.update(done=len(records), failed=failed,
                   records=[records[t.label] for t in trials if t.label in records])
    pio.write_json_atomic(spec.out / dataset_name / f"sweep-{spec.name}.json", summary)
    committed = None if results is None else Path(results) / f"sweep-{spec.name}.json"
    # A rerun with nothing left to run keeps the committed summary of the run that did the work.
    if committed is not None and (todo or not committed.exists()):
        pio.write_json_atomic(committed, {k: v for k, v in summary.items() if k != "records"})
    return summary


def _absolute(path: Path | None) -> Path | None:
    """``path`` made absolute against the working directory (links kept), or None."""
    return None if path is None else Path(os.path.abspath(path))


class _Progress:
    """The sweep's progress lines: name, trial count, slots, whether to print, and the session's clock."""

    def __init__(self, name: str, n_trials: int, slots: int, show: bool):
        self.name, self.n_trials, self.slots, self.show = name, n_trials, slots, show
        self.t0, self.ran = time.perf_counter(), 0

    def line(self, records: dict, failed: dict, pending: dict) -> None:
        """Print the progress line (when shown); ``pending`` maps each Ray task to its (group, attempt)."""
        if self.show:
            print(progress_line(self.name, self.n_trials, len(records), len(failed),
                                sum(len(g) for g, _ in pending.values()), self.slots,
                                time.perf_counter() - self.t0, self.ran), flush=True)


def lost_worker(exc: BaseException) -> bool:
    """Whether a task's error says its worker process or its node was lost (not that the trial failed): the
    node died, the worker crashed or was killed, or its actor died. Such a trial is resubmitted."""
    from ray import exceptions as rex

    return isinstance(exc, (rex.NodeDiedError, rex.WorkerCrashedError, rex.ActorDiedError))


def _resubmit_line(group: list[Trial], dataset_name: str, exc: BaseException, attempt: int) -> str:
    """What the sweep prints when it resubmits a group whose worker was lost: the error and where each
    trial resumes (the checkpoint's step, when this machine sees the run directory)."""
    steps = []
    for trial in group:
        try:
            steps.append(f"{trial.label} at step {checkpoint_step(trial_dir(trial, dataset_name))}")
        except (ProbeError, OSError):
            steps.append(f"{trial.label} at its checkpoint")
    return (f"lost the worker of {', '.join(t.label for t in group)} ({error_line(exc)}); resubmitted "
            f"(attempt {attempt} of {LOST_WORKER_ATTEMPTS}), resuming {', '.join(steps)}")


def _collect(submit, groups: list[list[Trial]], records: dict, failed: dict, progress: _Progress,
             dataset_name: str) -> int:
    """Submit each group (``submit(group, attempt)`` gives its Ray task) and wait for every one, filling
    ``records`` (by trial label) and ``failed`` (label: error line); returns how many trials finished. One
    failing trial (or group) never stops the others. A group whose worker or node is lost
    (:func:`lost_worker`) is submitted again, up to LOST_WORKER_ATTEMPTS attempts in all, and resumes from
    its checkpoints."""
    import ray

    pending = {submit(g, 1): (g, 1) for g in groups}
    finished = 0
    while pending:
        ready, _ = ray.wait(list(pending), num_returns=1, timeout=5.0)
        for ref_ in ready:
            group, attempt = pending.pop(ref_)
            try:
                out = ray.get(ref_)
            except Exception as exc:
                if lost_worker(exc) and attempt < LOST_WORKER_ATTEMPTS:
                    print(_resubmit_line(group, dataset_name, exc, attempt + 1), flush=True)
                    pending[submit(group, attempt + 1)] = (group, attempt + 1)
                    continue
                for trial in group:
                    failed[trial.label] = error_line(exc)
                    print(f"trial {trial.label} failed: {failed[trial.label]}", flush=True)
                out = []
            progress.ran += len(group)  # finished or failed: the ETA's rate counts both
            for trial, record in zip(group, out):
                records[trial.label] = record
                finished += 1
            progress.line(records, failed, pending)
    return finished
