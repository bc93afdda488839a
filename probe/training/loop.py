"""One training loop (:func:`fit_runs`) for one seed or N seeds, the four objectives and the agents.

:func:`train_runs` builds a run's models (one per seed, each from its own seed) and its batch
samplers (:func:`probe.training.samplers.build_samplers`) and calls :func:`fit_runs`;
:func:`train_method` / :func:`train_method_seeds` (train-ablations), :func:`train_agent` /
:func:`train_agent_seeds` (probe train) and the rooms φ-input variant
(:func:`probe.analysis.rooms.local_agent.train_local_agent`) are its callers. One seed takes
the plain step (:class:`probe.training.steps.PlainStep`; the agents' target update is its
``after_step``), N seeds the vmapped one (:class:`probe.training.seed_stack.StackedStep`);
resuming, metrics, checkpoints and progress are the same code for both. Runs are laid out and
checkpointed by :mod:`probe.training.runs`. Rerunning with more steps resumes from the
checkpoint (model, optimiser, step, sampler RNG state); the same seed gives bit-identical
checkpoints on CPU.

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

from models import build_method
from probe.core.devices import prepare
from probe.core.errors import ProbeError
from probe.data.segments import window_len
from probe.training.runs import (
    AGENT_IDENTITY_KEYS,
    IDENTITY_KEYS,
    build_agent_for,
    check_finite_row,
    release_run,
    resume_run,
    save_run,
)
from probe.training.samplers import build_samplers
from probe.training.seed_stack import StackedStep
from probe.training.steps import PRECISIONS, PlainStep, autocast, make_optimizer, validation_loss, window_means

__all__ = ["PRECISIONS", "TRAIN_LOG_INTERVAL", "VAL_SEED_OFFSET", "autocast", "fit", "fit_runs", "make_optimizer",
           "train_agent", "train_agent_seeds", "train_method", "train_method_seeds", "train_runs", "validation_loss",
           "window_means"]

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
        from tqdm import tqdm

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


def fit_runs(models: list[torch.nn.Module], sample_batch: Callable[[int, np.random.Generator, int], dict],
             sample_val: Callable[[int, np.random.Generator], dict] | None, cfgs: list[dict],
             directories: list[Path], identity_keys: tuple[str, ...], after_step: Callable[[], None] | None = None,
             target_pairs: list[tuple[str, str]] | None = None, progress: bool = True, desc: str | None = None,
             position: int | None = None, device: str = "cpu", compile: bool = False) -> list[dict]:
    """Train (or resume) seed i's ``models[i]`` to ``cfgs[i]['steps']`` in ``directories[i]``; each seed's final
    metrics row. One seed is the plain case; N seeds train as one batched model (:mod:`probe.training.seed_stack`).

    ``model.loss(batch)`` returns ``(loss, info)``, ``info`` a dict of detached 0-d tensors
    with the total as ``info['loss']``. ``sample_batch(i, rng, step)`` draws seed i's training
    batch of step ``step`` (0-based) from its sampler RNG (seeded by its ``cfg['seed']``,
    checkpointed); ``sample_val(i, rng)`` draws one of its ``cfg['eval_batches']`` fixed
    validation batches (or None: no validation loss). One seed: ``after_step()`` runs after every
    optimiser step (the agents' target update). N seeds: ``target_pairs`` are the (online, target)
    parameters soft-updated at ``cfg['tau_target']`` instead; the configs must agree on everything
    but the seed, and the runs must be at the same step. ``identity_keys``: the config entries a
    resumed checkpoint must agree on (:func:`probe.training.runs.check_identity`). ``cfg`` also
    needs ``lr``, ``precision`` (default fp32), ``eval_interval`` and ``checkpoint_interval``; it
    is written to config.json. Train losses are window means over ``TRAIN_LOG_INTERVAL`` steps;
    the validation loss is computed in fp32 and eval mode. ``device``: where the models and the
    batches live (set up by :func:`probe.core.devices.prepare`: TF32 on CUDA). ``compile``: the
    training loss runs through ``torch.compile`` (opt-in; not an identity key: it changes speed,
    not the model).
    """
    directories = [Path(d) for d in directories]
    _check_seeds(models, cfgs, directories)
    n, cfg0 = len(models), cfgs[0]
    precision = autocast(cfg0, device)  # checks cfg['precision'] before the run directory is touched
    prepare(device)
    stepper = PlainStep(models[0], precision, after_step, compile) if n == 1 else \
        StackedStep(models, precision, cfg0, target_pairs, compile)
    opts = [make_optimizer(m.parameters(), c) for m, c in zip(models, cfgs)]
    rngs = [np.random.default_rng(c["seed"]) for c in cfgs]
    step, metrics = _resume(models, opts, rngs, cfgs, directories, identity_keys)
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
        name = desc or (cfg0["method"] if n == 1 else f"{cfg0.get('agent') or cfg0['method']} x{n} seeds")
        bar = _Progress(name, total, step, progress, position)
        window: list[dict] = []
        while step < total:
            window.append(stepper.step([sample_batch(i, rngs[i], step) for i in range(n)]))
            step += 1
            bar.bar.update(1)
            rows: list[dict | None] = [None] * n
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


def fit(model: torch.nn.Module, sample_batch: Callable[[np.random.Generator, int], dict],
        sample_val: Callable[[np.random.Generator], dict] | None, cfg: dict, directory: Path,
        identity_keys: tuple[str, ...], after_step: Callable[[], None] | None = None, progress: bool = True,
        desc: str | None = None, position: int | None = None, device: str = "cpu", compile: bool = False) -> dict:
    """:func:`fit_runs` for one model: ``sample_batch(rng, step)``, ``sample_val(rng)``; the final metrics row."""
    val = (lambda i, rng: sample_val(rng)) if sample_val is not None else None
    return fit_runs([model], lambda i, rng, step: sample_batch(rng, step), val, [cfg], [directory], identity_keys,
                    after_step=after_step, progress=progress, desc=desc, position=position, device=device,
                    compile=compile)[0]


def _with_sizes(cfg: dict, train_data: dict, **identity) -> dict:
    """``cfg`` with ``identity`` and the dataset's observation and action sizes."""
    return dict(cfg, **identity, obs_dim=int(train_data["observations"].shape[1]),
                action_dim=int(train_data["actions"].shape[1]))


def _build_method(cfg: dict):
    """The encoder method of a run config, sized to its segment window."""
    return build_method(cfg["method"], cfg["obs_dim"], cfg["action_dim"], cfg,
                        window_len=window_len(cfg["k"], cfg["stride"]))


def train_runs(kind: str, target: str, train_data: dict, val_data: dict | None, cfgs: list[dict],
               directories: list[Path], build: Callable[[dict], torch.nn.Module] | None = None,
               identity_keys: tuple[str, ...] | None = None, extra: dict | None = None, desc: str | None = None,
               progress: bool = True, device: str = "cpu", position: int | None = None,
               aux_data: dict | None = None, compile: bool = False) -> list[dict]:
    """Build and train (or resume) the runs of ``cfgs`` (one per seed) of an encoder method (``kind="method"``)
    or agent (``kind="agent"``) named ``target``; each run's final metrics row.

    Each seed's model is built by ``build(cfg)`` right after ``torch.manual_seed(cfg['seed'])``
    (default: the method's or agent's own builder); its samplers by
    :func:`probe.training.samplers.build_samplers`. ``extra``: config entries the run adds (the rooms
    variant's ``actor_inputs``); ``identity_keys`` default to the kind's. ``aux_data``: see
    :func:`train_agent`. Other arguments: :func:`fit_runs`.
    """
    agent = kind == "agent"
    identity = dict(agent=target, method=target) if agent else dict(method=target)
    cfgs = [_with_sizes(c, train_data, **identity, **(extra or {})) for c in cfgs]
    build = build or (build_agent_for if agent else _build_method)
    models = []
    for cfg in cfgs:
        torch.manual_seed(cfg["seed"])
        models.append(build(cfg).to(device))
    sample_batch, sample_val = build_samplers(kind, train_data, val_data, cfgs, models, device, aux_data)
    return fit_runs(models, sample_batch, sample_val, cfgs, directories,
                    identity_keys or (AGENT_IDENTITY_KEYS if agent else IDENTITY_KEYS),
                    after_step=models[0].update_target if agent else None,
                    target_pairs=models[0].target_pairs() if agent else None, progress=progress, desc=desc,
                    position=position, device=device, compile=compile)


def train_method(method: str, train_data: dict, val_data: dict | None, cfg: dict, directory: Path,
                 progress: bool = True, device: str = "cpu", position: int | None = None,
                 compile: bool = False) -> dict:
    """Train (or resume) one method to ``cfg['steps']``; returns the final metrics row.

    ``cfg`` must hold the dataset identity (``dataset``, ``dataset_sha256``), ``seed``,
    ``method`` and every hyperparameter of :mod:`probe.config.defaults`. ``compile``: see :func:`fit_runs`.
    """
    return train_runs("method", method, train_data, val_data, [cfg], [directory], desc=f"{method} seed{cfg['seed']}",
                      progress=progress, device=device, position=position, compile=compile)[0]


def train_agent(agent_name: str, train_data: dict, val_data: dict | None, cfg: dict, directory: Path,
                progress: bool = True, device: str = "cpu", aux_data: dict | None = None,
                compile: bool = False) -> dict:
    """Train (or resume) a hierarchical agent to ``cfg['steps']``; returns the final metrics row.

    ``cfg`` is :func:`probe.config.defaults.agent_config` plus the dataset identity and ``seed``.
    ``aux_data``: a dataset the auxiliary objective draws its segments from instead of
    ``train_data`` (the five-rooms experiment); its identity belongs in ``cfg``.
    Resuming restores the agent (target heads included), the optimiser, the step and the
    goal sampler's RNG, so an interrupted run ends bit-identical to an uninterrupted one.
    ``compile``: see :func:`fit_runs`.
    """
    return train_runs("agent", agent_name, train_data, val_data, [cfg], [directory], desc=agent_name,
                      progress=progress, device=device, aux_data=aux_data, compile=compile)[0]


def train_method_seeds(method: str, train_data: dict, val_data: dict | None, cfg: dict, seeds: list[int],
                       directories: list[Path], progress: bool = True, device: str = "cpu",
                       compile: bool = False) -> list[dict]:
    """:func:`train_method` for several seeds at once, as one batched model (:mod:`probe.training.seed_stack`).

    Seed i trains into ``directories[i]`` the run its separate ``train_method`` would write
    (same initialisation, batches and checkpoint format); returns each seed's final metrics row.
    """
    return train_runs("method", method, train_data, val_data, [dict(cfg, seed=int(s)) for s in seeds], directories,
                      desc=f"{method} x{len(seeds)} seeds", progress=progress, device=device, compile=compile)


def train_agent_seeds(agent_name: str, train_data: dict, val_data: dict | None, cfg: dict, seeds: list[int],
                      directories: list[Path], progress: bool = True, device: str = "cpu",
                      aux_data: dict | None = None, compile: bool = False) -> list[dict]:
    """:func:`train_agent` for several seeds at once, as one batched model (:mod:`probe.training.seed_stack`)."""
    return train_runs("agent", agent_name, train_data, val_data, [dict(cfg, seed=int(s)) for s in seeds],
                      directories, desc=f"{agent_name} x{len(seeds)} seeds", progress=progress, device=device,
                      aux_data=aux_data, compile=compile)
