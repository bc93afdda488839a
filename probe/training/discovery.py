"""Finding and loading the runs of a runs directory: ``<out>/<dataset>/<method>/seed<S>``.

:func:`find_runs` lists a dataset's runs by method; :func:`load_method`, :func:`load_agent` and
:func:`load_encoder` rebuild a trained model from its checkpoint (:mod:`probe.training.checkpoints`) through
the trainable of its config (:mod:`probe.training.trainables`), checked against the directory's place
(:func:`probe.training.runs.check_layout`); :func:`random_encoder` is the paper's untrained baseline.
"""

from __future__ import annotations

from pathlib import Path

import torch

from models import Method, build_method
from probe.config import schema
from probe.core import io as pio
from probe.core.errors import ProbeError
from probe.data.segments import window_len
from probe.training.checkpoints import load_checkpoint
from probe.training.layout import check_layout
from probe.training.trainables import build_agent_for, trainable_for

__all__ = ["find_runs", "load_agent", "load_encoder", "load_method", "random_encoder", "read_run", "restored"]


def read_run(directory: Path) -> tuple[Path, dict]:
    """A run directory's checkpoint path and its loaded checkpoint (checked against the directory's place)."""
    ckpt_path = Path(directory) / "checkpoint.pt"
    if not pio.check_regular(ckpt_path):
        raise ProbeError(f"no checkpoint in {directory}")
    ckpt = load_checkpoint(ckpt_path)
    check_layout(Path(directory), ckpt["config"])
    return ckpt_path, ckpt


def restored(model, ckpt: dict, ckpt_path: Path):
    """``model`` with the checkpoint's weights, in eval mode, and the run's config with ``step``."""
    try:
        model.load_state_dict(ckpt["model"])
    except RuntimeError as exc:
        raise ProbeError(f"checkpoint {ckpt_path} does not match its config: {str(exc).splitlines()[0]}") from None
    model.eval()
    return model, dict(ckpt["config"], step=ckpt["step"])


def load_method(directory: Path) -> tuple[Method, dict]:
    """The trained method and its config from a run directory (for embedding)."""
    ckpt_path, ckpt = read_run(directory)
    trainable = trainable_for(ckpt["config"])
    model, cfg = restored(trainable.build(ckpt["config"]), ckpt, ckpt_path)
    return trainable.encoder(model), cfg  # an agent's (probe train) is its φ


def find_runs(out: Path, dataset_name: str) -> dict[str, list[Path]]:
    """Every run directory with a checkpoint under ``<out>/<dataset>/``, by method name."""
    root = Path(out) / dataset_name
    runs: dict[str, list[Path]] = {}
    if not root.is_dir():
        return runs
    for ckpt in sorted(root.glob("*/seed*/checkpoint.pt")):
        runs.setdefault(ckpt.parent.parent.name, []).append(ckpt.parent)
    return runs


def random_encoder(family_cfg: dict, obs_dim: int, action_dim: int, seed: int = 0) -> tuple[Method, dict]:
    """The paper's random baseline: φ at its initialisation (seeded), never trained."""
    cfg = dict(family_cfg, method="random", seed=seed, obs_dim=obs_dim, action_dim=action_dim, step=0)
    torch.manual_seed(seed)
    model = build_method("random", obs_dim, action_dim, cfg, window_len=window_len(cfg["k"], cfg["stride"]))
    model.eval()
    return model, cfg


def load_agent(directory: Path, device: str = "cpu"):
    """The trained hierarchical agent and its config (with ``step``) from a ``probe train`` run directory."""

    ckpt_path, ckpt = read_run(directory)
    cfg = ckpt["config"]
    if schema.spec_class(cfg) is not schema.AgentSpec:
        raise ProbeError(f"{directory} is a {cfg.get('method')} encoder run, not an agent (probe train) run")
    agent, cfg = restored(build_agent_for(cfg), ckpt, ckpt_path)
    return agent.to(device), cfg


def load_encoder(directory: Path):
    """φ of an agent run (a module with ``embed(s, g)``) and its config: what probe umap/neighbours embed with."""
    agent, cfg = load_agent(directory)
    return agent.encoder, cfg
