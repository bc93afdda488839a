"""The config a training run is started with: one builder for `probe train`, `train-ablations` and `probe sweep`.

A run config is the family's or agent's defaults (:mod:`probe.config.defaults`), then the caller's
overrides (budget, k, the temperature τ, rep_dim, ...), then the dataset's identity (name, path, source,
sha256) and the seed. Every override must name an existing config key, so that a typo in a
sweep spec or a flag that no longer exists fails before anything trains.

The finished config then goes through the checks a run makes of it once it starts
(:func:`check_run_config`): the caps, the precision, the model built from it (on the meta
device) and the segment index of its k and stride on the files' longest trajectories. A value
that would fail a run (``checkpoint_interval = 0``, ``precision = "fp8"``, a k longer than
every trajectory) is a one-line error before anything trains, in ``probe train``,
``train-ablations`` and every trial of a sweep and its dry run alike.
"""

from __future__ import annotations

import functools
import os
from pathlib import Path

import numpy as np
import torch

from probe.config import defaults as config
from probe.config import limits, schema
from probe.core import io as pio
from probe.core.errors import ProbeError
from probe.data import datasets
from probe.data.generate import resolve_or_generate
from probe.data.observations import observation_sizes
from probe.data.segments import SegmentIndex
from probe.training.runs import LEGACY_KEYS
from probe.training.steps import autocast
from probe.training.trainables import trainable_for


def resolve_run_dataset(env: str | None, dataset: str | None = None, progress: bool = True
                        ) -> tuple[datasets.DatasetRef, str]:
    """The dataset of ``--env``/``--dataset`` (the default pointmaze is generated once when missing), and the
    dataset name whose family sets the config and the env: the source's name for a filtered copy (its
    metadata's ``base_name``), else the file's own name, or ``--env``'s canonical name when a ``--dataset``
    file is named outside every known family."""
    ref = resolve_or_generate(env, dataset, progress=progress)
    name = datasets.base_name_of(ref) or ref.name  # a filtered copy (probe data filter) trains as its source
    if datasets.env_family(name) not in config.FAMILIES:
        name = datasets.canonical_name(env or "pointmaze")
    return ref, name


def build_run_config(target: str, ref: datasets.DatasetRef, family_name: str, *, seed: int, preset: str = "cpu",
                     overrides: dict | None = None, sha256: str | None = None,
                     where: str | None = None) -> schema.RunSpec:
    """The spec of one run of the agent or encoder method ``target``: an :class:`probe.config.schema.AgentSpec` for
    an agent of :data:`probe.config.defaults.AGENTS`, else a :class:`probe.config.schema.MethodSpec`.

    ``family_name`` is the dataset name that picks the family (see :func:`resolve_run_dataset`);
    ``overrides`` are applied in order and must name existing keys (``where`` names the caller in the
    error); ``sha256`` is the training file's hash (computed when not given).
    """
    agent = target in config.AGENTS
    cfg = config.agent_config(target, family_name, preset) if agent else \
        config.config_for(datasets.env_family(family_name), preset)
    for key, value in (overrides or {}).items():
        if key not in cfg:
            renamed = f" (it is now {LEGACY_KEYS[key]!r})" if key in LEGACY_KEYS else ""
            raise ProbeError(f"{where or target}: override {key!r} is not a config key of {target}{renamed}")
        check_override_type(key, value, cfg[key], where or target)
        cfg[key] = value
    cfg.update(dataset=ref.name, dataset_path=str(ref.train_path), dataset_source=ref.source,
               dataset_sha256=sha256 or pio.sha256_file(ref.train_path), seed=seed)
    if agent:
        cfg["env_name"] = datasets.env_name_for(family_name)
    spec = (schema.AgentSpec if agent else schema.MethodSpec).from_json(cfg, where or target)
    check_run_config(spec, target, ref, where or target)
    return spec


def check_run_config(cfg, target: str, ref: datasets.DatasetRef, where: str) -> None:
    """ProbeError (naming ``where``) unless a run of ``cfg`` could start on ``ref``'s files: every value within
    its cap (:func:`probe.config.limits.check_config_value`; the intervals at least 1), the precision a run's
    autocast takes, the model of ``target`` built from it (on the meta device: nothing is allocated), and the
    segment index of its k and stride (:class:`probe.data.segments.SegmentIndex`, where the run builds one: every
    method, and an agent with an auxiliary objective) on the train and -val files' longest trajectories."""
    for key, value in cfg.items():
        limits.check_config_value(key, value, f"{where}: {key}")

    try:
        autocast(cfg)
        _build_on_meta(cfg, target, ref)
    except ProbeError as exc:
        raise ProbeError(f"{where}: {exc}") from None
    if trainable_for(cfg).uses_segments(cfg):
        for path in (ref.train_path, ref.val_path):
            if path is None:
                continue
            try:
                SegmentIndex(_longest_trajectory(path), cfg["k"], cfg["stride"])
            except ProbeError as exc:
                raise ProbeError(f"{where}: {exc} in {path}") from None


def _build_on_meta(cfg, target: str, ref: datasets.DatasetRef) -> None:
    """Build the run's model as the run does (sizes from the train file's headers), on the meta device."""
    headers = datasets.npz_headers(ref.train_path)
    datasets.check_widths(headers, {}, None, ref.train_path)  # 2-D observations and actions, as the loader checks
    full = {k: v for k, v in cfg.items() if k != "seed"}  # no per-network initialisation on the meta device
    full.update(observation_sizes(headers["observations"][0]), action_dim=int(headers["actions"][0][1]), method=target)
    try:
        with torch.device("meta"):
            trainable_for(cfg).build(full)
    except (TypeError, ValueError, KeyError, RuntimeError) as exc:
        message = str(exc).splitlines()[0][:200] if str(exc) else type(exc).__name__
        raise ProbeError(f"the config does not build a {target} model ({message})") from None


def _longest_trajectory(path: Path) -> dict:
    """A stand-in of one file for :class:`probe.data.segments.SegmentIndex`: its longest trajectory alone, in the
    compact format a run loads (``valids`` 0 on the last state), so that the index's checks of k and stride see
    what they would see on the whole file, without its size."""
    st = os.stat(path)
    length = _longest_length(str(path), st.st_size, st.st_mtime_ns)
    if length == 0:
        raise ProbeError("the file has 0 steps; need at least one full trajectory")
    valids = np.ones(length, dtype=np.float32)
    valids[-1:] = 0.0
    return {"observations": valids[:, None], "valids": valids}


@functools.lru_cache(maxsize=8)
def _longest_length(path: str, size: int, mtime_ns: int) -> int:
    """Steps of a file's longest trajectory, from its raw terminals (cached per file version: a sweep checks every
    trial's config on the same files)."""
    terminals = datasets.read_arrays(path, ("terminals",))["terminals"]
    datasets.check_terminals(terminals, path)
    if not len(terminals):
        return 0
    starts, ends = datasets.trajectory_bounds(terminals)
    return int((ends - starts + 1).max())


def _kind_of(value) -> str:
    if isinstance(value, bool):
        return "true or false"
    if isinstance(value, int):
        return "an integer"
    if isinstance(value, float):
        return "a number"
    if isinstance(value, str):
        return "a string"
    if isinstance(value, (tuple, list)):
        return "a list"
    return type(value).__name__


def check_override_type(key: str, value, default, where: str) -> None:
    """ProbeError unless an override ``value`` has the kind of the key's ``default`` (a bool for a bool, an integer
    for an integer, a number for a float, a string for a string, a list for a tuple); a key whose default is None
    takes anything. The caps (:mod:`probe.config.limits`) bound the numbers; this catches, e.g., ``rep_dim = "100"``
    or ``layer_norm = 1`` before a trial starts."""
    if default is None:
        return
    want = _kind_of(default)
    have = _kind_of(value)
    if want == "a number" and have == "an integer":
        return
    if have != want:
        raise ProbeError(f"{where}: override {key} = {value!r} must be {want} (its default is {default!r})")


def agent_arm(agent: str, rep_dim: int | None, family_name: str, preset: str = "cpu") -> tuple[str, dict]:
    """The run-directory name of an agent and the override its ``--rep-dim`` implies:
    ``hiql --rep-dim 100`` trains into ``hiql-rep100/``; the agent's own width keeps its plain name."""
    if rep_dim is None or rep_dim == config.agent_config(agent, family_name, preset)["rep_dim"]:
        return agent, {}
    return f"{agent}-rep{rep_dim}", {"rep_dim": rep_dim}
