"""One training loop (:func:`fit`) for the four objectives and the hierarchical agents (DESIGN §2, §5).

:func:`train_method` (train-ablations) and :func:`train_agent` (probe train) build the
model and its batch samplers and call :func:`fit`; the agents' target-network update is
fit's ``after_step`` hook. Runs are laid out and checkpointed by :mod:`probe.training.runs`.
Rerunning with more steps resumes from the checkpoint (model, optimiser, step, sampler
RNG state); the same seed gives bit-identical checkpoints on CPU.

A training step never waits for the device: the losses return detached tensors in
``info``, and fit converts them to floats only when it writes a metrics row (every
``TRAIN_LOG_INTERVAL`` steps, at validation and at the last step).
"""

from __future__ import annotations

import contextlib
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch

from models import build_method
from probe.core.devices import prepare
from probe.core.errors import ProbeError
from probe.training.runs import (AGENT_IDENTITY_KEYS, IDENTITY_KEYS, build_agent_for, check_finite_row, release_run,
                                 resume_run, save_run)
from probe.data.segments import SegmentBatcher, SegmentIndex

PRECISIONS = ("fp32", "bf16")
TRAIN_LOG_INTERVAL = 50  # steps between train-loss records in metrics.jsonl
VAL_SEED_OFFSET = 10_000  # the validation batches are drawn with seed + this (fixed for the whole run)


def make_optimizer(params, cfg: dict) -> torch.optim.Adam:
    """Adam at ``cfg['lr']`` with the fused kernel: the same update rule as the default
    implementation, in one pass over all parameters (bench/RESULTS.md, issue 6)."""
    return torch.optim.Adam(params, lr=cfg["lr"], fused=True)


def autocast(cfg: dict, device: str = "cpu"):
    """The forward-pass precision context of ``cfg['precision']``: bf16 autocast or none."""
    precision = cfg.get("precision", "fp32")
    if precision not in PRECISIONS:
        raise ProbeError(f"unknown precision {precision!r}; choose one of {', '.join(PRECISIONS)}")
    if precision == "fp32":
        return contextlib.nullcontext()
    return torch.autocast(torch.device(device).type, dtype=torch.bfloat16)


def window_means(window: list[dict]) -> dict[str, float]:
    """Per key, the mean over a window of steps' ``info`` dicts (detached 0-d tensors).

    One host transfer for the whole window; the mean is taken in float64 over the float32
    values, as ``np.mean`` of their ``.item()``.
    """
    keys = list(window[-1])
    values = torch.stack([torch.stack([info[k].float() for k in keys]) for info in window]).cpu()
    return {k: float(np.mean(column)) for k, column in zip(keys, values.T.tolist())}


@torch.no_grad()
def validation_loss(model, batches: list[dict]) -> float | None:
    """Mean loss of ``model`` (in eval mode, fp32) over fixed validation batches; None without any."""
    if not batches:
        return None
    model.eval()
    losses = torch.stack([model.loss(b)[0].float() for b in batches]).cpu().tolist()
    model.train()
    return float(np.mean(losses))


def fit(model: torch.nn.Module, sample_batch: Callable[[np.random.Generator, int], dict],
        sample_val: Callable[[np.random.Generator], dict] | None, cfg: dict, directory: Path,
        identity_keys: tuple[str, ...], after_step: Callable[[], None] | None = None, progress: bool = True,
        desc: str | None = None, position: int | None = None, device: str = "cpu", compile: bool = False) -> dict:
    """Train (or resume) ``model`` to ``cfg['steps']`` in ``directory``; returns the final metrics row.

    ``model.loss(batch)`` returns ``(loss, info)``, ``info`` a dict of detached 0-d tensors
    with the total as ``info['loss']``. ``sample_batch(rng, step)`` draws the training batch of
    step ``step`` (0-based) from the
    run's sampler RNG (seeded by ``cfg['seed']``, checkpointed); ``sample_val(rng)`` draws one
    of the ``cfg['eval_batches']`` fixed validation batches (or None: no validation loss).
    ``after_step()`` runs after every optimiser step (the agents' target update).
    ``identity_keys``: the config entries a resumed checkpoint must agree on
    (:func:`probe.training.runs.check_identity`). ``cfg`` also needs ``lr``, ``precision`` (default
    fp32), ``eval_interval`` and ``checkpoint_interval``; it is written to config.json.
    Train losses are window means over ``TRAIN_LOG_INTERVAL`` steps; the validation loss is
    computed in fp32 and eval mode. ``device``: where ``model`` and the batches live (set up by
    :func:`probe.core.devices.prepare`: TF32 on CUDA). ``compile``: the training loss runs through
    ``torch.compile`` (opt-in; not an identity key: it changes speed, not the model).
    """
    from tqdm import tqdm

    directory = Path(directory)
    precision = autocast(cfg, device)  # checks cfg['precision'] before the run directory is touched
    prepare(device)
    train_loss = torch.compile(model.loss, dynamic=False) if compile else model.loss
    opt = make_optimizer(model.parameters(), cfg)
    rng = np.random.default_rng(cfg["seed"])
    step, metrics = resume_run(directory, cfg, model, opt, rng, identity_keys)
    total = int(cfg["steps"])
    last = metrics[-1] if metrics else {"step": step}
    if step >= total:
        release_run(directory)
        return last
    val_rng = np.random.default_rng(VAL_SEED_OFFSET + cfg["seed"])
    val_batches = [sample_val(val_rng) for _ in range(cfg["eval_batches"])] if sample_val is not None else []
    if step == 0:
        metrics.append({"step": 0, "val_loss": validation_loss(model, val_batches), "wall_s": 0.0, "cpu_s": 0.0})

    wall0 = metrics[-1].get("wall_s", 0.0) if metrics else 0.0
    cpu0 = metrics[-1].get("cpu_s", 0.0) if metrics else 0.0
    t0, c0 = time.perf_counter(), time.process_time()
    window: list[dict] = []
    model.train()
    plain = progress and not sys.stderr.isatty()  # a log file, not a terminal: whole lines, no escape codes
    bar = tqdm(total=total, initial=step, desc=desc or cfg["method"], unit="step", disable=not progress or plain,
               dynamic_ncols=True, position=position, leave=position is None)
    try:
        while step < total:
            batch = sample_batch(rng, step)
            with precision:
                loss, info = train_loss(batch)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            if after_step is not None:
                after_step()
            step += 1
            window.append(info)
            bar.update(1)
            row = None
            if step % TRAIN_LOG_INTERVAL == 0 or step == total:
                means = window_means(window)
                row = {"step": step, "train_loss": means.pop("loss"), **{f"train_{k}": v for k, v in means.items()}}
                window = []
            if step % cfg["eval_interval"] == 0 or step == total:
                row = row or {"step": step}
                row["val_loss"] = validation_loss(model, val_batches)
            if row is not None:
                check_finite_row(row, directory)  # the logged window means: no extra host sync
                elapsed = time.perf_counter() - t0
                row["wall_s"] = round(wall0 + elapsed, 3)
                row["cpu_s"] = round(cpu0 + time.process_time() - c0, 3)  # all threads' CPU time
                row["steps_per_s"] = round((step - last["step"]) / max(elapsed, 1e-9), 2)
                metrics.append(row)
                last_val = next((m["val_loss"] for m in reversed(metrics) if m.get("val_loss") is not None), None)
                shown = dict(loss=f"{row.get('train_loss', float('nan')):.4f}",
                             val=f"{last_val:.4f}" if last_val is not None else "-")
                bar.set_postfix(**shown)
                if plain and "val_loss" in row:  # one line per validation, not per log row
                    print(f"{desc or cfg['method']}: step {step}/{total} loss {shown['loss']} val {shown['val']}",
                          flush=True)
            if step % cfg["checkpoint_interval"] == 0 or step == total:
                save_run(directory, model, opt, rng, step, cfg, metrics)
    finally:
        bar.close()
        release_run(directory)
    return metrics[-1]


def _validation_sampler(make: Callable[[], object], data: dict | None):
    """The validation batcher ``make()`` builds, or None (no validation data, or it has no segment: a warning)."""
    if data is None:
        return None
    try:
        return make()
    except ProbeError as exc:
        print(f"warning: no validation loss ({exc})")
        return None


def _with_sizes(cfg: dict, train_data: dict, **identity) -> dict:
    """``cfg`` with ``identity`` and the dataset's observation and action sizes."""
    return dict(cfg, **identity, obs_dim=int(train_data["observations"].shape[1]),
                action_dim=int(train_data["actions"].shape[1]))


def train_method(method: str, train_data: dict, val_data: dict | None, cfg: dict, directory: Path,
                 progress: bool = True, device: str = "cpu", position: int | None = None, compile: bool = False) -> dict:
    """Train (or resume) one method to ``cfg['steps']``; returns the final metrics row.

    ``cfg`` must hold the dataset identity (``dataset``, ``dataset_sha256``), ``seed``,
    ``method`` and every hyperparameter of :mod:`probe.config.defaults`. ``compile``: see :func:`fit`.
    """
    index = SegmentIndex(train_data, cfg["k"], cfg["stride"])
    batcher = SegmentBatcher(train_data, index, device)
    val = _validation_sampler(lambda: SegmentBatcher(val_data, SegmentIndex(val_data, cfg["k"], cfg["stride"]), device),
                              val_data)
    cfg = _with_sizes(cfg, train_data, method=method)
    torch.manual_seed(cfg["seed"])
    model = build_method(method, cfg["obs_dim"], cfg["action_dim"], cfg, window_len=index.window_len).to(device)

    def sampler(source):
        return lambda rng, step=None: source.sample(rng, cfg["batch_size"], single=model.single,
                                                    interior=cfg["interior"])

    return fit(model, sampler(batcher), sampler(val) if val is not None else None, cfg, directory, IDENTITY_KEYS,
               progress=progress, desc=f"{method} seed{cfg['seed']}", position=position, device=device,
               compile=compile)


def train_agent(agent_name: str, train_data: dict, val_data: dict | None, cfg: dict, directory: Path,
                progress: bool = True, device: str = "cpu", aux_data: dict | None = None,
                compile: bool = False) -> dict:
    """Train (or resume) a hierarchical agent to ``cfg['steps']``; returns the final metrics row.

    ``cfg`` is :func:`probe.config.defaults.agent_config` plus the dataset identity and ``seed``.
    ``aux_data``: a dataset the auxiliary objective draws its segments from instead of
    ``train_data`` (the five-rooms experiment); its identity belongs in ``cfg``.
    Resuming restores the agent (target heads included), the optimiser, the step and the
    goal sampler's RNG, so an interrupted run ends bit-identical to an uninterrupted one.
    ``compile``: see :func:`fit`.
    """

    from probe.data.goal_sampling import AgentBatcher, aux_stream

    cfg = _with_sizes(cfg, train_data, agent=agent_name, method=agent_name)
    torch.manual_seed(cfg["seed"])
    agent = build_agent_for(cfg).to(device)
    aux = agent.aux is not None
    batcher = AgentBatcher(train_data, cfg, device, with_segments=aux, aux_data=aux_data)
    val = _validation_sampler(lambda: AgentBatcher(val_data, cfg, device, with_segments=aux), val_data)

    def sample_batch(rng, step):
        # the auxiliary segments come from their own stream (common random numbers): an agent
        # with an auxiliary objective sees the same HIQL batches as the agent without it
        return batcher.sample(rng, cfg["batch_size"], aux=aux, single=agent.single,
                              aux_rng=aux_stream(cfg["seed"], step) if aux else None)

    def sample_val(rng):
        return val.sample(rng, cfg["batch_size"], aux=aux, single=agent.single)

    return fit(agent, sample_batch, sample_val if val is not None else None, cfg, directory,
               AGENT_IDENTITY_KEYS, after_step=agent.update_target, progress=progress, desc=agent_name, device=device,
               compile=compile)


def train_method_seeds(method: str, train_data: dict, val_data: dict | None, cfg: dict, seeds: list[int],
                       directories: list[Path], progress: bool = True, device: str = "cpu",
                       compile: bool = False) -> list[dict]:
    """:func:`train_method` for several seeds at once, as one batched model (:mod:`probe.training.seed_stack`).

    Seed i trains into ``directories[i]`` the run its separate ``train_method`` would write
    (same initialisation, batches and checkpoint format); returns each seed's final metrics row.
    """
    from probe.training.seed_stack import fit_seeds

    index = SegmentIndex(train_data, cfg["k"], cfg["stride"])
    batcher = SegmentBatcher(train_data, index, device)
    val = _validation_sampler(lambda: SegmentBatcher(val_data, SegmentIndex(val_data, cfg["k"], cfg["stride"]), device),
                              val_data)
    cfgs = [_with_sizes(dict(cfg, seed=int(s)), train_data, method=method) for s in seeds]
    models = []
    for c in cfgs:
        torch.manual_seed(c["seed"])
        models.append(build_method(method, c["obs_dim"], c["action_dim"], c, window_len=index.window_len).to(device))
    single, batch_size, interior = models[0].single, cfgs[0]["batch_size"], cfgs[0]["interior"]

    def sampler(source):
        return lambda i, rng, step=None: source.sample(rng, batch_size, single=single, interior=interior)

    return fit_seeds(models, sampler(batcher), sampler(val) if val is not None else None, cfgs, directories,
                     IDENTITY_KEYS, progress=progress, desc=f"{method} x{len(seeds)} seeds", device=device,
                     compile=compile)


def train_agent_seeds(agent_name: str, train_data: dict, val_data: dict | None, cfg: dict, seeds: list[int],
                      directories: list[Path], progress: bool = True, device: str = "cpu",
                      aux_data: dict | None = None, compile: bool = False) -> list[dict]:
    """:func:`train_agent` for several seeds at once, as one batched model (:mod:`probe.training.seed_stack`)."""

    from probe.data.goal_sampling import AgentBatcher, aux_stream
    from probe.training.seed_stack import fit_seeds

    cfgs = [_with_sizes(dict(cfg, seed=int(s)), train_data, agent=agent_name, method=agent_name) for s in seeds]
    agents = []
    for c in cfgs:
        torch.manual_seed(c["seed"])
        agents.append(build_agent_for(c).to(device))
    aux, single, batch_size = agents[0].aux is not None, agents[0].single, cfgs[0]["batch_size"]
    batcher = AgentBatcher(train_data, cfgs[0], device, with_segments=aux, aux_data=aux_data)
    val = _validation_sampler(lambda: AgentBatcher(val_data, cfgs[0], device, with_segments=aux), val_data)

    def sample_batch(i, rng, step):
        return batcher.sample(rng, batch_size, aux=aux, single=single,
                              aux_rng=aux_stream(cfgs[i]["seed"], step) if aux else None)

    def sample_val(i, rng):
        return val.sample(rng, batch_size, aux=aux, single=single)

    return fit_seeds(agents, sample_batch, sample_val if val is not None else None, cfgs, directories,
                     AGENT_IDENTITY_KEYS, target_pairs=agents[0].target_pairs(), progress=progress,
                     desc=f"{agent_name} x{len(seeds)} seeds", device=device, compile=compile)
