"""The batch samplers of a training run, built in one place for the encoder methods and the agents.

:func:`method_samplers` and :func:`agent_samplers` give the training loop (:func:`probe.training.loop.train`,
through :mod:`probe.training.trainables`) its two callables: ``sample_batch(i, rng, step)``, seed i's
training batch of step ``step`` drawn from its sampler RNG, and ``sample_val(i, rng)``, one of its fixed
validation batches (None without validation data). The encoder methods draw CARL segments
(:class:`probe.data.segments.SegmentBatcher`); the agents draw OGBench's goals plus, with an auxiliary
objective, a segment per start (:class:`probe.data.goal_sampling.AgentBatcher`), the segments from their
own stream.
"""

from __future__ import annotations

from collections.abc import Callable

from probe.core.errors import ProbeError
from probe.data.frames.augment import maybe_augment
from probe.data.goal_sampling import FRAME_KEYS, AgentBatcher, aux_stream
from probe.data.segments import SegmentBatcher, SegmentIndex


def _validation_sampler(make: Callable[[], object], data: dict | None):
    """The validation batcher ``make()`` builds, or None (no validation data, or it has no segment: a warning)."""
    if data is None:
        return None
    try:
        return make()
    except ProbeError as exc:
        print(f"warning: no validation loss ({exc})")
        return None


def method_samplers(train_data: dict, val_data: dict | None, cfgs: list, models: list,
                    device: str = "cpu") -> tuple[Callable, Callable | None]:
    """(``sample_batch(i, rng, step)``, ``sample_val(i, rng)`` or None) of an encoder method's runs: CARL segments
    (:class:`probe.data.segments.SegmentBatcher`). The configs agree on everything but the seed; ``models[0]``
    says whether the objective sees a single action."""
    cfg, model = cfgs[0], models[0]
    batch_size, single = cfg["batch_size"], model.single
    batcher = SegmentBatcher(train_data, SegmentIndex(train_data, cfg["k"], cfg["stride"]), device)
    val = _validation_sampler(lambda: SegmentBatcher(val_data, SegmentIndex(val_data, cfg["k"], cfg["stride"]),
                                                     device), val_data)

    p_aug = cfg.get("p_aug") or 0.0

    def segments(source, augment):
        def sample(i, rng, step=None):
            batch = source.sample(rng, batch_size, single=single, interior=cfg["interior"])
            return maybe_augment(batch, rng, p_aug) if augment else batch
        return sample

    # validation batches are not augmented (OGBench: ``not evaluation``, impls/utils/datasets.py:246)
    return segments(batcher, True), segments(val, False) if val is not None else None


def agent_samplers(train_data: dict, val_data: dict | None, cfgs: list, models: list, device: str = "cpu",
                   aux_data: dict | None = None) -> tuple[Callable, Callable | None]:
    """(``sample_batch(i, rng, step)``, ``sample_val(i, rng)`` or None) of a hierarchical agent's runs (the rooms
    φ-input variant included): OGBench's goals plus, with an auxiliary objective, a segment per start
    (:class:`probe.data.goal_sampling.AgentBatcher`). ``models[0]`` says whether there is an auxiliary objective
    and whether it sees a single action; ``aux_data``: the dataset its segments come from instead of
    ``train_data`` (the five-rooms experiment)."""
    cfg, model = cfgs[0], models[0]
    batch_size, single = cfg["batch_size"], model.single
    aux = model.aux is not None
    batcher = AgentBatcher(train_data, cfg, device, with_segments=aux, aux_data=aux_data)
    val = _validation_sampler(lambda: AgentBatcher(val_data, cfg, device, with_segments=aux), val_data)
    seeds = [c["seed"] for c in cfgs]

    p_aug = cfg.get("p_aug") or 0.0

    def sample_batch(i, rng, step):
        # the auxiliary segments come from their own stream (common random numbers): an agent
        # with an auxiliary objective sees the same HIQL batches as the agent without it
        batch = batcher.sample(rng, batch_size, aux=aux, single=single,
                               aux_rng=aux_stream(seeds[i], step) if aux else None)
        # OGBench crops the observations and every goal of a sample at one offset (impls/utils/datasets.py:246-248)
        return maybe_augment(batch, rng, p_aug, tuple(k for k in (*FRAME_KEYS, "aux_goals", "aux_observations")
                                                      if k in batch))

    def sample_val(i, rng):
        return val.sample(rng, batch_size, aux=aux, single=single)

    return sample_batch, sample_val if val is not None else None
