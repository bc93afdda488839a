"""Helpers that only the tests use (kept out of the library)."""

from __future__ import annotations

from probe.training.runs import build_agent_for


def build_agent(obs_dim: int, action_dim: int, cfg: dict):
    """The agent of ``cfg`` at the given sizes, built as probe's training builds it
    (:func:`probe.training.runs.build_agent_for`: the auxiliary window from ``cfg``'s k and stride)."""
    return build_agent_for(dict(cfg, obs_dim=obs_dim, action_dim=action_dim))
