"""The batch samplers of a training run, built in one place for the encoder methods and the agents.

:func:`build_samplers` gives the training loop (:func:`probe.training.loop.fit_runs`) its two
callables: ``sample_batch(i, rng, step)``, seed i's training batch of step ``step`` drawn from
its sampler RNG, and ``sample_val(i, rng)``, one of its fixed validation batches (None without
validation data). The encoder methods draw CARL segments (:class:`probe.data.segments.SegmentBatcher`);
the agents draw OGBench's goals plus, with an auxiliary objective, a segment per start
(:class:`probe.data.goal_sampling.AgentBatcher`), the segments from their own stream.
"""

from __future__ import annotations

from collections.abc import Callable

from probe.core.errors import ProbeError
from probe.data.goal_sampling import AgentBatcher, aux_stream
from probe.data.segments import SegmentBatcher, SegmentIndex

KINDS = ("method", "agent")


def _validation_sampler(make: Callable[[], object], data: dict | None):
    """The validation batcher ``make()`` builds, or None (no validation data, or it has no segment: a warning)."""
    if data is None:
        return None
    try:
        return make()
    except ProbeError as exc:
        print(f"warning: no validation loss ({exc})")
        return None


def build_samplers(kind: str, train_data: dict, val_data: dict | None, cfgs: list[dict], models: list,
                   device: str = "cpu", aux_data: dict | None = None) -> tuple[Callable, Callable | None]:
    """(``sample_batch(i, rng, step)``, ``sample_val(i, rng)`` or None) for the runs of ``cfgs``.

    ``kind``: ``"method"`` (an encoder objective of train-ablations) or ``"agent"`` (a hierarchical
    agent, the rooms φ-input variant included). The configs agree on everything but the seed;
    ``models[0]`` says whether the auxiliary objective sees a single action and (agents) whether
    there is one. ``aux_data``: the dataset an agent's auxiliary segments come from instead of
    ``train_data`` (the five-rooms experiment).
    """
    cfg, model = cfgs[0], models[0]
    batch_size, single = cfg["batch_size"], model.single
    if kind == "method":
        batcher = SegmentBatcher(train_data, SegmentIndex(train_data, cfg["k"], cfg["stride"]), device)
        val = _validation_sampler(lambda: SegmentBatcher(val_data, SegmentIndex(val_data, cfg["k"], cfg["stride"]),
                                                         device), val_data)

        def segments(source):
            return lambda i, rng, step=None: source.sample(rng, batch_size, single=single, interior=cfg["interior"])

        return segments(batcher), segments(val) if val is not None else None
    if kind != "agent":
        raise ProbeError(f"unknown run kind {kind!r} (known: {', '.join(KINDS)})")
    aux = model.aux is not None
    batcher = AgentBatcher(train_data, cfg, device, with_segments=aux, aux_data=aux_data)
    val = _validation_sampler(lambda: AgentBatcher(val_data, cfg, device, with_segments=aux), val_data)
    seeds = [c["seed"] for c in cfgs]

    def sample_batch(i, rng, step):
        # the auxiliary segments come from their own stream (common random numbers): an agent
        # with an auxiliary objective sees the same HIQL batches as the agent without it
        return batcher.sample(rng, batch_size, aux=aux, single=single,
                              aux_rng=aux_stream(seeds[i], step) if aux else None)

    def sample_val(i, rng):
        return val.sample(rng, batch_size, aux=aux, single=single)

    return sample_batch, sample_val if val is not None else None
