"""What trains: one small protocol for the encoder methods and the hierarchical agents.

The training loop (:func:`probe.training.loop.train`) asks a :class:`Trainable` for the four things
that differ between a CARL-style method and an agent: how to build a seed's model, the batch
samplers, the config keys a resumed run must agree on, and what runs after each optimiser step
(the agents' target update; with vectorised seeds the (online, target) parameter pairs instead).
:func:`trainable_for` picks the one of a run's spec (:mod:`probe.config.schema`); a study with a
model of its own (the rooms φ-input variant) passes a subclass of :class:`AgentTrainable`.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Protocol

import torch

from models import build_method
from models.agents import build_agent
from probe.config.schema import AgentSpec, MethodSpec, RunSpec, spec_class
from probe.data.segments import window_len
from probe.training.samplers import agent_samplers, method_samplers


class Trainable(Protocol):
    """The parts of a run that depend on what is trained."""

    identity_keys: tuple[str, ...]  #: config keys a checkpoint must agree on to be resumed

    def build(self, cfg: Mapping) -> torch.nn.Module:
        """The model of one seed's config (called right after ``torch.manual_seed(cfg['seed'])``)."""

    def samplers(self, train_data: dict, val_data: dict | None, cfgs: list, models: list, device: str,
                 aux_data: dict | None) -> tuple[Callable, Callable | None]:
        """``(sample_batch(i, rng, step), sample_val(i, rng) or None)`` of the seeds' runs."""

    def after_step(self, model) -> Callable[[], None] | None:
        """What runs after every optimiser step of one seed (None: nothing)."""

    def target_pairs(self, model) -> list | None:
        """(online, target) parameters soft-updated after each step when seeds are vectorised (None: none)."""

    def encoder(self, model) -> torch.nn.Module:
        """φ of a trained model, with ``embed(s, g)``: what probe umap and neighbours embed with."""

    def uses_segments(self, cfg: Mapping) -> bool:
        """Whether a run of ``cfg`` draws k-step segments (its k and stride must fit the data's trajectories)."""


class MethodTrainable:
    """CARL and its three ablations (:func:`models.build_method`), trained on CARL segments."""

    identity_keys = MethodSpec.identity_keys()

    def build(self, cfg: Mapping) -> torch.nn.Module:
        """The method of ``cfg['method']``, sized to its segment window."""
        return build_method(cfg["method"], cfg["obs_dim"], cfg["action_dim"], cfg,
                            window_len=window_len(cfg["k"], cfg["stride"]))

    def samplers(self, train_data, val_data, cfgs, models, device, aux_data=None):
        """:func:`probe.training.samplers.method_samplers` (a method has no auxiliary data)."""
        return method_samplers(train_data, val_data, cfgs, models, device)

    def after_step(self, model):
        """Nothing: a method has no target network."""
        return None

    def target_pairs(self, model):
        """None: a method has no target network."""
        return None

    def encoder(self, model):
        """The method itself (its ``embed`` is φ's)."""
        return model

    def uses_segments(self, cfg):
        """Always: a method trains on segments."""
        return True


class AgentTrainable:
    """HIQL, HGCBC and their CARL or ablation variants (:func:`probe.training.runs.build_agent_for`)."""

    identity_keys = AgentSpec.identity_keys()

    def build(self, cfg: Mapping) -> torch.nn.Module:
        """The agent of ``cfg['agent']``, each network initialised from ``cfg['seed']``."""
        return build_agent_for(cfg)

    def samplers(self, train_data, val_data, cfgs, models, device, aux_data=None):
        """:func:`probe.training.samplers.agent_samplers`."""
        return agent_samplers(train_data, val_data, cfgs, models, device, aux_data)

    def after_step(self, model):
        """The agent's soft target update."""
        return model.update_target

    def target_pairs(self, model):
        """The agent's (online, target) parameter pairs."""
        return model.target_pairs()

    def encoder(self, model):
        """The agent's φ (its value network's encoder)."""
        return model.encoder

    def uses_segments(self, cfg):
        """With an auxiliary objective (its segments)."""
        return bool(cfg.get("aux"))


def build_agent_for(cfg: Mapping):
    """The agent of a run config (``obs_dim``, ``action_dim`` and the agent's settings), its
    auxiliary objective sized to the config's segment window (``k``, ``stride``)."""
    aux_window = window_len(cfg["k"], cfg["stride"]) if cfg.get("aux") else None
    return build_agent(cfg["obs_dim"], cfg["action_dim"], cfg, aux_window)


_BY_SPEC: dict[type[RunSpec], Trainable] = {MethodSpec: MethodTrainable(), AgentSpec: AgentTrainable()}


def trainable_for(cfg: Mapping) -> Trainable:
    """The :class:`Trainable` of a run's config (its spec class, :func:`probe.config.schema.spec_class`)."""
    return _BY_SPEC[spec_class(cfg)]
