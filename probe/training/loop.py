"""The one training loop: :func:`train` builds and trains (or resumes) one seed, or N seeds as one batched model.

What is trained, a CARL-style method or a hierarchical agent, is a :class:`probe.training.trainables.Trainable`
chosen from the run's spec (:mod:`probe.config.schema`): it builds each seed's model and its batch samplers,
names the identity keys a checkpoint must agree on and what runs after each step. One seed takes the plain
step (:class:`probe.training.steps.PlainStep`; the agents' target update is its ``after_step``), N seeds the
vmapped one (:class:`probe.training.seed_stack.StackedStep`); resuming, metrics, checkpoints and progress
are the same code for both. Runs are laid out and checkpointed by :mod:`probe.training.runs`. Rerunning
with more steps resumes from the checkpoint (model, optimiser, step, sampler RNG state); the same seed gives
bit-identical checkpoints on CPU.

A training step never waits for the device: the losses return detached tensors in
``info``, and the loop converts them to floats only when it writes a metrics row (every
``TRAIN_LOG_INTERVAL`` steps, at validation and at the last step).
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from probe.config import schema
from probe.core.devices import prepare
from probe.core.errors import ProbeError
from probe.core.runtime import DEFAULT_RUNTIME, Runtime
from probe.data.observations import observation_sizes
from probe.training.runs import check_finite_row, release_run, resume_run, save_run
from probe.training.seed_stack import StackedStep
from probe.training.steps import PRECISIONS, PlainStep, autocast, make_optimizer, validation_loss, window_means
from probe.training.trainables import Trainable, trainable_for

__all__ = ["PRECISIONS", "TRAIN_LOG_INTERVAL", "VAL_SEED_OFFSET", "autocast", "make_optimizer", "train",
           "validation_loss", "window_means"]

TRAIN_LOG_INTERVAL = 50  # steps between train-loss records in metrics.jsonl
VAL_SEED_OFFSET = 10_000  # the validation batches are drawn with seed + this (fixed for the whole run)


def _check_seeds(models: list, cfgs: list[dict], directories: list[Path]) -> None:
    """ProbeError unless there is one model, config and directory per seed, the configs equal but for the seed."""
    n = len(models)
    if n == 0 or not (n == len(cfgs) == len(directories)):
        raise ProbeError("fit_runs needs one model, config and run directory per seed")
    shared = {k: v for k, v in cfgs[0].items() if k != "seed"}
    for cfg in cfgs[1:]:
        other = {k: v for k, v in cfg.items() if k != "seed"}
        if other != shared:
            diff = sorted(k for k in set(other) | set(shared) if other.get(k) != shared.get(k))
            raise ProbeError(f"vectorised seeds must share their settings; they differ in {', '.join(diff[:3])}")


def _resume(models, opts, rngs, cfgs, directories, identity_keys) -> tuple[int, list[list[dict]]]:
    """Every seed's run resumed (:func:`probe.training.runs.resume_run`); the common step and the
    metrics rows per seed. On any error every run directory's lock is released."""
    try:
        resumed = [resume_run(d, c, m, o, r, identity_keys) for m, o, r, c, d in zip(models, opts, rngs, cfgs,
                                                                                      directories)]
        steps = [s for s, _ in resumed]
        if len(set(steps)) > 1:
            raise ProbeError(f"the seeds' runs are at different steps ({', '.join(map(str, steps))}); resume them "
                             "without --vectorize, or remove the runs that are ahead")
    except BaseException:
        for directory in directories:
            release_run(directory)
        raise
    return steps[0], [m for _, m in resumed]


class _Progress:
    """The tqdm bar on a terminal, or one plain line per validation in a log file (no escape codes)."""

    def __init__(self, name: str, total: int, step: int, progress: bool, position: int | None):
        self.name, self.total = name, total
        self.plain = progress and not sys.stderr.isatty()
        self.bar = tqdm(total=total, initial=step, desc=name, unit="step", disable=not progress or self.plain,
                        dynamic_ncols=True, position=position, leave=position is None)

    def show(self, step: int, rows: list[dict], metrics: list[list[dict]]) -> None:
        """The bar's postfix (each seed's train loss and latest val loss); the plain line at a validation."""
        def last_val(rows_of_seed):
            val = next((m["val_loss"] for m in reversed(rows_of_seed) if m.get("val_loss") is not None), None)
            return f"{val:.4f}" if val is not None else "-"

        loss = " ".join(f"{row.get('train_loss', float('nan')):.4f}" for row in rows)
        val = " ".join(last_val(m) for m in metrics)
        self.bar.set_postfix(loss=loss, val=val)
        if self.plain and "val_loss" in rows[0]:  # one line per validation, not per log row
            print(f"{self.name}: step {step}/{self.total} loss {loss} val {val}", flush=True)


def _fit(models: list[torch.nn.Module], samplers: tuple[Callable, Callable | None], cfgs: list, directories: list[Path],
         trainable: Trainable, runtime: Runtime, desc: str | None) -> list[dict]:
    """Train (or resume) seed i's ``models[i]`` to ``cfgs[i]['steps']`` in ``directories[i]``; each seed's final
    metrics row. One seed is the plain case; N seeds train as one batched model (:mod:`probe.training.seed_stack`).

    ``model.loss(batch)`` returns ``(loss, info)``, ``info`` a dict of detached 0-d tensors with the total as
    ``info['loss']``. ``samplers``: ``sample_batch(i, rng, step)`` draws seed i's training batch of step ``step``
    (0-based) from its sampler RNG (seeded by its ``cfg['seed']``, checkpointed); ``sample_val(i, rng)`` one of its
    ``cfg['eval_batches']`` fixed validation batches (or None: no validation loss). One seed: the trainable's
    ``after_step`` runs after every optimiser step (the agents' target update). N seeds: its ``target_pairs`` are
    soft-updated at ``cfg['tau_target']`` instead; the configs must agree on everything but the seed, and the
    runs must be at the same step. A resumed checkpoint must agree on the trainable's ``identity_keys``
    (:func:`probe.training.runs.check_identity`). Train losses are window means over ``TRAIN_LOG_INTERVAL``
    steps; the validation loss is computed in fp32 and eval mode. ``runtime``: the device (set up by
    :func:`probe.core.devices.prepare`: TF32 on CUDA), torch.compile of the loss, the progress bar.
    """
    sample_batch, sample_val = samplers
    directories = [Path(d) for d in directories]
    _check_seeds(models, cfgs, directories)
    n, cfg0 = len(models), cfgs[0]
    precision = autocast(cfg0, runtime.device)  # checks cfg['precision'] before the run directory is touched
    prepare(runtime.device)
    stepper = PlainStep(models[0], precision, trainable.after_step(models[0]), runtime.compile) if n == 1 else \
        StackedStep(models, precision, cfg0, trainable.target_pairs(models[0]), runtime.compile)
    opts = [make_optimizer(m.parameters(), c) for m, c in zip(models, cfgs)]
    rngs = [np.random.default_rng(c["seed"]) for c in cfgs]
    step, metrics = _resume(models, opts, rngs, cfgs, directories, trainable.identity_keys)
    total = int(cfg0["steps"])
    last = [m[-1] if m else {"step": step} for m in metrics]
    bar = None
    try:
        if step >= total:
            return last
        val_batches = _validation_batches(sample_val, cfgs)
        if step == 0:
            for i in range(n):
                metrics[i].append({"step": 0, "val_loss": validation_loss(models[i], val_batches[i]), "wall_s": 0.0,
                                   "cpu_s": 0.0})
        stepper.start(opts)
        clock = _Clock(metrics[0], step, last)
        for model in models:
            model.train()
        bar = _Progress(desc or _name(cfg0, n), total, step, runtime.progress, runtime.position)
        window: list[dict] = []
        while step < total:
            window.append(stepper.step([sample_batch(i, rngs[i], step) for i in range(n)]))
            step += 1
            bar.bar.update(1)
            rows, window, checkpoint = _step_rows(step, total, window, stepper, models, val_batches, cfg0)
            if rows[0] is not None:
                clock.record(rows, step, metrics, directories)
                bar.show(step, rows, metrics)
            if checkpoint:
                for i in range(n):
                    save_run(directories[i], models[i], opts[i], rngs[i], step, cfgs[i], metrics[i])
    finally:
        if bar is not None:
            bar.bar.close()
        for directory in directories:
            release_run(directory)
    return [m[-1] for m in metrics]


def _step_rows(step: int, total: int, window: list[dict], stepper, models: list, val_batches: list,
               cfg0) -> tuple[list[dict | None], list[dict], bool]:
    """After optimiser step ``step``: each seed's metrics row (None when the step logs nothing; the train-loss
    window means every ``TRAIN_LOG_INTERVAL`` steps, the validation loss every ``eval_interval``), the window
    left to average, and whether the step checkpoints. The device is synchronised before a validation or a
    checkpoint, never otherwise."""
    rows: list[dict | None] = [None] * len(models)
    if step % TRAIN_LOG_INTERVAL == 0 or step == total:
        rows = [{"step": step, "train_loss": m.pop("loss"), **{f"train_{k}": v for k, v in m.items()}}
                for m in stepper.means(window)]
        window = []
    validate = step % cfg0["eval_interval"] == 0 or step == total
    checkpoint = step % cfg0["checkpoint_interval"] == 0 or step == total
    if validate or checkpoint:
        stepper.sync()
    if validate:
        rows = [dict(r or {"step": step}, val_loss=validation_loss(models[i], val_batches[i]))
                for i, r in enumerate(rows)]
    return rows, window, checkpoint


def _validation_batches(sample_val, cfgs: list[dict]) -> list[list[dict]]:
    """Seed i's fixed validation batches, drawn from its own generator (seed + ``VAL_SEED_OFFSET``)."""
    batches: list[list[dict]] = [[] for _ in cfgs]
    if sample_val is not None:
        for i, cfg in enumerate(cfgs):
            val_rng = np.random.default_rng(VAL_SEED_OFFSET + cfg["seed"])
            batches[i] = [sample_val(i, val_rng) for _ in range(cfg["eval_batches"])]
    return batches


class _Clock:
    """Wall and CPU seconds of a run, continued from its last metrics row when it resumes."""

    def __init__(self, rows: list[dict], step: int, last: list[dict]):
        self.wall0 = rows[-1].get("wall_s", 0.0) if rows else 0.0
        self.cpu0 = rows[-1].get("cpu_s", 0.0) if rows else 0.0
        self.last = last
        self.t0, self.c0 = time.perf_counter(), time.process_time()

    def record(self, rows: list[dict], step: int, metrics: list[list[dict]], directories: list[Path]) -> None:
        """Check each seed's row (:func:`probe.training.runs.check_finite_row`), time it, append it to its metrics."""
        elapsed = time.perf_counter() - self.t0
        for i, row in enumerate(rows):
            check_finite_row(row, directories[i])  # the logged window means: no extra host sync
            row["wall_s"] = round(self.wall0 + elapsed, 3)
            row["cpu_s"] = round(self.cpu0 + time.process_time() - self.c0, 3)  # all threads' CPU time
            row["steps_per_s"] = round((step - self.last[i]["step"]) / max(elapsed, 1e-9), 2)
            metrics[i].append(row)


def _name(cfg0, n: int) -> str:
    """The progress bar's name: ``carl seed0``, ``hiql seed0``, ``carl x4 seeds``."""
    return f"{cfg0['method']} seed{cfg0['seed']}" if n == 1 else f"{cfg0['method']} x{n} seeds"


def _sized(cfg, train_data: dict) -> schema.RunSpec:
    """``cfg`` as its spec, with ``method`` (an agent's is its name) and the dataset's observation and action
    sizes (appended, in the order config.json has always had them)."""
    sized = dict(cfg)
    sized["method"] = schema.run_name(sized)  # an agent's is its name (appended, as it has always been)
    sized.update(observation_sizes(train_data["observations"].shape), action_dim=int(train_data["actions"].shape[1]))
    return schema.from_json(sized, f"the {sized.get('method')} run config")


def train(cfgs: list, directories: list[Path], train_data: dict, val_data: dict | None = None,
          runtime: Runtime = DEFAULT_RUNTIME, *, trainable: Trainable | None = None, desc: str | None = None,
          aux_data: dict | None = None) -> list[dict]:
    """Train (or resume) one run per config of ``cfgs`` (one per seed) into ``directories``; each run's final
    metrics row. One config trains alone; several train as one batched model (:mod:`probe.training.seed_stack`),
    each seed writing the run its own call would write (same initialisation, batches and checkpoint format).

    A config is a :class:`probe.config.schema.RunSpec` or a mapping of one (a method's names its ``method``, an
    agent's its ``agent``), with the dataset identity, ``seed`` and every hyperparameter of
    :mod:`probe.config.defaults`; the observation and action sizes come from ``train_data``. Each seed's model is
    built right after ``torch.manual_seed(cfg['seed'])`` by ``trainable`` (default: the spec's,
    :func:`probe.training.trainables.trainable_for`). ``aux_data``: a dataset an agent's auxiliary objective draws
    its segments from instead of ``train_data`` (the five-rooms experiment; its identity belongs in the config).
    Resuming restores the model (an agent's target heads included), the optimiser, the step and the sampler's
    RNG, so an interrupted run ends bit-identical to an uninterrupted one.
    """
    specs = [_sized(c, train_data) for c in cfgs]
    trainable = trainable or trainable_for(specs[0])
    models = []
    for cfg in specs:
        torch.manual_seed(cfg["seed"])
        models.append(trainable.build(cfg).to(runtime.device))
    samplers = trainable.samplers(train_data, val_data, specs, models, runtime.device, aux_data)
    return _fit(models, samplers, specs, directories, trainable, runtime, desc)
