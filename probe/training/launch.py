"""The work behind ``probe train-ablations`` and ``probe train``, as library functions with typed options.

:func:`train_ablations` trains encoder methods (CARL and its ablations) over seeds, :func:`train_agents` a
hierarchical agent over seeds. Both resolve the dataset (the default pointmaze is generated once), build each
run's spec (:func:`probe.training.run_config.build_run_config`) and call the one loop
(:func:`probe.training.loop.train`). One unit of work is a method with one seed, or with ``vectorize`` a method
with all its seeds as one batched model; units run in this process, or with ``jobs`` > 1 in spawned worker
processes that load the data themselves and die with their parent.
"""

from __future__ import annotations

import dataclasses
import math
import os
import time
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context
from pathlib import Path
from typing import Callable

from probe.core.errors import ProbeError
from probe.core.runtime import DEFAULT_RUNTIME, Runtime
from probe.data import datasets
from probe.envs.ids import check_xy_family


@dataclasses.dataclass(frozen=True)
class AblationOptions:
    """What ``probe train-ablations`` trains (every None: the config's default for the family and preset)."""

    env: str | None = "pointmaze"  #: env short name or OGBench dataset name
    dataset: str | None = None  #: an OGBench-format .npz instead of the resolved one (its -val.npz beside it)
    methods: tuple[str, ...] = ()  #: the methods to train (empty: the four trained methods)
    seeds: tuple[int, ...] = (0,)  #: one run per seed
    steps: int | None = None  #: gradient steps
    batch_size: int | None = None  #: batch size
    k: int | None = None  #: segment horizon
    temperature: float | None = None  #: InfoNCE temperature τ
    precision: str | None = None  #: fp32, or bf16 autocast of the forward pass
    surface: bool = False  #: goal s_{t+k} only, instead of interior goals i ~ U{1..k}
    drop_xy: bool = False  #: φ without the observation's global (x, y); trains into <method>-drop-xy/
    preset: str = "cpu"  #: cpu (the measured CPU budget) or paper (1M steps at batch 1024)
    jobs: int = 1  #: runs (with vectorize: methods) trained at once, each in its own process
    vectorize: bool = False  #: each method's seeds as one batched model
    out: str | Path = "runs"  #: the runs directory

    def overrides(self) -> dict:
        """The config overrides these options ask for (the options left None ask for none)."""
        options = (("steps", self.steps), ("batch_size", self.batch_size), ("k", self.k),
                   ("temperature", self.temperature), ("precision", self.precision))
        out = {key: value for key, value in options if value is not None}
        if self.surface:
            out["interior"] = False
        return out


@dataclasses.dataclass(frozen=True)
class AgentOptions:
    """What ``probe train`` trains (every None: the agent's default for the dataset and preset)."""

    agent: str = "hiql"  #: hiql, hiql+carl, hgcbc, hgcbc+carl or hiql+<ablation>
    env: str | None = "pointmaze"  #: env short name or OGBench dataset name
    dataset: str | None = None  #: an OGBench-format .npz instead of the resolved one
    seeds: tuple[int, ...] = (0,)  #: one run per seed
    steps: int | None = None  #: gradient steps
    batch_size: int | None = None  #: batch size
    rep_dim: int | None = None  #: width of φ; a non-default width trains into <agent>-rep<N>/
    preset: str = "cpu"  #: cpu or paper
    vectorize: bool = False  #: the seeds as one batched model
    out: str | Path = "runs"  #: the runs directory


def loss_kind(method: str, cfg) -> str:
    """The training loss of a method, for the summary table: InfoNCE or an MSE regression (with its reduction)."""
    return "InfoNCE" if method.endswith("carl") else f"MSE ({cfg['idm_reduction']})"


def loss_legend(kinds: list[str], batch_size: int) -> str:
    """What the loss columns hold for the loss kinds in the table (:func:`loss_kind`), and only those."""
    parts = []
    if "InfoNCE" in kinds:
        parts.append(f"InfoNCE in nats for the CARL variants (chance: ln(batch) = ln {batch_size} = "
                     f"{math.log(batch_size):.2f})")
    if any(k.startswith("MSE") for k in kinds):
        parts.append("the mean squared error of the predicted actions for the IDMs")
    return "; ".join(parts) + ("; the two kinds do not compare" if len(parts) > 1 else "")


def _load(ref: datasets.DatasetRef, log: Callable[[str], None]) -> tuple[dict, dict | None]:
    """The train and -val arrays of ``ref``, and the dataset line every training command prints first."""
    train_data = datasets.load_dataset(ref.train_path)
    val_data = datasets.load_dataset(ref.val_path) if ref.val_path else None
    log(f"dataset {ref.name} ({ref.source}): {len(train_data['observations'])} steps from {ref.train_path}")
    if val_data is None:
        log(f"warning: no validation file beside {ref.train_path}; no validation loss will be logged")
    return train_data, val_data


def resolve_methods(methods: tuple[str, ...] | list[str]) -> list[str]:
    """``methods`` checked against the trained methods, repeats dropped (carl,carl is one run); empty: all four."""
    # torch and the models (~0.7 s) only once training starts: the options import without them
    from models import TRAINED_METHODS

    chosen = list(dict.fromkeys(methods or TRAINED_METHODS))
    unknown = [m for m in chosen if m not in TRAINED_METHODS]
    if unknown:
        raise ProbeError(f"unknown method {unknown[0]!r}: choose from {', '.join(TRAINED_METHODS)}")
    return chosen


def train_ablations(options: AblationOptions, runtime: Runtime = DEFAULT_RUNTIME,
                    log: Callable[[str], None] = print) -> dict:
    """Train every method of ``options`` for every seed into ``<out>/<dataset>/<method>/seed<S>``.

    Returns ``{"ref", "steps" (of the train file), "base" (the shared spec), "rows"}``, a row per run: the
    method's directory name, seed, loss kind, final losses (``wall_s``: its training seconds over all its
    sessions), ``this_run_s`` (this call's seconds for its unit) and ``directory``.
    """
    # torch and the models (~0.7 s) only once training starts: the options import without them
    from probe.data.segments import SegmentIndex
    from probe.training.run_config import build_run_config, resolve_run_dataset

    methods = resolve_methods(options.methods)
    seeds = list(dict.fromkeys(options.seeds))
    ref, family_name = resolve_run_dataset(options.env, options.dataset, progress=runtime.progress)
    train_data, val_data = _load(ref, log)
    # One config per method differs only in the seed; the method itself is not a config key.
    base = build_run_config(methods[0], ref, family_name, seed=seeds[0], preset=options.preset,
                            overrides=options.overrides())
    arm = "{}"
    if options.drop_xy:  # set only when asked, so runs made before the key existed still resume
        check_xy_family(datasets.env_family(family_name))
        base, arm = base.replace(drop_xy=True), "{}-drop-xy"
    SegmentIndex(train_data, base["k"], base["stride"])  # a k longer than every trajectory fails here, not in a worker
    plan = _Plan(methods, seeds, base, Path(options.out), ref.name, arm, options.jobs, options.vectorize)
    return {"ref": ref, "steps": len(train_data["observations"]), "base": base,
            "rows": _train_plan(plan, train_data, val_data, runtime)}


def train_agents(options: AgentOptions, runtime: Runtime = DEFAULT_RUNTIME, log: Callable[[str], None] = print) -> dict:
    """Train (or resume) ``options.agent`` for every seed into ``<out>/<dataset>/<arm>/seed<S>`` (the arm is the
    agent, with ``-rep<N>`` for a non-default ``rep_dim``). Returns ``{"ref", "arm", "rows"}``, a row per seed:
    ``seed``, ``directory`` and ``this_run_s``."""
    # torch and the models (~0.7 s) only once training starts: the options import without them
    from probe.training.loop import train
    from probe.training.run_config import agent_arm, build_run_config, resolve_run_dataset
    from probe.training.runs import run_dir

    seeds = list(dict.fromkeys(options.seeds))
    ref, name = resolve_run_dataset(options.env, options.dataset, progress=runtime.progress)
    arm, overrides = agent_arm(options.agent, options.rep_dim, name, options.preset)
    overrides.update({k: v for k, v in (("steps", options.steps), ("batch_size", options.batch_size))
                      if v is not None})
    cfg = build_run_config(options.agent, ref, name, seed=seeds[0], preset=options.preset, overrides=overrides)
    train_data, val_data = _load(ref, log)
    directories = [run_dir(Path(options.out), ref.name, arm, s) for s in seeds]
    units = [seeds] if options.vectorize and len(seeds) > 1 else [[s] for s in seeds]
    rows, i = [], 0
    for unit in units:
        start = time.perf_counter()
        train([cfg.replace(seed=s) for s in unit], directories[i:i + len(unit)], train_data, val_data, runtime,
              desc=options.agent if len(unit) == 1 else None)
        seconds = round(time.perf_counter() - start, 1)
        rows += [{"seed": s, "directory": directories[i + j], "this_run_s": seconds} for j, s in enumerate(unit)]
        i += len(unit)
    return {"ref": ref, "arm": arm, "rows": rows}


@dataclasses.dataclass(frozen=True)
class _Plan:
    """The runs of :func:`train_ablations`: every (method, seed) under ``<out>/<dataset>/<arm.format(method)>``."""

    methods: list[str]
    seeds: list[int]
    base: object
    out: Path
    dataset_name: str
    arm: str
    jobs: int
    vectorize: bool


def _train_plan(plan: _Plan, train_data: dict, val_data: dict | None, runtime: Runtime) -> list[dict]:
    """Train every unit of ``plan`` (in this process, or in ``jobs`` spawned workers); one summary row per run."""
    # torch and the models (~0.7 s) only once training starts: the options import without them
    from probe.training.runs import final_losses, run_dir

    tasks = [(method, seed) for seed in plan.seeds for method in plan.methods]
    units = [(m, plan.seeds) for m in plan.methods] if plan.vectorize else [(m, [s]) for m, s in tasks]
    jobs = max(1, min(plan.jobs, len(units)))
    unit_dirs = [[run_dir(plan.out, plan.dataset_name, plan.arm.format(m), s) for s in ss] for m, ss in units]
    if jobs == 1:
        unit_times = [_train_one(m, plan.base, ss, d, train_data, val_data, runtime)
                      for (m, ss), d in zip(units, unit_dirs)]
    else:
        threads = max(1, (os.cpu_count() or 1) // jobs)
        with ProcessPoolExecutor(jobs, mp_context=get_context("spawn"), initializer=_worker_init,
                                 initargs=(threads,)) as pool:
            futures = [pool.submit(_train_one, m, dict(plan.base), ss, d, None, None, runtime.at(i % jobs))
                       for i, ((m, ss), d) in enumerate(zip(units, unit_dirs))]
            unit_times = [f.result() for f in futures]
    by_run = {(m, s): (d, t) for (m, ss), ds, t in zip(units, unit_dirs, unit_times) for s, d in zip(ss, ds)}
    return [{"method": plan.arm.format(m), "seed": s, "loss_kind": loss_kind(m, plan.base),
             **final_losses(by_run[(m, s)][0]), "this_run_s": by_run[(m, s)][1], "directory": by_run[(m, s)][0]}
            for m, s in tasks]


def _worker_init(threads: int) -> None:
    """A spawn worker: dies with its parent (probe.training.runs.die_with_parent), ``threads`` torch threads."""
    # torch and the models (~0.7 s) only once training starts: the options import without them
    import torch

    from probe.training.runs import die_with_parent

    die_with_parent()

    torch.set_num_threads(threads)


def _train_one(method, cfg, seeds, directories, train_data, val_data, runtime: Runtime) -> float:
    """Train one method for ``seeds`` (one seed alone, several as one batched model), in this process or a
    worker, which loads the data itself; wall seconds."""
    # torch and the models (~0.7 s) only once training starts: the options import without them
    from probe.training.loop import train

    if train_data is None:
        train_data = datasets.load_dataset(cfg["dataset_path"])
        val_path = datasets.val_path_for(cfg["dataset_path"])
        val_data = datasets.load_dataset(val_path) if val_path.exists() else None
    start = time.perf_counter()
    train([dict(cfg, seed=s, method=method) for s in seeds], directories, train_data, val_data, runtime)
    return round(time.perf_counter() - start, 1)
