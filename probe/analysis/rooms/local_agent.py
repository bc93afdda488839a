"""The rooms variant in which both actors see the state only through φ (``--actor-inputs phi``).

Why the variant exists (the paper's Algorithm 1 reading of "transfer through the shared representation"):
see :mod:`models.agents.local_inputs`.

Runs live in ``<out>/rooms<N>/<agent>-phi/seed<S>`` with ``actor_inputs = "phi"`` in their config.
The model is :class:`models.agents.local_inputs.LocalInputsHIQL`; this module builds, trains (with
:func:`probe.training.loop.train_runs`, the loop and samplers of every run) and loads the rooms arms of it.
"""

from __future__ import annotations

from pathlib import Path

from models.agents.local_inputs import LocalInputsHIQL
from probe.core.errors import ProbeError

__all__ = ["IDENTITY_KEYS_EXTRA", "SUFFIX", "LocalInputsHIQL", "build_local_agent", "load_local_agent",
           "train_local_agent"]

SUFFIX = "-phi"  # run directory name of a variant arm: <agent>-phi
IDENTITY_KEYS_EXTRA = ("actor_inputs",)


def build_local_agent(obs_dim: int, action_dim: int, cfg: dict) -> LocalInputsHIQL:
    """The variant of a HIQL agent (``cfg['base']`` must be hiql), initialised per component from ``cfg['seed']``."""
    if cfg.get("base") != "hiql":
        raise ProbeError(f"--actor-inputs phi needs a HIQL agent, got {cfg.get('agent')!r}")
    from probe.data.segments import window_len

    agent = LocalInputsHIQL(obs_dim, action_dim, cfg, window_len(cfg["k"], cfg["stride"]) if cfg.get("aux") else None)
    if cfg.get("seed") is not None:
        agent.initialise(int(cfg["seed"]))
    return agent


def train_local_agent(agent_name: str, train_data: dict, cfg: dict, directory: Path, progress: bool = True,
                      device: str = "cpu", aux_data: dict | None = None) -> dict:
    """Train (or resume) the variant of ``agent_name`` to ``cfg['steps']`` as :func:`probe.training.loop.train_agent`
    does (the same loop and sampler streams, no validation data); returns the final metrics row."""
    from probe.training.loop import train_runs
    from probe.training.runs import AGENT_IDENTITY_KEYS

    return train_runs("agent", agent_name, train_data, None, [cfg], [directory],
                      build=lambda c: build_local_agent(c["obs_dim"], c["action_dim"], c),
                      identity_keys=AGENT_IDENTITY_KEYS + IDENTITY_KEYS_EXTRA, extra={"actor_inputs": "phi"},
                      desc=agent_name + SUFFIX, progress=progress, device=device, aux_data=aux_data)[0]


def load_local_agent(directory: Path, device: str = "cpu") -> tuple[LocalInputsHIQL, dict]:
    """A trained variant agent and its config (with ``step``) from its run directory."""
    from probe.training.runs import read_run, restored

    ckpt_path, ckpt = read_run(directory)
    cfg = ckpt["config"]
    if cfg.get("actor_inputs") != "phi":
        raise ProbeError(f"{directory} is not an --actor-inputs phi run")
    agent, cfg = restored(build_local_agent(cfg["obs_dim"], cfg["action_dim"], cfg), ckpt, ckpt_path)
    return agent.to(device), cfg
