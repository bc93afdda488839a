"""The caps: one table of the range every size, count, seed and rate may take, and why.

Every place that takes such a number checks it here, once: the CLI's option types
(:mod:`probe.cli.option_types`), the sweep spec loader (its keys and config overrides,
:mod:`probe.experiments.sweep_spec`) and the checkpoint loader (a saved config's sizes,
:mod:`probe.training.runs`). A value out of range is a one-line ProbeError before anything
is allocated. Each cap sits far above any real use (the paper's values are in the reasons),
and low enough that the allocation it allows fits one machine and the work it asks for ends.
"""

from __future__ import annotations

import dataclasses
import math

from probe.core.errors import ProbeError


@dataclasses.dataclass(frozen=True)
class Limit:
    """The range ``[low, high]`` of one quantity, its kind (int or float) and the reason for the cap."""

    low: float
    high: float
    kind: type
    why: str


MAX_SEED = 2**31 - 1
LIMITS = {
    "count": Limit(1, 10**12, int, "a count beyond 10^12 is a typo"),
    "steps": Limit(1, 10**9, int, "the paper trains 10^6 steps; 10^9 is years on one GPU"),
    "batch_size": Limit(2, 16_384, int, "InfoNCE's logits are batch^2 floats (1 GiB at 16,384); the paper uses 1,024"),
    "k": Limit(1, 10_000, int, "the paper's k is 10-100; a segment index holds k steps per start"),
    "stride": Limit(1, 1_000, int, "the paper's largest action stride is 4"),
    "rep_dim": Limit(1, 4_096, int, "the paper's representations have 10 or 100 dimensions"),
    "width": Limit(1, 4_096, int, "the paper's layers are 256-512 wide; a 4,096^2 layer is 64 MiB"),
    "layers": Limit(1, 16, int, "the paper's networks have 2-3 hidden layers"),
    "obs_dim": Limit(1, 100_000, int, "OGBench's widest state observation has 69 entries, its frames 64·64·3 = 12,288"),
    "action_dim": Limit(1, 10_000, int, "OGBench's widest action has 21 entries"),
    "seed": Limit(0, MAX_SEED, int, "seeds reach numpy, torch and the envs (val batches draw with seed + 10,000)"),
    "seeds": Limit(1, 10_000, int, "a study has 5-8 seeds; each seed is a run"),
    "top": Limit(1, 10_000, int, "the paper shows 3 neighbours, the default keeps 30"),
    "bin": Limit(1, 10**9, int, "a bin holds segments of one dataset, which has at most 10^9 rows"),
    "per_direction": Limit(1, 100_000, int, "the default is 500 probe pairs per direction"),
    "references": Limit(1, 10**6, int, "the default is 300 references"),
    "task": Limit(1, 5, int, "every OGBench env has five evaluation tasks"),
    "evaluations": Limit(1, 10_000, int, "a sweep evaluates a trial a handful of times (steps / eval_every)"),
    "interval": Limit(1, 10**9, int, "steps between validation losses or checkpoints; a run has at most 10^9 steps"),
    "temperature": Limit(1e-3, 1e3, float, "the paper's tau is 0.05-0.1; at 1e-30 the logits overflow (loss ~1e29)"),
    "lr": Limit(1e-9, 1.0, float, "the paper's learning rate is 3e-4"),
    "actor_temperature": Limit(0.0, 1e3, float, "0 is the deterministic actor; the scale is the actor's std"),
    "probability": Limit(0.0, 1.0, float, "a probability"),
    "fps": Limit(0.1, 1_000.0, float, "a replay plays in real time at 1 / dt (25-100 frames per second); ffmpeg "
                                      "fails on rates such as 1e-300 or 1e300"),
}


def in_range(quantity: str, value, what: str | None = None):
    """``value`` if it is a number of ``quantity``'s kind in its range; ProbeError naming ``what`` otherwise.

    Booleans and strings are not numbers here; an int passes as a float quantity (a TOML ``lr = 1``).
    """
    limit = LIMITS[quantity]
    what = what or quantity
    kind = "an integer" if limit.kind is int else "a number"
    numeric = (int,) if limit.kind is int else (int, float)
    if isinstance(value, bool) or not isinstance(value, numeric):
        raise ProbeError(f"{what} must be {kind}, got {value!r}")
    if limit.kind is float and not math.isfinite(value):
        raise ProbeError(f"{what} must be a finite number, got {value!r}")
    if not limit.low <= value <= limit.high:
        why = f" ({limit.why})" if value > limit.high else ""
        low, high = (f"{x:g}" if limit.kind is float else str(x) for x in (limit.low, limit.high))
        raise ProbeError(f"{what} must be {kind} in [{low}, {high}]{why}, got {value!r}")
    return value  # unconverted: a spec's value stays as written (it is part of a trial's key)


def widths(value, what: str) -> tuple[int, ...]:
    """A list of hidden-layer widths (each a ``width``, at most ``layers`` of them) as a tuple."""
    if not isinstance(value, (list, tuple)):
        raise ProbeError(f"{what} must be a list of layer widths, got {value!r}")
    if len(value) > LIMITS["layers"].high:
        raise ProbeError(f"{what} has {len(value)} layers, at most {LIMITS['layers'].high} "
                         f"({LIMITS['layers'].why})")
    return tuple(in_range("width", w, f"{what} width") for w in value)


def seed_span(low: int, high: int, what: str = "seeds") -> range:
    """The seeds ``low..high`` (both included), refused before they are listed when empty or too many."""
    if high < low:
        raise ProbeError(f"{what}: range {low}-{high} is empty")
    in_range("seed", low, what)
    in_range("seed", high, what)
    in_range("seeds", high - low + 1, f"{what}: the number of seeds")
    return range(low, high + 1)


# Config keys whose values are sizes or rates: what the checkpoint loader and a sweep's overrides check.
CONFIG_QUANTITIES = {"k": "k", "stride": "stride", "subgoal_steps": "k", "rep_dim": "rep_dim",
                     "obs_dim": "obs_dim", "action_dim": "action_dim", "temperature": "temperature", "lr": "lr",
                     "batch_size": "batch_size", "steps": "steps", "eval_interval": "interval",
                     "checkpoint_interval": "interval"}
WIDTH_KEYS = ("phi_hidden", "psi_hidden", "head_hidden", "actor_hidden", "value_hidden")


def check_config_value(key: str, value, what: str):
    """``value`` of config ``key`` checked against its cap (widths as a tuple); other keys pass unchanged."""
    if key in WIDTH_KEYS:
        return widths(value, what)
    if key in CONFIG_QUANTITIES:
        return in_range(CONFIG_QUANTITIES[key], value, what)
    return value
