"""Offline data generators, keyed by the dataset name's env family.

Each module provides ``generate(name, out_dir, *, seed, episodes, transitions,
episode_steps, workers, progress=True, **kwargs) -> list[Path]`` (options a generator
does not use arrive as None) and ``changed_options(seed, episodes, transitions,
episode_steps) -> list[str]``, the options that make a generation differ from its default.

A non-default generation is refused in a directory the default lookup reads
(``$PROBE_DATA`` or ``~/.cache/probe/data``, and ``~/.ogbench/data``) unless forced: every
command would otherwise train on it silently under the default dataset's name.
"""

from __future__ import annotations

import importlib
from pathlib import Path

from probe.core.errors import ProbeError
from probe.data import datasets
from probe.data.datasets import can_generate

GENERATORS = {
    "pointmaze": "probe.data.generate.pointmaze",
    "humanoidmaze": "probe.data.generate.humanoid",
    "visual-humanoidmaze": "probe.data.generate.visual_maze",
}


def resolve_or_generate(env_or_name: str | None = None, dataset_path: str | Path | None = None,
                        progress: bool = True) -> datasets.DatasetRef:
    """:func:`probe.data.datasets.resolve_dataset`, generating the default dataset first (into the probe
    data directory) when none exists and probe can make it."""
    if datasets.find_dataset(env_or_name, dataset_path) is None:
        name = datasets.canonical_name(env_or_name or "pointmaze")
        if datasets.can_generate(name):
            print(f"no {name} dataset found; generating it into {datasets.data_dir()} (runs once)")
            run_generator(name, datasets.data_dir(), seed=0, progress=progress)
    return datasets.resolve_dataset(env_or_name, dataset_path)


def run_generator(name: str, out_dir: Path, *, force: bool = False, **options) -> list[Path]:
    """Run the generator for ``name``; raise ProbeError for names probe cannot make, and (before
    anything is written) for a non-default generation into a default data directory unless
    ``force`` (see :func:`check_default_name`)."""
    if not can_generate(name):
        supported = sorted(n for names in datasets.GENERATABLE.values() for n in names)
        raise ProbeError(f"probe cannot generate {name!r}; it can generate {supported}")
    module = importlib.import_module(GENERATORS[datasets.env_family(name)])
    defaults = dict(seed=0, episodes=None, transitions=None, episode_steps=None, workers=None)
    defaults.update({key: value for key, value in options.items() if not (key == "source" and value is None)})
    if "source" in defaults and not getattr(module, "TAKES_SOURCE", False):
        raise ProbeError(f"--source applies to a rendered (visual) dataset, not to {name}")
    if not force:
        check_default_name(name, Path(out_dir), module.changed_options(
            seed=defaults["seed"], episodes=defaults["episodes"], transitions=defaults["transitions"],
            episode_steps=defaults["episode_steps"], source=defaults.get("source")))
    return module.generate(name, Path(out_dir), **defaults)


def default_dirs() -> list[Path]:
    """The directories the default dataset lookup reads (:func:`probe.data.datasets.find_dataset`)."""
    return [datasets.ogbench_dir(), datasets.data_dir()]


def check_default_name(name: str, out_dir: Path, changed: list[str]) -> None:
    """ProbeError when a generation with ``changed`` options (non-empty) would be written under
    the default name ``name`` into a directory every command reads by default."""
    if not changed:
        return
    target = Path(out_dir).expanduser().resolve()
    if target not in {d.expanduser().resolve() for d in default_dirs()}:
        return
    raise ProbeError(
        f"refusing to write a non-default {name} ({'; '.join(changed)}) into {target}, where every command "
        f"would use it as the default dataset: write it elsewhere with --out DIR (and use it with --dataset "
        f"DIR/{name}.npz), or pass --force to replace the default")
