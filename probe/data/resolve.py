"""Where a dataset is: names, env families and env ids, probe's data directory, and finding the files.

Resolution order for a dataset name:
  1. ``--dataset PATH`` (the user's file, official or not),
  2. OGBench's own ``~/.ogbench/data/<name>.npz`` (the official files),
  3. probe's generated data (``$PROBE_DATA`` or ``~/.cache/probe/data``),
  4. for humanoidmaze only: the sample shipped inside the package (``probe/data/samples``).

:func:`find_dataset` applies that order; :func:`probe.data.datasets.resolve_dataset` also checks the files.
"""

from __future__ import annotations

import dataclasses
import os
import re
from pathlib import Path

from probe.config.defaults import FAMILIES, VISUAL_FAMILIES, base_family, dataset_family, is_visual
from probe.core import io as pio
from probe.core.errors import ProbeError
from probe.data.npz_files import check_regular_file
from probe.envs import ids as envs

# Short names accepted by --env: the medium navigate datasets.
ENV_ALIASES = {
    "pointmaze": "pointmaze-medium-navigate-v0",
    "antmaze": "antmaze-medium-navigate-v0",
    "humanoidmaze": "humanoidmaze-medium-navigate-v0",
    "visual-antmaze": "visual-antmaze-medium-navigate-v0",
    "visual-humanoidmaze": "visual-humanoidmaze-medium-navigate-v0",
    # the visual manipulation tasks of the paper's visual table, by OGBench's play datasets
    "visual-cube-single": "visual-cube-single-play-v0",
    "visual-scene": "visual-scene-play-v0",
    "visual-puzzle-3x3": "visual-puzzle-3x3-play-v0",
}
SAMPLES_DIR = Path(__file__).parent / "samples"
# Known widths per env family (the same for every maze size); other families read the
# OGBench env's observation and action spaces. A visual maze keeps its state twin's actions, qpos and qvel
# (:func:`expected_widths`); its observations are frames (:data:`probe.data.frames.checks.FRAME_SHAPE`), not columns.
FAMILY_WIDTHS = {
    "pointmaze": {"observations": 2, "actions": 2, "qpos": 2, "qvel": 2},
    "antmaze": {"observations": 29, "actions": 8, "qpos": 15, "qvel": 14},
    "humanoidmaze": {"observations": 69, "actions": 21, "qpos": 28, "qvel": 27},
}


# The env families whose names probe reads: the state families of --env's short names and OGBench's visual suite.
NAMED_FAMILIES = tuple(dict.fromkeys([dataset_family(n) for n in ENV_ALIASES.values()] + list(VISUAL_FAMILIES)))


@dataclasses.dataclass(frozen=True)
class DatasetRef:
    """Where a dataset lives and what it is.

    ``source`` is ``official`` (OGBench's own file), ``generated`` (made by probe),
    ``sample`` (probe's shipped sample) or ``user`` (``--dataset PATH``, origin unknown
    unless a probe metadata file sits beside it).
    """

    name: str
    train_path: Path
    val_path: Path | None
    source: str

    @property
    def meta_path(self) -> Path:
        """The probe metadata file that would sit beside the train file."""
        return metadata_path(self.train_path)

    def metadata(self) -> dict | None:
        """The probe metadata of the file, or None for files probe did not make."""
        return read_metadata(self.meta_path)


def read_metadata(path: Path) -> dict | None:
    """A probe metadata file as a dict, None when absent; ProbeError when it is not a JSON object."""
    path = Path(path)
    if not path.exists():
        return None
    check_regular_file(path, "metadata file")
    target = path.resolve() if path.is_symlink() else path  # a link beside a linked dataset: read what it names
    try:  # its size capped (a sparse 5 GB file is refused unread) and its nesting too (json recurses per level)
        meta = pio.loads_json_bounded(pio.read_text_bounded(target, pio.READ_CAPS["json"]), f"metadata file {path}")
    except ValueError as exc:
        raise ProbeError(f"corrupt metadata file {path}: {exc}") from None
    if not isinstance(meta, dict):
        raise ProbeError(f"corrupt metadata file {path}: expected a JSON object, found a {type(meta).__name__}")
    return meta


def safe_name(name: str) -> str:
    """A dataset name derived from a file name, usable as one directory level under ``--out``:
    characters other than letters, digits and ``._+-`` become ``_``, ``..`` and leading dots go."""
    name = re.sub(r"[^A-Za-z0-9._+-]", "_", name).replace("..", "_").lstrip(".")
    return name or "dataset"


def metadata_path(train_path: Path) -> Path:
    """``foo.npz`` -> ``foo.meta.json``."""
    train_path = Path(train_path)
    return train_path.with_name(train_path.name.removesuffix(".npz") + ".meta.json")


def val_path_for(train_path: Path) -> Path:
    """``foo.npz`` -> ``foo-val.npz`` (OGBench's convention)."""
    train_path = Path(train_path)
    return train_path.with_name(train_path.name.removesuffix(".npz") + "-val.npz")


def data_dir() -> Path:
    """Directory of probe's generated datasets: ``$PROBE_DATA`` (when set and not empty) or ``~/.cache/probe/data``.

    ProbeError when that path is there but is not a directory (a file, a FIFO): probe would look for datasets in it
    and write generated ones into it.
    """
    setting = os.environ.get("PROBE_DATA") or None
    path = Path(setting or "~/.cache/probe/data").expanduser()
    if os.path.lexists(path) and not path.is_dir():
        what = f"PROBE_DATA={setting}" if setting else str(path)
        raise ProbeError(f"{what} is not a directory: probe keeps its generated datasets in a "
                         "directory; point PROBE_DATA at one")
    return path


def ogbench_dir() -> Path:
    """OGBench's own dataset directory (``~/.ogbench/data``)."""
    return Path("~/.ogbench/data").expanduser()


def canonical_name(env_or_name: str) -> str:
    """Map ``--env`` short names to OGBench dataset names; validate the name's shape."""
    name = ENV_ALIASES.get(env_or_name, env_or_name)
    family = dataset_family(name) if isinstance(name, str) else None
    if family not in NAMED_FAMILIES or not name.endswith("-v0") or name.count("-") < 3:
        raise ProbeError(
            f"unknown env or dataset {env_or_name!r}: use one of {sorted(ENV_ALIASES)} "
            f"or an OGBench dataset name such as {ENV_ALIASES['pointmaze']!r}"
        )
    return name


def env_family(name: str) -> str:
    """The env family of an OGBench dataset or env name (``pointmaze``, ``humanoidmaze``, ``visual-cube``, ...):
    :func:`probe.config.defaults.dataset_family`."""
    return dataset_family(name)


def env_name_for(dataset_name: str) -> str:
    """OGBench env id of a dataset name: drop the dataset type (``navigate``, ...)."""
    parts = dataset_name.split("-")
    return "-".join(parts[:-2] + parts[-1:])


def find_dataset(env_or_name: str | None = None, dataset_path: str | Path | None = None) -> DatasetRef | None:
    """Resolve a dataset by the documented order, or None when nothing exists yet."""
    if dataset_path is not None:
        path = Path(dataset_path).expanduser()
        if not path.exists():
            raise ProbeError(f"dataset file not found: {path}")
        if path.is_dir():
            raise ProbeError(f"dataset {path} is a directory, not an npz file")
        check_regular_file(path, "dataset")
        name = safe_name(path.name.removesuffix(".npz"))
        val = val_path_for(path)
        source = (read_metadata(metadata_path(path)) or {}).get("source", "user")
        if path.resolve().parent == SAMPLES_DIR.resolve():  # the shipped sample, named one way everywhere
            source = "sample"
        return DatasetRef(name, path, val if val.exists() else None, str(source))
    name = canonical_name(env_or_name or "pointmaze")
    for directory, source in ((ogbench_dir(), "official"), (data_dir(), "generated"), (SAMPLES_DIR, "sample")):
        path = directory / f"{name}.npz"
        if path.exists():
            if source == "sample" and env_family(name) not in SAMPLE_FAMILIES:
                continue
            val = val_path_for(path)
            return DatasetRef(name, path, val if val.exists() else None, source)
    return None


# Dataset names probe's generators can make (the medium navigate datasets the paper studies),
# by env family; the generators themselves are in :mod:`probe.data.generate`.
GENERATABLE = {
    "pointmaze": ("pointmaze-medium-navigate-v0",),
    "humanoidmaze": ("humanoidmaze-medium-navigate-v0",),
    "visual-humanoidmaze": ("visual-humanoidmaze-medium-navigate-v0",),
}
SAMPLE_FAMILIES = ("humanoidmaze",)  # the families whose shipped sample (probe/data/samples) a name may resolve to


def can_generate(name: str) -> bool:
    """Whether probe has a generator for this dataset name."""
    return name in GENERATABLE.get(env_family(name), ())


def family_of(ref: DatasetRef, env_or_name: str | None) -> str:
    """The env family of a dataset: its name's, or for a file with a name of its own, ``--env``'s."""
    family = env_family(ref.name)
    return family if is_known_family(family) else env_family(canonical_name(env_or_name or "pointmaze"))


def is_known_family(family: str) -> bool:
    """Whether ``family`` is one probe has a config for, or one of OGBench's visual families."""
    return family in FAMILIES or family in VISUAL_FAMILIES


def expected_widths(family: str, name: str | None = None) -> dict[str, int]:
    """Widths (columns) of observations and actions (and humanoid/ant qpos, qvel) for an env family.

    Maze families have fixed widths; for the others the OGBench env of ``name`` is built and
    its spaces read (empty when the name is not an OGBench dataset name). A visual family has its state twin's
    widths but observations, which are frames (checked by :func:`probe.data.frames.check_observation_layout`);
    its actions are read from the state twin's env, which renders nothing.
    """
    if is_visual(family):
        state = expected_widths(base_family(family), name and name.removeprefix("visual-"))
        return {key: width for key, width in state.items() if key != "observations"}
    if family in FAMILY_WIDTHS:
        return dict(FAMILY_WIDTHS[family])
    if not name:
        return {}
    env_id = env_name_for(name)
    if env_id not in envs.known_env_ids():
        return {}
    env = envs.make_env(env_id)
    try:
        return {"observations": int(env.observation_space.shape[0]), "actions": int(env.action_space.shape[0])}
    finally:
        env.close()
