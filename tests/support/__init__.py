"""Helpers that only the tests use (kept out of the library)."""

from __future__ import annotations

import importlib.util
from pathlib import Path

from probe.config import defaults as config
from probe.core import io as pio
from probe.training.runs import build_agent_for
from probe.training.trainables import MethodTrainable


def build_agent(obs_dim: int, action_dim: int, cfg: dict):
    """The agent of ``cfg`` at the given sizes, built as probe's training builds it
    (:func:`probe.training.runs.build_agent_for`: the auxiliary window from ``cfg``'s k and stride)."""
    return build_agent_for(dict(cfg, obs_dim=obs_dim, action_dim=action_dim))


def tiny_method_config(dataset_path, steps: int, seed: int) -> dict:
    """A small pointmaze method config (k 5, batch 32, φ of width 32) for ``steps`` steps, validated and
    checkpointed every 10 steps, with the identity of the dataset file at ``dataset_path``."""
    cfg = config.config_for("pointmaze")
    cfg.update(steps=steps, batch_size=32, k=5, seed=seed, eval_interval=10, checkpoint_interval=10,
               phi_hidden=(32, 32), psi_hidden=(32,), head_hidden=(32,), rep_dim=8, eval_batches=2,
               dataset="tiny", dataset_sha256=pio.sha256_file(dataset_path))
    return cfg


STUDIES = Path(__file__).resolve().parents[2] / "studies"


def study_module(study: str, name: str):
    """``studies/<study>/<name>.py`` as a module, loaded from its path (the study folders are not packages)."""
    path = STUDIES / study / f"{name}.py"
    spec = importlib.util.spec_from_file_location(f"test_{study.replace('-', '_').strip('.')}_{name}", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


class ToyTrainable(MethodTrainable):
    """A :class:`probe.training.trainables.Trainable` of a hand-made model, for the loop's own tests:
    ``sample_batch(rng, step)`` and ``sample_val(rng)`` draw its batches, ``after`` runs after each step
    (a method's other answers: no target network, the model is its own encoder)."""

    def __init__(self, model, sample_batch, sample_val=None, identity_keys=("method", "seed"), after=None):
        self.model, self.sample_batch, self.sample_val, self.after = model, sample_batch, sample_val, after
        self.identity_keys = tuple(identity_keys)

    def build(self, cfg):
        """The model given."""
        return self.model

    def samplers(self, train_data, val_data, cfgs, models, device, aux_data=None):
        """The batch functions given, in the loop's ``(i, rng, step)`` form."""
        val = (lambda i, rng: self.sample_val(rng)) if self.sample_val is not None else None
        return (lambda i, rng, step: self.sample_batch(rng, step)), val

    def after_step(self, model):
        """The hook given."""
        return self.after


def toy_data(obs_dim: int, action_dim: int) -> dict:
    """The arrays the loop reads the sizes from: one step of the given widths."""
    import numpy as np

    return {"observations": np.zeros((1, obs_dim), np.float32), "actions": np.zeros((1, action_dim), np.float32)}


def agent_sweep_spec(name: str, dataset, out, *, agents=("hgcbc",), seeds: str = "0", steps: int = 20,
                     eval_every: int = 20, extra: str = "") -> str:
    """The text of a small agent sweep spec on pointmaze (batch 32, one episode of task 1 per evaluation);
    ``extra``: TOML lines after the agents (``compare``, arms, ``[overrides]``)."""
    listed = ", ".join(f'"{a}"' for a in agents)
    return (f'\nname = "{name}"\nkind = "agent"\nenv = "pointmaze"\ndataset = "{dataset}"\nseeds = "{seeds}"\n'
            f"steps = {steps}\nbatch_size = 32\neval_every = {eval_every}\neval_episodes = 1\neval_tasks = [1]\n"
            f'out = "{out}"\nagents = [{listed}]\n{extra}')
