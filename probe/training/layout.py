"""Where a run lives: ``<out>/<dataset>/<method>/seed<S>``, and the check that a run is where its directory says."""

from __future__ import annotations

import re
from pathlib import Path

from probe.config import schema
from probe.config.defaults import AGENTS
from probe.core.errors import ProbeError
from probe.data import datasets


def run_dir(out: Path, dataset_name: str, method: str, seed: int) -> Path:
    """``<out>/<dataset>/<method>/seed<S>``."""
    return Path(out) / dataset_name / method / f"seed{seed}"


def check_layout(directory: Path, cfg: dict) -> None:
    """ProbeError unless a run in ``<out>/<dataset>/<method>/seed<S>`` holds that method (or agent)
    and a run of that dataset's env family (name and observation width). Run directories
    outside that layout (a copy elsewhere) are not checked."""
    # models (torch, ~0.7 s) only to check a run's method: run_dir and the layout import without it
    from models import METHODS

    directory = Path(directory)
    if not re.fullmatch(r"seed\d+", directory.name):
        return
    named = directory.parent.name
    found = schema.run_name(cfg)
    if (named in METHODS or named in AGENTS) and found != named:
        raise ProbeError(f"{directory} holds a {found!r} run, not {named!r} as its directory says; "
                         "remove it or train it again")
    family = datasets.env_family(directory.parent.parent.name)
    if family in datasets.FAMILY_WIDTHS:
        run_family = datasets.env_family(str(cfg.get("dataset", "")))
        if run_family in datasets.FAMILY_WIDTHS and run_family != family:
            raise ProbeError(f"{directory} holds a run trained on {cfg.get('dataset')!r} ({run_family}), not a "
                             f"{family} run; remove it or train it again")
        width = datasets.FAMILY_WIDTHS[family].get("observations")  # none for frames: their shape is the data's
        if width is not None and cfg.get("obs_dim") != width:
            raise ProbeError(f"{directory}: its run has observation width {cfg.get('obs_dim')}, but {family} "
                             f"expects {width}; remove it or train it again")
