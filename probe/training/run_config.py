"""The config a training run is started with: one builder for `probe train`, `train-ablations` and `probe sweep`.

A run config is the family's or agent's defaults (:mod:`probe.config.defaults`), then the caller's
overrides (budget, k, the temperature τ, rep_dim, ...), then the dataset's identity (name, path, source,
sha256) and the seed. Every override must name an existing config key, so that a typo in a
sweep spec or a flag that no longer exists fails before anything trains.
"""

from __future__ import annotations

from probe.config import defaults as config
from probe.core import io as pio
from probe.core.errors import ProbeError
from probe.data import datasets
from probe.data.generate import resolve_or_generate
from probe.training.runs import LEGACY_KEYS

KINDS = ("agent", "method")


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


def build_run_config(kind: str, target: str, ref: datasets.DatasetRef, family_name: str, *, seed: int,
                     preset: str = "cpu", overrides: dict | None = None, sha256: str | None = None,
                     where: str | None = None) -> dict:
    """The full config of one run of an agent (``kind="agent"``) or encoder method (``kind="method"``).

    ``family_name`` is the dataset name that picks the family (see :func:`resolve_run_dataset`);
    ``overrides`` are applied in order and must name existing keys (``where`` names the caller in the
    error); ``sha256`` is the training file's hash (computed when not given).
    """
    if kind == "agent":
        cfg = config.agent_config(target, family_name, preset)
    elif kind == "method":
        cfg = config.config_for(datasets.env_family(family_name), preset)
    else:
        raise ProbeError(f"unknown run kind {kind!r} (known: {', '.join(KINDS)})")
    for key, value in (overrides or {}).items():
        if key not in cfg:
            renamed = f" (it is now {LEGACY_KEYS[key]!r})" if key in LEGACY_KEYS else ""
            raise ProbeError(f"{where or target}: override {key!r} is not a config key of {target}{renamed}")
        check_override_type(key, value, cfg[key], where or target)
        cfg[key] = value
    cfg.update(dataset=ref.name, dataset_path=str(ref.train_path), dataset_source=ref.source,
               dataset_sha256=sha256 or pio.sha256_file(ref.train_path), seed=seed)
    if kind == "agent":
        cfg["env_name"] = datasets.env_name_for(family_name)
    return cfg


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
