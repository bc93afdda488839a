"""N seeds of one method or agent trained as one batched model (``--seeds 0-7 --vectorize``).

Each seed is built, initialised and sampled exactly as a separate run of it, by the same
loop (:func:`probe.training.loop.fit_runs`): its own model from its own seed, its own sampler
RNG and validation batches, its own run directory with an ordinary ``config.json``,
``checkpoint.pt`` and ``metrics.jsonl`` (loadable by :func:`probe.training.runs.load_method` /
:func:`probe.training.runs.load_encoder`, and resumable by a separate run of that seed). Only
the arithmetic differs, and it is :class:`StackedStep`, the loop's step for N > 1: the N models' parameters are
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

import torch
from torch import nn

from models.agents.common import soft_update
from probe.training.steps import make_optimizer, window_means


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


class StackedStep:
    """N seeds' step (the loop's strategy for N > 1): one vmapped loss over the N batches, one
    backward pass of the sum, one fused Adam step, the soft target update of every seed.

    ``target_pairs``: the agents' (online, target) parameter names (none for the encoder
    methods), soft-updated at rate ``tau`` (the config's ``tau_target``). The models and their
    per-seed optimisers stay the runs' own: :meth:`sync` copies each seed's slice back into
    them before they are validated or checkpointed.
    """

    def __init__(self, models: list[nn.Module], precision, cfg: dict,
                 target_pairs: list[tuple[str, str]] | None = None, compile: bool = False):
        self.models, self.precision, self.cfg = models, precision, cfg
        self.target_pairs, self.compile = target_pairs, compile
        self.tau = float(cfg.get("tau_target", 0.0))

    def start(self, opts: list[torch.optim.Optimizer]) -> None:
        """Stack the (resumed) models and their optimiser states into one batched model and optimiser."""
        self.opts = opts
        self.stack = SeedStack(self.models, self.target_pairs)
        self.opt = make_optimizer(self.stack.parameters(), self.cfg)
        self.stack.load_optimizers(opts, self.opt)
        self.loss = torch.compile(self.stack.loss, dynamic=False) if self.compile else self.stack.loss

    def step(self, batches: list[dict]) -> dict:
        """One gradient step of every seed on its own batch; the per-seed ``info`` ((N,) tensors)."""
        with self.precision:
            losses, info = self.loss(stack_batches(batches))
        self.opt.zero_grad(set_to_none=True)
        losses.sum().backward()  # d(Σ_j L_j)/dθ_i = dL_i/dθ_i: each seed gets its own gradient
        self.opt.step()
        self.stack.update_target(self.tau)
        return info

    def means(self, window: list[dict]) -> list[dict[str, float]]:
        """Per seed, :func:`probe.training.steps.window_means` of its slice of a window of batched infos."""
        keys = list(window[-1])
        values = torch.stack([torch.stack([info[k].float() for k in keys]) for info in window]).cpu()  # (W, K, N)
        return [window_means([{k: values[w, j, i] for j, k in enumerate(keys)} for w in range(len(window))])
                for i in range(len(self.models))]

    def sync(self) -> None:
        """Write each seed's weights and Adam state back into its own model and optimiser."""
        self.stack.write_back(self.opts, self.opt)
