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

GENERATORS = {
    "pointmaze": "probe.data.generate.pointmaze",
    "humanoidmaze": "probe.data.generate.humanoid",
}
# Dataset names each generator can make (the medium navigate datasets the paper studies).
SUPPORTED = {
    "pointmaze": ("pointmaze-medium-navigate-v0",),
    "humanoidmaze": ("humanoidmaze-medium-navigate-v0",),
}


def can_generate(name: str) -> bool:
    """Whether probe has a generator for this dataset name."""
    return name in SUPPORTED.get(name.split("-")[0], ())


def run_generator(name: str, out_dir: Path, *, force: bool = False, **options) -> list[Path]:
    """Run the generator for ``name``; raise ProbeError for names probe cannot make, and (before
    anything is written) for a non-default generation into a default data directory unless
    ``force`` (see :func:`check_default_name`)."""
    if not can_generate(name):
        supported = sorted(n for names in SUPPORTED.values() for n in names)
        raise ProbeError(f"probe cannot generate {name!r}; it can generate {supported}")
    module = importlib.import_module(GENERATORS[name.split("-")[0]])
    defaults = dict(seed=0, episodes=None, transitions=None, episode_steps=None, workers=None)
    defaults.update(options)
    if not force:
        check_default_name(name, Path(out_dir), module.changed_options(
            seed=defaults["seed"], episodes=defaults["episodes"], transitions=defaults["transitions"],
            episode_steps=defaults["episode_steps"]))
    return module.generate(name, Path(out_dir), **defaults)


def default_dirs() -> list[Path]:
    """The directories the default dataset lookup reads (:func:`probe.data.datasets.find_dataset`)."""
    from probe.data import datasets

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
