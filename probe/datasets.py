"""Find, load and validate OGBench-format datasets.

Resolution order for a dataset name (DESIGN §3):
  1. ``--dataset PATH`` (the user's file, official or not),
  2. OGBench's own ``~/.ogbench/data/<name>.npz`` (the official files),
  3. probe's generated data (``$PROBE_DATA`` or ``~/.cache/probe/data``),
  4. for humanoidmaze only: the sample shipped inside the package (``probe/samples``).

Loading always goes through ``ogbench.load_dataset(path, compact_dataset=True,
add_info=True)``, followed by :func:`validate`.
"""

from __future__ import annotations

import dataclasses
import json
import os
import zipfile
from pathlib import Path

import numpy as np

from probe.errors import ProbeError
from probe.io import sha256_file

# Short names accepted by --env: the medium navigate datasets (DESIGN §3).
ENV_ALIASES = {
    "pointmaze": "pointmaze-medium-navigate-v0",
    "antmaze": "antmaze-medium-navigate-v0",
    "humanoidmaze": "humanoidmaze-medium-navigate-v0",
}
REQUIRED_KEYS = ("observations", "actions", "terminals")
SAMPLES_DIR = Path(__file__).parent / "samples"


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
        if self.meta_path.exists():
            try:
                return json.loads(self.meta_path.read_text())
            except json.JSONDecodeError as exc:
                raise ProbeError(f"corrupt metadata file {self.meta_path}: {exc}") from None
        return None


def metadata_path(train_path: Path) -> Path:
    """``foo.npz`` -> ``foo.meta.json``."""
    train_path = Path(train_path)
    return train_path.with_name(train_path.name.removesuffix(".npz") + ".meta.json")


def val_path_for(train_path: Path) -> Path:
    """``foo.npz`` -> ``foo-val.npz`` (OGBench's convention)."""
    train_path = Path(train_path)
    return train_path.with_name(train_path.name.removesuffix(".npz") + "-val.npz")


def data_dir() -> Path:
    """Directory of probe's generated datasets: ``$PROBE_DATA`` or ``~/.cache/probe/data``."""
    return Path(os.environ.get("PROBE_DATA", "~/.cache/probe/data")).expanduser()


def ogbench_dir() -> Path:
    """OGBench's own dataset directory (``~/.ogbench/data``)."""
    return Path("~/.ogbench/data").expanduser()


def canonical_name(env_or_name: str) -> str:
    """Map ``--env`` short names to OGBench dataset names; validate the name's shape."""
    name = ENV_ALIASES.get(env_or_name, env_or_name)
    family = name.split("-")[0]
    known = {n.split("-")[0] for n in ENV_ALIASES.values()}
    if family not in known or not name.endswith("-v0") or name.count("-") < 3:
        raise ProbeError(
            f"unknown env or dataset {env_or_name!r}: use one of {sorted(ENV_ALIASES)} "
            f"or an OGBench dataset name such as {ENV_ALIASES['pointmaze']!r}"
        )
    return name


def env_family(name: str) -> str:
    """First word of an OGBench dataset or env name (``pointmaze``, ``humanoidmaze``, ...)."""
    return name.split("-")[0]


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
        name = path.name.removesuffix(".npz")
        val = val_path_for(path)
        meta_file = metadata_path(path)
        source = "user"
        if meta_file.exists():
            try:
                source = json.loads(meta_file.read_text()).get("source", "user")
            except json.JSONDecodeError:
                source = "user"
        return DatasetRef(name, path, val if val.exists() else None, source)
    name = canonical_name(env_or_name or "pointmaze")
    for directory, source in ((ogbench_dir(), "official"), (data_dir(), "generated"), (SAMPLES_DIR, "sample")):
        path = directory / f"{name}.npz"
        if path.exists():
            if source == "sample" and env_family(name) != "humanoidmaze":
                continue
            val = val_path_for(path)
            return DatasetRef(name, path, val if val.exists() else None, source)
    return None


def resolve_dataset(env_or_name: str | None = None, dataset_path: str | Path | None = None,
                    generate_if_missing: bool = False, progress: bool = True) -> DatasetRef:
    """Resolve a dataset; optionally generate the default when none exists (pointmaze only)."""
    ref = find_dataset(env_or_name, dataset_path)
    if ref is not None:
        if ref.source == "sample":
            print(f"note: using probe's MPC humanoid sample ({ref.train_path}), not OGBench's dataset")
        return ref
    name = canonical_name(env_or_name or "pointmaze")
    from probe import generate

    if not generate_if_missing or not generate.can_generate(name):
        raise ProbeError(
            f"no dataset {name!r}: looked in {ogbench_dir()}, {data_dir()}"
            + ("" if generate.can_generate(name) else "; probe cannot generate it")
            + f"; pass --dataset PATH" + (f" or run `probe data generate {name}`" if generate.can_generate(name) else "")
        )
    print(f"no {name} dataset found; generating it into {data_dir()} (runs once)")
    generate.run_generator(name, data_dir(), seed=0, progress=progress)
    ref = find_dataset(name)
    assert ref is not None
    return ref


def load_dataset(path: str | Path) -> dict:
    """Load one OGBench ``.npz`` with OGBench's loader (compact, with qpos/qvel) and validate it."""
    import ogbench

    path = Path(path)
    if not path.exists():
        raise ProbeError(f"dataset file not found: {path}")
    try:
        with np.load(path) as raw:
            missing = [k for k in REQUIRED_KEYS if k not in raw.files]
        if missing:
            raise ProbeError(f"{path}: missing keys {missing} (an OGBench file has {list(REQUIRED_KEYS)})")
        data = ogbench.load_dataset(str(path), compact_dataset=True, add_info=True)
    except ProbeError:
        raise
    except (zipfile.BadZipFile, EOFError, OSError, ValueError, KeyError) as exc:
        raise ProbeError(f"{path}: not a readable npz ({type(exc).__name__}: {exc})") from None
    validate(data, str(path))
    return data


def validate(data: dict, where: str = "dataset") -> None:
    """Check keys, dtypes, equal lengths, finite values and at least one full trajectory."""
    for key in REQUIRED_KEYS:
        if key not in data:
            raise ProbeError(f"{where}: missing key {key!r}")
    n = len(data["observations"])
    for key in ("observations", "actions", "terminals", "valids", "qpos", "qvel"):
        if key not in data:
            continue
        arr = data[key]
        if len(arr) != n:
            raise ProbeError(f"{where}: {key} has {len(arr)} rows but observations has {n}")
        if key in ("observations", "actions", "qpos", "qvel"):
            if arr.ndim != 2:
                raise ProbeError(f"{where}: {key} must be 2-D (steps, dim), got shape {arr.shape}")
            if not np.issubdtype(arr.dtype, np.number):
                raise ProbeError(f"{where}: {key} has non-numeric dtype {arr.dtype}")
            if np.issubdtype(arr.dtype, np.floating) and not np.isfinite(arr).all():
                bad = int((~np.isfinite(arr)).any(axis=1).sum())
                raise ProbeError(f"{where}: {key} has non-finite values in {bad} rows")
        elif arr.ndim != 1:
            raise ProbeError(f"{where}: {key} must be 1-D, got shape {arr.shape}")
    if n < 2:
        raise ProbeError(f"{where}: has {n} steps; need at least one full trajectory")
    if not data["terminals"][-1]:
        raise ProbeError(f"{where}: the last step is not a trajectory end (truncated file?)")


def trajectory_bounds(terminals_raw: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(starts, ends) of each trajectory from a file's raw ``terminals`` (1 on each last step).

    ``ends`` are inclusive indices of the last state of each trajectory.
    """
    ends = np.flatnonzero(np.asarray(terminals_raw) > 0)
    starts = np.concatenate([[0], ends[:-1] + 1])
    return starts, ends


def dataset_bounds(data: dict) -> tuple[np.ndarray, np.ndarray]:
    """Trajectory (starts, inclusive ends) of a dataset loaded with :func:`load_dataset`.

    In OGBench's compact format, ``valids`` is 0 exactly on each trajectory's last state.
    """
    return trajectory_bounds(1.0 - np.asarray(data["valids"]))


def describe(ref: DatasetRef) -> dict:
    """Facts for ``probe data info``: steps, trajectories, shapes, source, sha256."""
    out = {"name": ref.name, "path": str(ref.train_path), "source": ref.source}
    meta = ref.metadata()
    if meta:
        out["source"] = meta.get("source", ref.source) if ref.source != "sample" else "sample"
        out["generator"] = meta.get("generator")
        if meta.get("note"):
            out["note"] = meta["note"]
    for split, path in (("train", ref.train_path), ("val", ref.val_path)):
        if path is None:
            out[split] = None
            continue
        with np.load(path) as raw:
            if "terminals" not in raw.files:
                raise ProbeError(f"{path}: missing key 'terminals'")
            term = raw["terminals"]
            shapes = {k: list(raw[k].shape) for k in raw.files}
        out[split] = {
            "path": str(path),
            "steps": int(len(term)),
            "trajectories": int(np.count_nonzero(term)),
            "shapes": shapes,
            "sha256": sha256_file(path),
        }
    return out
