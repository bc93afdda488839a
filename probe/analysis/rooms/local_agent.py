"""The rooms variant in which both actors see the state only through φ (``--actor-inputs phi``).

Why the variant exists (the paper's Algorithm 1 reading of "transfer through the shared representation"):
see :mod:`models.agents.local_inputs`.

Runs live in ``<out>/rooms<N>/<agent>-phi/seed<S>`` with ``actor_inputs = "phi"`` in their config.
The model is :class:`models.agents.local_inputs.LocalInputsHIQL`; this module builds, trains (with
:func:`probe.training.loop.train`, the loop and samplers of every run) and loads the rooms arms of it.
"""

from __future__ import annotations

from pathlib import Path

from models.agents.local_inputs import LocalInputsHIQL
from probe.core.errors import ProbeError
from probe.core.runtime import DEFAULT_RUNTIME, Runtime
from probe.data.segments import window_len
from probe.training.loop import train
from probe.training.runs import read_run, restored
from probe.training.trainables import AgentTrainable

__all__ = ["SUFFIX", "LocalAgentTrainable", "LocalInputsHIQL", "build_local_agent", "load_local_agent",
           "train_local_agent"]

SUFFIX = "-phi"  # run directory name of a variant arm: <agent>-phi


def build_local_agent(obs_dim: int, action_dim: int, cfg: dict) -> LocalInputsHIQL:
    """The variant of a HIQL agent (``cfg['base']`` must be hiql), initialised per component from ``cfg['seed']``."""
    if cfg.get("base") != "hiql":
        raise ProbeError(f"--actor-inputs phi needs a HIQL agent, got {cfg.get('agent')!r}")

    agent = LocalInputsHIQL(obs_dim, action_dim, cfg, window_len(cfg["k"], cfg["stride"]) if cfg.get("aux") else None)
    if cfg.get("seed") is not None:
        agent.initialise(int(cfg["seed"]))
    return agent


class LocalAgentTrainable(AgentTrainable):
    """An agent whose actors see the state only through φ: the variant's own builder, the agents' samplers."""

    def build(self, cfg):
        """The variant agent of ``cfg`` (:func:`build_local_agent`)."""
        return build_local_agent(cfg["obs_dim"], cfg["action_dim"], cfg)


def train_local_agent(agent_name: str, train_data: dict, cfg: dict, directory: Path, runtime: Runtime = DEFAULT_RUNTIME,
                      aux_data: dict | None = None) -> dict:
    """Train (or resume) the variant of ``agent_name`` to ``cfg['steps']`` in the one loop
    (:func:`probe.training.loop.train`: the same samplers and streams as the agent, no validation data);
    returns the final metrics row."""
    return train([dict(cfg, actor_inputs="phi")], [directory], train_data, None, runtime,
                 trainable=LocalAgentTrainable(), desc=agent_name + SUFFIX, aux_data=aux_data)[0]


def load_local_agent(directory: Path, device: str = "cpu") -> tuple[LocalInputsHIQL, dict]:
    """A trained variant agent and its config (with ``step``) from its run directory."""
    ckpt_path, ckpt = read_run(directory)
    cfg = ckpt["config"]
    if cfg.get("actor_inputs") != "phi":
        raise ProbeError(f"{directory} is not an --actor-inputs phi run")
    agent, cfg = restored(build_local_agent(cfg["obs_dim"], cfg["action_dim"], cfg), ckpt, ckpt_path)
    return agent.to(device), cfg
