"""Hierarchical offline RL agents (HIQL, HGCBC) and their CARL / ablation variants."""

from __future__ import annotations

from models.agents.base import HierarchicalAgent
from models.agents.hgcbc import HGCBC
from models.agents.hiql import HIQL


def build_agent(obs_dim: int, action_dim: int, cfg: dict, window_len: int | None = None) -> HierarchicalAgent:
    """The agent named by ``cfg['base']`` (``hiql`` or ``hgcbc``), auxiliary objective ``cfg['aux']``.

    With ``cfg['seed']``, every network is initialised from its own (seed, name) generator
    (:meth:`HierarchicalAgent.initialise`). ``window_len``: actions per segment window of the
    auxiliary objective (needed when ``cfg['aux']`` is set; ``probe.data.segments.window_len``).
    """
    classes = {"hiql": HIQL, "hgcbc": HGCBC}
    if cfg["base"] not in classes:
        raise ValueError(f"unknown agent {cfg['base']!r}")
    agent = classes[cfg["base"]](obs_dim, action_dim, cfg, window_len)
    if cfg.get("seed") is not None:
        agent.initialise(int(cfg["seed"]))  # per-network seeds: common random numbers across agents
    return agent


__all__ = ["HGCBC", "HIQL", "HierarchicalAgent", "build_agent"]
