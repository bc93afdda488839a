"""N seeds of one method or agent trained as one batched model (``--seeds 0-7 --vectorize``).

Each seed is built, initialised and sampled exactly as a separate run of it
(:func:`probe.training.loop.train_method` / :func:`probe.training.loop.train_agent`): its own model from its
own seed, its own sampler RNG and validation batches, its own run directory with an
ordinary ``config.json``, ``checkpoint.pt`` and ``metrics.jsonl`` (loadable by
:func:`probe.training.runs.load_method` / :func:`probe.training.runs.load_encoder`, and resumable by a
separate run of that seed). Only the arithmetic is shared: the N models' parameters are
stacked along a leading seed axis, one ``torch.func.vmap`` of the loss runs all N on their
N batches, one backward pass and one fused Adam step update all of them. Adam and the
target heads' soft update are elementwise, and the sum of the seeds' losses gives each
seed exactly its own gradient, so seed i follows its separate run up to the rounding of
batched vs single matmuls (tests/test_vectorize.py).

What a vectorised run does not share with a separate one: its ``wall_s``/``cpu_s`` are the
whole batched run's clock, and a seed that diverges stops all N (each keeps its last good
checkpoint). Seeds must be at the same step to be resumed together.
"""

from __future__ import annotations

import copy
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch
from torch import nn

from probe.core.devices import prepare
from probe.core.errors import ProbeError
from probe.training.runs import check_finite_row, release_run, resume_run, save_run


class _LossOf(nn.Module):
    """``forward(batch) = model.loss(batch)``: what :func:`torch.func.functional_call` calls."""

    def __init__(self, model: nn.Module):
        super().__init__()
        self.m = model

    def forward(self, batch: dict):
        return self.m.loss(batch)


class SeedStack:
    """The parameters of N same-shaped models stacked on a leading seed axis, and their batched loss.

    ``models``: built and initialised each as its separate run would be (same device).
    ``target_pairs``: (online, target) parameter names soft-updated after each step.
    """

    def __init__(self, models: list[nn.Module], target_pairs: list[tuple[str, str]] | None = None):
        self.models = models
        self.names = [n for n, _ in models[0].named_parameters()]  # shared modules (agent φ) appear once
        per_model = [dict(m.named_parameters()) for m in models]
        self.params = {n: torch.stack([p[n].detach() for p in per_model]).requires_grad_(per_model[0][n].requires_grad)
                       for n in self.names}
        self.buffer_names = [n for n, _ in models[0].named_buffers()]
        per_buffers = [dict(m.named_buffers()) for m in models]
        self.buffers = {n: torch.stack([b[n] for b in per_buffers]) for n in self.buffer_names}
        self.target_pairs = list(target_pairs or [])
        base = _LossOf(copy.deepcopy(models[0]).to("meta"))
        base.train()

        def one(params: dict, buffers: dict, batch: dict):
            state = {f"m.{n}": v for n, v in params.items()}
            state.update({f"m.{n}": v for n, v in buffers.items()})
            return torch.func.functional_call(base, state, (batch,))

        self._loss = torch.func.vmap(one, in_dims=(0, 0, 0), randomness="error")

    def __len__(self) -> int:
        return len(self.models)

    def parameters(self) -> list[torch.Tensor]:
        """The stacked parameters, in each model's ``parameters()`` order (the optimiser's order)."""
        return [self.params[n] for n in self.names]

    def loss(self, batches: dict) -> tuple[torch.Tensor, dict]:
        """(per-seed losses (N,), per-seed info of (N,) tensors) for batches stacked on axis 0."""
        return self._loss(self.params, self.buffers, batches)

    @torch.no_grad()
    def update_target(self, tau: float) -> None:
        """The soft target update of every seed at once (the agents' ``update_target``)."""
        if self.target_pairs:
            from models.agents.common import soft_update

            soft_update([self.params[t] for _, t in self.target_pairs], [self.params[o] for o, _ in self.target_pairs],
                        tau)

    def load_optimizers(self, opts: list[torch.optim.Optimizer], stacked: torch.optim.Optimizer) -> None:
        """The per-seed Adam states (resumed runs) stacked into ``stacked``'s state."""
        per_seed = [[opt.state.get(p) for p in m.parameters()] for opt, m in zip(opts, self.models)]
        for j, p in enumerate(self.parameters()):
            states = [s[j] for s in per_seed]
            if states[0] is None or not states[0]:
                continue
            entry = {}
            for key, value in states[0].items():
                entry[key] = value.clone() if key == "step" else torch.stack([s[key] for s in states])
            stacked.state[p] = entry

    @torch.no_grad()
    def write_back(self, opts: list[torch.optim.Optimizer], stacked: torch.optim.Optimizer) -> None:
        """Copy seed i's slice of the weights and of the Adam state into model i and optimiser i."""
        for i, (model, opt) in enumerate(zip(self.models, opts)):
            params = dict(model.named_parameters())
            for n in self.names:
                params[n].copy_(self.params[n][i])
            buffers = dict(model.named_buffers())
            for n in self.buffer_names:
                buffers[n].copy_(self.buffers[n][i])
            for p, sp in zip(model.parameters(), self.parameters()):
                state = stacked.state.get(sp)
                if state:
                    opt.state[p] = {k: v.clone() if k == "step" else v[i].clone() for k, v in state.items()}


def stack_batches(batches: list[dict]) -> dict:
    """One batch per seed stacked on a new leading axis, key by key."""
    return {k: torch.stack([b[k] for b in batches]) for k in batches[0]}


def fit_seeds(models: list[nn.Module], sample_batch: Callable[[int, np.random.Generator, int], dict],
              sample_val: Callable[[int, np.random.Generator], dict] | None, cfgs: list[dict], directories: list[Path],
              identity_keys: tuple[str, ...], target_pairs: list[tuple[str, str]] | None = None, progress: bool = True,
              desc: str | None = None, device: str = "cpu", compile: bool = False) -> list[dict]:
    """Train (or resume) N seeds as one batched model; each seed's final metrics row.

    The batched counterpart of :func:`probe.training.loop.fit`, seed i with ``models[i]``, ``cfgs[i]``
    and ``directories[i]``: ``sample_batch(i, rng, step)`` and ``sample_val(i, rng)`` draw seed
    i's batches from its own RNG. The configs must agree on everything but the seed (and the
    dataset identity), since one optimiser and one loop serve all of them.
    """
    from tqdm import tqdm

    from probe.training.loop import TRAIN_LOG_INTERVAL, VAL_SEED_OFFSET, autocast, make_optimizer, validation_loss

    n = len(models)
    if n == 0 or not (n == len(cfgs) == len(directories)):
        raise ProbeError("fit_seeds needs one model, config and run directory per seed")
    shared = {k: v for k, v in cfgs[0].items() if k != "seed"}
    for cfg in cfgs[1:]:
        other = {k: v for k, v in cfg.items() if k != "seed"}
        if other != shared:
            diff = sorted(k for k in set(other) | set(shared) if other.get(k) != shared.get(k))
            raise ProbeError(f"vectorised seeds must share their settings; they differ in {', '.join(diff[:3])}")
    cfg0 = cfgs[0]
    precision = autocast(cfg0, device)
    prepare(device)
    opts = [make_optimizer(m.parameters(), cfg) for m, cfg in zip(models, cfgs)]
    rngs = [np.random.default_rng(cfg["seed"]) for cfg in cfgs]
    resumed = []
    try:
        for model, opt, rng, cfg, directory in zip(models, opts, rngs, cfgs, directories):
            resumed.append(resume_run(Path(directory), cfg, model, opt, rng, identity_keys))
    except BaseException:
        for directory in directories:
            release_run(Path(directory))
        raise
    steps = [s for s, _ in resumed]
    metrics = [m for _, m in resumed]
    total = int(cfg0["steps"])
    if len(set(steps)) > 1:
        for directory in directories:
            release_run(Path(directory))
        raise ProbeError(f"the seeds' runs are at different steps ({', '.join(map(str, steps))}); resume them "
                         "without --vectorize, or remove the runs that are ahead")
    step = steps[0]
    last = [m[-1] if m else {"step": step} for m in metrics]
    if step >= total:
        for directory in directories:
            release_run(Path(directory))
        return last
    val_batches: list[list[dict]] = [[] for _ in cfgs]  # seed i's fixed validation batches, as its separate run's
    if sample_val is not None:
        for i, cfg in enumerate(cfgs):
            val_rng = np.random.default_rng(VAL_SEED_OFFSET + cfg["seed"])
            val_batches[i] = [sample_val(i, val_rng) for _ in range(cfg["eval_batches"])]
    if step == 0:
        for i in range(n):
            metrics[i].append({"step": 0, "val_loss": validation_loss(models[i], val_batches[i]), "wall_s": 0.0,
                               "cpu_s": 0.0})

    stack = SeedStack(models, target_pairs)
    opt = make_optimizer(stack.parameters(), cfg0)
    stack.load_optimizers(opts, opt)
    batched_loss = torch.compile(stack.loss, dynamic=False) if compile else stack.loss
    tau = float(cfg0.get("tau_target", 0.0))
    wall0 = metrics[0][-1].get("wall_s", 0.0) if metrics[0] else 0.0
    cpu0 = metrics[0][-1].get("cpu_s", 0.0) if metrics[0] else 0.0
    t0, c0 = time.perf_counter(), time.process_time()
    window: list[dict] = []
    name = desc or f"{cfg0.get('agent') or cfg0['method']} x{n} seeds"
    plain = progress and not sys.stderr.isatty()
    bar = tqdm(total=total, initial=step, desc=name, unit="step", disable=not progress or plain, dynamic_ncols=True)
    try:
        while step < total:
            batch = stack_batches([sample_batch(i, rngs[i], step) for i in range(n)])
            with precision:
                losses, info = batched_loss(batch)
            opt.zero_grad(set_to_none=True)
            losses.sum().backward()  # d(Σ_j L_j)/dθ_i = dL_i/dθ_i: each seed gets its own gradient
            opt.step()
            stack.update_target(tau)
            step += 1
            window.append(info)
            bar.update(1)
            rows: list[dict | None] = [None] * n
            if step % TRAIN_LOG_INTERVAL == 0 or step == total:
                means = _window_means_per_seed(window, n)
                rows = [{"step": step, "train_loss": m.pop("loss"), **{f"train_{k}": v for k, v in m.items()}}
                        for m in means]
                window = []
            validate = step % cfg0["eval_interval"] == 0 or step == total
            checkpoint = step % cfg0["checkpoint_interval"] == 0 or step == total
            if validate or checkpoint:
                stack.write_back(opts, opt)
            if validate:
                rows = [dict(r or {"step": step}, val_loss=validation_loss(models[i], val_batches[i]))
                        for i, r in enumerate(rows)]
            if rows[0] is not None:
                elapsed = time.perf_counter() - t0
                for i, row in enumerate(rows):
                    check_finite_row(row, Path(directories[i]))
                    row["wall_s"] = round(wall0 + elapsed, 3)
                    row["cpu_s"] = round(cpu0 + time.process_time() - c0, 3)
                    row["steps_per_s"] = round((step - last[i]["step"]) / max(elapsed, 1e-9), 2)
                    metrics[i].append(row)
                if plain and "val_loss" in rows[0]:
                    vals = " ".join(f"{r['val_loss']:.4f}" if r.get("val_loss") is not None else "-" for r in rows)
                    print(f"{name}: step {step}/{total} val {vals}", flush=True)
            if checkpoint:
                for i in range(n):
                    save_run(Path(directories[i]), models[i], opts[i], rngs[i], step, cfgs[i], metrics[i])
    finally:
        bar.close()
        for directory in directories:
            release_run(Path(directory))
    return [m[-1] for m in metrics]


def _window_means_per_seed(window: list[dict], n: int) -> list[dict[str, float]]:
    """Per seed, :func:`probe.training.loop.window_means` of its slice of a window of batched infos."""
    from probe.training.loop import window_means

    keys = list(window[-1])
    values = torch.stack([torch.stack([info[k].float() for k in keys]) for info in window]).cpu()  # (W, K, N)
    out = []
    for i in range(n):
        out.append(window_means([{k: values[w, j, i] for j, k in enumerate(keys)} for w in range(len(window))]))
    return out
