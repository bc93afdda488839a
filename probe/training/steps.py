"""The per-step arithmetic of the training loop, and what it is made of (optimiser, precision, window means).

:func:`probe.training.loop.fit_runs` trains one seed or N seeds; what differs between the two is
only how one gradient step is taken, and that is a small strategy object: :class:`PlainStep`
(one model, its own loss and optimiser) here, :class:`probe.training.seed_stack.StackedStep`
(N seeds' models stacked and stepped through one ``torch.func.vmap``) beside it. Both answer
the same four calls: ``start(opts)``, ``step(batches)``, ``means(window)``, ``sync()``.
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable

import numpy as np
import torch

from probe.core.errors import ProbeError

PRECISIONS = ("fp32", "bf16")


def make_optimizer(params, cfg: dict) -> torch.optim.Adam:
    """Adam at ``cfg['lr']`` with the fused kernel: the same update rule as the default
    implementation, in one pass over all parameters (bench/RESULTS.md, "Training throughput")."""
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


class PlainStep:
    """One model's step: its loss (under ``precision``), backward, its optimiser, then ``after_step()``.

    ``after_step``: run after every optimiser step (the agents' target update). ``compile``:
    the training loss runs through ``torch.compile``.
    """

    def __init__(self, model: torch.nn.Module, precision, after_step: Callable[[], None] | None = None,
                 compile: bool = False):
        self.model, self.precision, self.after_step = model, precision, after_step
        self.loss = torch.compile(model.loss, dynamic=False) if compile else model.loss
        self.opt: torch.optim.Optimizer | None = None

    def start(self, opts: list[torch.optim.Optimizer]) -> None:
        """Take the (resumed) optimiser of the one run."""
        (self.opt,) = opts

    def step(self, batches: list[dict]) -> dict:
        """One gradient step on the one batch; the step's ``info``."""
        with self.precision:
            loss, info = self.loss(batches[0])
        self.opt.zero_grad(set_to_none=True)
        loss.backward()
        self.opt.step()
        if self.after_step is not None:
            self.after_step()
        return info

    def means(self, window: list[dict]) -> list[dict[str, float]]:
        """The window means of the one run, as a list of one."""
        return [window_means(window)]

    def sync(self) -> None:
        """Nothing to do: the model and optimiser are the run's own."""
