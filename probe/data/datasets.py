"""Find, load and validate OGBench-format datasets.

Resolution order for a dataset name:
  1. ``--dataset PATH`` (the user's file, official or not),
  2. OGBench's own ``~/.ogbench/data/<name>.npz`` (the official files),
  3. probe's generated data (``$PROBE_DATA`` or ``~/.cache/probe/data``),
  4. for humanoidmaze only: the sample shipped inside the package (``probe/data/samples``).

Loading always goes through ``ogbench.load_dataset(path, compact_dataset=True,
add_info=True)``, followed by :func:`validate`.

One validation layer for dataset files: :func:`npz_headers` reads each member's header
without allocating (a text or ``.npy`` file under an ``.npz`` name, pickled, complex or
non-numeric members, a header claiming absurd sizes), :func:`check_widths` compares the
widths with the env family's (or the OGBench env's spaces), :func:`check_terminals` reads
the raw ``terminals`` before OGBench's compact loader rewrites the last one, and
:func:`validate` checks the loaded values. :func:`resolve_dataset` runs the header and
width checks on the train and val files and compares their sha256 with the metadata
before any command touches a run directory.
"""

from __future__ import annotations

import dataclasses
import json
import os
import re
import zipfile
from pathlib import Path

import numpy as np

from probe.core.errors import ProbeError
from probe.core.io import sha256_file

# Short names accepted by --env: the medium navigate datasets.
ENV_ALIASES = {
    "pointmaze": "pointmaze-medium-navigate-v0",
    "antmaze": "antmaze-medium-navigate-v0",
    "humanoidmaze": "humanoidmaze-medium-navigate-v0",
}
REQUIRED_KEYS = ("observations", "actions", "terminals")
SAMPLES_DIR = Path(__file__).parent / "samples"
# Known widths per env family (the same for every maze size); other families read the
# OGBench env's observation and action spaces.
FAMILY_WIDTHS = {
    "pointmaze": {"observations": 2, "actions": 2, "qpos": 2, "qvel": 2},
    "antmaze": {"observations": 29, "actions": 8, "qpos": 15, "qvel": 14},
    "humanoidmaze": {"observations": 69, "actions": 21, "qpos": 28, "qvel": 27},
}
MAX_ROWS = 10**9  # a header claiming more rows is refused before anything is allocated
MAX_ABS = 1e6  # finite values beyond this are refused (they train to NaN)
VALUE_KEYS = ("observations", "actions", "qpos", "qvel")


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
    try:
        meta = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError, OSError) as exc:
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
        if path.is_dir():
            raise ProbeError(f"dataset {path} is a directory, not an npz file")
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
            if source == "sample" and env_family(name) != "humanoidmaze":
                continue
            val = val_path_for(path)
            return DatasetRef(name, path, val if val.exists() else None, source)
    return None


# Dataset names probe's generators can make (the medium navigate datasets the paper studies),
# by env family; the generators themselves are in :mod:`probe.data.generate`.
GENERATABLE = {
    "pointmaze": ("pointmaze-medium-navigate-v0",),
    "humanoidmaze": ("humanoidmaze-medium-navigate-v0",),
}


def can_generate(name: str) -> bool:
    """Whether probe has a generator for this dataset name."""
    return name in GENERATABLE.get(name.split("-")[0], ())


def resolve_dataset(env_or_name: str | None = None, dataset_path: str | Path | None = None) -> DatasetRef:
    """Resolve a dataset and check its files; a ProbeError naming where it looked when there is none
    (:func:`probe.data.generate.resolve_or_generate` generates the default instead)."""
    ref = find_dataset(env_or_name, dataset_path)
    if ref is None:
        name = canonical_name(env_or_name or "pointmaze")
        raise ProbeError(
            f"no dataset {name!r}: looked in {ogbench_dir()}, {data_dir()}"
            + ("" if can_generate(name) else "; probe cannot generate it")
            + "; pass --dataset PATH" + (f" or run `probe data generate {name}`" if can_generate(name) else "")
        )
    check_files(ref, family_of(ref, env_or_name))
    if ref.source == "sample":
        print(f"note: using probe's MPC humanoid sample ({ref.train_path}), not OGBench's dataset")
    return ref


def family_of(ref: DatasetRef, env_or_name: str | None) -> str:
    """The env family of a dataset: its name's, or for a file with a name of its own, ``--env``'s."""
    from probe.config.defaults import FAMILIES

    family = env_family(ref.name)
    return family if family in FAMILIES else env_family(canonical_name(env_or_name or "pointmaze"))


def expected_widths(family: str, name: str | None = None) -> dict[str, int]:
    """Widths (columns) of observations and actions (and humanoid/ant qpos, qvel) for an env family.

    Maze families have fixed widths; for the others the OGBench env of ``name`` is built and
    its spaces read (empty when the name is not an OGBench dataset name).
    """
    if family in FAMILY_WIDTHS:
        return dict(FAMILY_WIDTHS[family])
    if not name:
        return {}
    from probe.envs import ids as envs

    env_id = env_name_for(name)
    if env_id not in envs.known_env_ids():
        return {}
    env = envs.make_env(env_id)
    try:
        return {"observations": int(env.observation_space.shape[0]), "actions": int(env.action_space.shape[0])}
    finally:
        env.close()


def check_files(ref: DatasetRef, family: str) -> None:
    """Headers, widths (against ``family``) and raw terminals of the train and val files, and
    their sha256 against the metadata's record (a pair from two generations is refused)."""
    widths = expected_widths(family, ref.name)
    for path in (ref.train_path, ref.val_path):
        if path is not None:
            check_widths(npz_headers(path), widths, family, path)
            with np.load(path, allow_pickle=False) as raw:
                check_terminals(raw["terminals"], str(path))
    check_pair(ref)


def check_pair(ref: DatasetRef) -> None:
    """ProbeError when a file's sha256 differs from the one its metadata records."""
    meta = ref.metadata() or {}
    recorded = meta.get("sha256")
    if not isinstance(recorded, dict):
        return
    for path in (ref.train_path, ref.val_path):
        expected = recorded.get(path.name) if path is not None else None
        if expected and sha256_file(path) != expected:
            raise ProbeError(f"{path}: sha256 {sha256_file(path)[:12]}... differs from {str(expected)[:12]}... "
                             f"recorded in {ref.meta_path}: the train and val files are not from one generation "
                             f"(generate them again)")


def npz_headers(path: str | Path) -> dict[str, tuple[tuple[int, ...], np.dtype]]:
    """``{member: (shape, dtype)}`` of an npz from its members' headers only (nothing allocated).

    Refuses a directory, a file that is not a zip (a text file, a ``.npy`` under an ``.npz``
    name), a corrupt zip, pickled (object), complex or non-numeric members, and a header
    claiming more than ``MAX_ROWS`` rows.
    """
    path = Path(path)
    _check_zip_file(path)
    headers = _member_headers(path)
    for key, (shape, dtype) in headers.items():
        _check_member(path, key, shape, dtype)
    missing = [k for k in REQUIRED_KEYS if k not in headers]
    if missing:
        raise ProbeError(f"{path}: missing keys {missing} (an OGBench file has {list(REQUIRED_KEYS)})")

    def rows(key):
        shape = headers[key][0]
        return shape[0] if shape else "no"

    for key in REQUIRED_KEYS + VALUE_KEYS:
        if key in headers and rows(key) != rows("observations"):
            raise ProbeError(f"{path}: {key} has {rows(key)} rows but observations has {rows('observations')}")
    return headers


def _check_zip_file(path: Path) -> None:
    """ProbeError unless ``path`` is an existing file that starts as a zip archive."""
    if not path.exists():
        raise ProbeError(f"dataset file not found: {path}")
    if path.is_dir():
        raise ProbeError(f"{path} is a directory, not an npz file")
    with open(path, "rb") as f:
        magic = f.read(6)
    if magic == b"\x93NUMPY":
        raise ProbeError(f"{path}: not an npz file (a single .npy array under an .npz name; save with np.savez)")
    if not magic.startswith(b"PK"):
        raise ProbeError(f"{path}: not an npz file (no zip archive)")


def _member_headers(path: Path) -> dict[str, tuple[tuple[int, ...], np.dtype]]:
    """``{member: (shape, dtype)}`` read from each ``.npy`` member's header of the zip at ``path``."""
    headers = {}
    try:
        with zipfile.ZipFile(path) as z:
            for info in z.infolist():
                if not info.filename.endswith(".npy"):
                    continue
                with z.open(info) as member:
                    version = np.lib.format.read_magic(member)
                    shape, _, dtype = (np.lib.format.read_array_header_1_0(member) if version == (1, 0)
                                       else np.lib.format.read_array_header_2_0(member))
                headers[info.filename.removesuffix(".npy")] = (tuple(shape), np.dtype(dtype))
    except (zipfile.BadZipFile, EOFError, OSError, ValueError, KeyError) as exc:
        raise ProbeError(f"{path}: not a readable npz (truncated or corrupt: {type(exc).__name__}: "
                         f"{str(exc).splitlines()[0][:120] if str(exc) else ''})") from None
    return headers


def _check_member(path: Path, key: str, shape: tuple[int, ...], dtype: np.dtype) -> None:
    """ProbeError for a pickled member, and for a member probe reads with a non-real dtype or too many rows."""
    if dtype.hasobject:
        raise ProbeError(f"{path}: {key} contains pickled (object) data, which probe never loads")
    if key not in REQUIRED_KEYS + VALUE_KEYS:
        return
    if dtype.kind == "c":
        raise ProbeError(f"{path}: {key} has complex dtype {dtype}; expected real numbers")
    if dtype.kind not in "biuf":
        raise ProbeError(f"{path}: {key} has non-numeric dtype {dtype}")
    if shape and shape[0] > MAX_ROWS:
        raise ProbeError(f"{path}: {key}'s header claims {shape[0]} rows (more than {MAX_ROWS}); corrupt file?")


def check_widths(headers: dict, widths: dict[str, int], family: str, path: str | Path) -> None:
    """ProbeError when a member's width (columns) differs from the env family's expected width."""
    for key, width in widths.items():
        if key not in headers:
            continue
        shape = headers[key][0]
        found = shape[1] if len(shape) == 2 else None
        if found != width:
            raise ProbeError(f"{path}: {key} has shape {shape}, but {family} expects (steps, {width})")


def check_terminals(terminals: np.ndarray, where: str) -> None:
    """The raw ``terminals`` of a file: at least one trajectory end, and one on the last step."""
    terminals = np.asarray(terminals)
    if terminals.ndim != 1:
        raise ProbeError(f"{where}: terminals must be 1-D, got shape {terminals.shape}")
    if len(terminals) and not np.any(terminals):
        raise ProbeError(f"{where}: every terminal is 0: no trajectory ends "
                         "(expected 1 on each trajectory's last step)")
    if len(terminals) and not terminals[-1]:
        raise ProbeError(f"{where}: the last terminal is 0, expected 1: a cut-off (truncated) file?")


def load_dataset(path: str | Path, family: str | None = None) -> dict:
    """Load one OGBench ``.npz`` with OGBench's loader (compact, with qpos/qvel) and validate it.

    The headers are checked first (:func:`npz_headers`; with ``family``, also the widths),
    then the raw terminals (:func:`check_terminals`), then the values (:func:`validate`).
    """
    import ogbench

    path = Path(path)
    headers = npz_headers(path)
    if family is not None:
        check_widths(headers, expected_widths(family, path.name.removesuffix(".npz")), family, path)
    try:
        with np.load(path, allow_pickle=False) as raw:
            check_terminals(raw["terminals"], str(path))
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
            if np.iscomplexobj(arr):
                raise ProbeError(f"{where}: {key} has complex dtype {arr.dtype}; expected real numbers")
            if np.issubdtype(arr.dtype, np.floating) and not np.isfinite(arr).all():
                bad = int((~np.isfinite(arr)).any(axis=1).sum())
                raise ProbeError(f"{where}: {key} has non-finite values in {bad} rows")
            if arr.size and float(np.abs(arr).max()) > MAX_ABS:
                raise ProbeError(f"{where}: {key} has values up to {float(np.abs(arr).max()):.3g}, beyond "
                                 f"{MAX_ABS:.0e}: corrupt or unscaled data?")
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
    from probe.config.defaults import FAMILIES

    out = {"name": ref.name, "path": str(ref.train_path), "source": ref.source}
    family = env_family(ref.name)
    if family in FAMILIES:
        check_files(ref, family)
    else:
        check_pair(ref)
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
        shapes = {k: list(shape) for k, (shape, _) in npz_headers(path).items()}
        load_dataset(path)  # every check of the validating loader
        with np.load(path, allow_pickle=False) as raw:
            term = raw["terminals"]
        out[split] = {
            "path": str(path),
            "steps": int(len(term)),
            "trajectories": int(np.count_nonzero(term)),
            "shapes": shapes,
            "sha256": sha256_file(path),
        }
    return out
