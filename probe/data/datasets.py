"""Load and validate OGBench-format datasets.

Loading goes through ``ogbench.load_dataset(path, compact_dataset=True, add_info=True)`` for state files and
through :func:`probe.data.frames.loader.load_compact` (the same dict, frames memory-mapped) for image files,
followed by :func:`validate`.

Where a dataset is found is :mod:`probe.data.resolve`'s job; the npz's entries are read and checked before
anything is allocated by :mod:`probe.data.npz_files` (:func:`~probe.data.npz_files.npz_entries`, the one reader of
an npz's entries, and its dtype policy). On top of those checks, :func:`check_widths` compares the widths with
the env family's (or the OGBench env's spaces), :func:`check_terminals` reads the raw ``terminals`` (0 or 1 only)
before OGBench's compact loader rewrites the last one, and :func:`check_values` the finite values (qpos and qvel
included). :func:`read_members` runs all of them and returns the raw arrays (``probe data filter`` and ``probe
data info`` read through it). :func:`resolve_dataset` runs the header and width checks on the train and val
files and compares their sha256 with the metadata before any command touches a run directory.

The names of :mod:`probe.data.resolve` and :mod:`probe.data.npz_files` are re-exported here, so
``probe.data.datasets`` keeps every name it had.
"""

from __future__ import annotations

import zipfile
from pathlib import Path

import numpy as np

from probe.core.errors import ProbeError
from probe.core.io import sha256_file
from probe.data.frames.checks import check_observation_layout, is_frame_header
from probe.data.npz_files import (  # noqa: F401 (re-exported)
    DEFLATE_MAX_RATIO,
    MAX_ROWS,
    MEMORY_FACTOR,
    READ_KEYS,
    REQUIRED_KEYS,
    VALUE_KEYS,
    available_memory,
    check_regular_file,
    npz_entries,
    npz_headers,
    read_arrays,
    read_checked,
)
from probe.data.resolve import (  # noqa: F401 (re-exported)
    ENV_ALIASES,
    FAMILY_WIDTHS,
    GENERATABLE,
    SAMPLES_DIR,
    DatasetRef,
    can_generate,
    canonical_name,
    data_dir,
    env_family,
    env_name_for,
    expected_widths,
    family_of,
    find_dataset,
    metadata_path,
    ogbench_dir,
    read_metadata,
    safe_name,
    val_path_for,
)

MAX_ABS = 1e6  # finite values beyond this are refused (they train to NaN)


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
    for path in (ref.train_path, ref.val_path):
        ignored = npz_entries(path)[1] if path is not None else []
        if ignored:
            print(f"note: {path}: ignoring members probe does not read (never loaded): {', '.join(ignored)}")
    if ref.source == "sample":
        print(f"note: using probe's MPC humanoid sample ({ref.train_path}), not OGBench's dataset")
    return ref


def base_name_of(ref: DatasetRef) -> str | None:
    """The metadata's ``base_name`` (a filtered copy trains as its source), canonical, or None when there is none.

    It picks the env and the config, so a ProbeError when it is not a known dataset name or its family's
    widths are not the data's (a humanoidmaze base_name beside pointmaze data trained the humanoid config).
    """
    base = (ref.metadata() or {}).get("base_name")
    if base is None:
        return None
    where = metadata_path(ref.train_path)
    if not isinstance(base, str):
        raise ProbeError(f"{where}: base_name must be a dataset name, got {base!r}")
    name = canonical_name(base)
    family = env_family(name)
    try:
        check_widths(npz_headers(ref.train_path), FAMILY_WIDTHS.get(family, {}), family, ref.train_path)
    except ProbeError as exc:
        raise ProbeError(f"{where}: base_name {base!r} does not match the data ({exc})") from None
    return name


def check_files(ref: DatasetRef, family: str) -> None:
    """Headers, widths (against ``family``) and raw terminals of the train and val files, and
    their sha256 against the metadata's record (a pair from two generations is refused)."""
    widths = expected_widths(family, ref.name)
    for path in (ref.train_path, ref.val_path):
        if path is not None:
            check_widths(npz_headers(path), widths, family, path)
            check_terminals(read_checked(path, ("terminals",))["terminals"], str(path))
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


def check_widths(headers: dict, widths: dict[str, int], family: str | None, path: str | Path) -> None:
    """ProbeError when observations are not what ``family`` reads (:mod:`probe.data.frames.checks`: frames for a
    visual family, states for the others, either for None), a member's width (columns) differs from the env
    family's expected width, or when another value member is not 2-D or ``terminals`` not 1-D."""
    if "observations" in headers:
        check_observation_layout(*headers["observations"], family, path)
    for key, width in widths.items():
        if key not in headers:
            continue
        shape = headers[key][0]
        found = shape[1] if len(shape) == 2 else None
        if found != width:
            raise ProbeError(f"{path}: {key} has shape {shape}, but {family} expects (steps, {width})")
    for key in VALUE_KEYS:
        if key in headers and len(headers[key][0]) != 2 and not (key == "observations" and is_image(headers[key])):
            raise ProbeError(f"{path}: {key} must be 2-D (steps, dim), got shape {headers[key][0]}")
    if "terminals" in headers and len(headers["terminals"][0]) != 1:
        raise ProbeError(f"{path}: terminals must be 1-D, got shape {headers['terminals'][0]}")


def check_terminals(terminals: np.ndarray, where: str) -> None:
    """The raw ``terminals`` of a file: 0 or 1 only, at least one trajectory end, and one on the last step."""
    terminals = np.asarray(terminals)
    if terminals.ndim != 1:
        raise ProbeError(f"{where}: terminals must be 1-D, got shape {terminals.shape}")
    bad = np.flatnonzero(~((terminals == 0) | (terminals == 1)))
    if len(bad):
        raise ProbeError(f"{where}: terminals must be 0 or 1, found {terminals[bad[0]]} at step {bad[0]} "
                         f"({len(bad)} such steps)")
    if len(terminals) and not np.any(terminals):
        raise ProbeError(f"{where}: every terminal is 0: no trajectory ends "
                         "(expected 1 on each trajectory's last step)")
    if len(terminals) and not terminals[-1]:
        raise ProbeError(f"{where}: the last terminal is 0, expected 1: a cut-off (truncated) file?")


def read_members(path: str | Path, family: str | None = None) -> dict:
    """The raw arrays of the members probe reads from one npz, after every check training runs: headers
    (:func:`npz_headers`), widths (with ``family``), raw terminals and finite values. Other members are not read."""
    path = Path(path)
    headers = npz_headers(path)
    check_widths(headers, expected_widths(family, path.name.removesuffix(".npz")) if family else {}, family, path)
    frames = is_image(headers["observations"])
    arrays = read_checked(path, tuple(k for k in headers if not (frames and k == "observations")))
    if frames:  # memory-mapped, never read whole (a 1M-frame file is 12.3 GB)
        from probe.data.frames.mapped import map_frames

        arrays = {"observations": map_frames(path), **arrays}
    check_terminals(arrays["terminals"], str(path))
    check_values(arrays, str(path))
    return arrays


def load_dataset(path: str | Path, family: str | None = None) -> dict:
    """Load one OGBench ``.npz`` with OGBench's loader (compact, with qpos/qvel) and validate it; an image file
    (uint8 frames) with :func:`probe.data.frames.loader.load_compact`, its frames memory-mapped.

    The headers are checked first (:func:`npz_headers`; with ``family``, also the widths),
    then the raw terminals (:func:`check_terminals`), then the values (:func:`validate`).
    """
    path = Path(path)
    headers = npz_headers(path)
    check_widths(headers, expected_widths(family, path.name.removesuffix(".npz")) if family else {}, family, path)
    check_terminals(read_checked(path, ("terminals",))["terminals"], str(path))
    try:
        data = _load_compact(path, is_image(headers["observations"]))
    except (zipfile.BadZipFile, EOFError, OSError, ValueError, KeyError) as exc:
        raise ProbeError(f"{path}: not a readable npz ({type(exc).__name__}: {exc})") from None
    validate(data, str(path))
    return data


def _load_compact(path: Path, frames: bool) -> dict:
    """OGBench's compact dataset dict of ``path``: probe's memory-mapping loader for frames, OGBench's otherwise."""
    if frames:
        from probe.data.frames.loader import load_compact

        return load_compact(path)
    import ogbench  # gymnasium and the MuJoCo envs (~0.3 s): only loading needs it, not resolving or checking

    return ogbench.load_dataset(str(path), compact_dataset=True, add_info=True)


def is_image(header_or_array) -> bool:
    """Whether a ``(shape, dtype)`` header or an array is OGBench's frames (uint8 ``(steps, 64, 64, 3)``)."""
    if isinstance(header_or_array, tuple):
        return is_frame_header(*header_or_array)
    return is_frame_header(header_or_array.shape, header_or_array.dtype)


def check_values(data: dict, where: str) -> None:
    """ProbeError when observations, actions, qpos or qvel are not 2-D real numbers, finite and within ``MAX_ABS``
    (frames, uint8 in 0-255 by their dtype, are not read: a 12 GB map would be paged in whole)."""
    for key in VALUE_KEYS:
        if key not in data or (key == "observations" and is_image(data[key])):
            continue
        arr = data[key]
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


def validate(data: dict, where: str = "dataset") -> None:
    """Check keys, dtypes, equal lengths, finite values and at least one full trajectory."""
    for key in REQUIRED_KEYS:
        if key not in data:
            raise ProbeError(f"{where}: missing key {key!r}")
    n = len(data["observations"])
    for key in ("observations", "actions", "terminals", "valids", "qpos", "qvel"):
        if key in data and len(data[key]) != n:
            raise ProbeError(f"{where}: {key} has {len(data[key])} rows but observations has {n}")
        if key in ("terminals", "valids") and key in data and data[key].ndim != 1:
            raise ProbeError(f"{where}: {key} must be 1-D, got shape {data[key].shape}")
    check_values(data, where)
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


def describe(ref: DatasetRef, env_or_name: str | None = None) -> dict:
    """Facts for ``probe data info``: steps, trajectories, shapes, source, sha256, and the members ignored.

    Every check training runs comes first (:func:`check_files` and :func:`read_members` on each
    file, against :func:`family_of`'s family), so a file training would refuse is refused here too.
    """
    family = family_of(ref, env_or_name)
    check_files(ref, family)
    out = {"name": ref.name, "path": str(ref.train_path), "source": ref.source, "family": family}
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
        headers, ignored = npz_entries(path)
        term = read_members(path, family)["terminals"]
        out[split] = {
            "path": str(path),
            "steps": int(len(term)),
            "trajectories": int(np.count_nonzero(term)),
            "shapes": {k: list(shape) for k, (shape, _) in headers.items()},
            "ignored": ignored,
            "sha256": sha256_file(path),
        }
        if is_image(headers["observations"]):
            shape, dtype = headers["observations"]
            out[split]["frames"] = {"shape": list(shape[1:]), "dtype": str(dtype), "layout": "NHWC (channel-last)"}
    return out
