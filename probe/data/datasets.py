"""Find, load and validate OGBench-format datasets.

Resolution order for a dataset name:
  1. ``--dataset PATH`` (the user's file, official or not),
  2. OGBench's own ``~/.ogbench/data/<name>.npz`` (the official files),
  3. probe's generated data (``$PROBE_DATA`` or ``~/.cache/probe/data``),
  4. for humanoidmaze only: the sample shipped inside the package (``probe/data/samples``).

Loading always goes through ``ogbench.load_dataset(path, compact_dataset=True,
add_info=True)``, followed by :func:`validate`.

One validation layer for dataset files: :func:`npz_entries` is the one reader of an npz's
entries. It resolves each key probe reads (``READ_KEYS``) to the zip entry numpy's loader
would open (``observations`` before ``observations.npy``; both, or a name twice, is refused as
ambiguous), reads only those members' headers, without allocating, and ignores every other
member (never read). It refuses anything but a regular file (a FIFO would block), a text or
``.npy`` file under an ``.npz`` name, a member that is raw bytes rather than an array, pickled,
complex or non-numeric members, a header claiming absurd sizes, declared data bytes other than
the member's stored size (a deflated member holds at most ``DEFLATE_MAX_RATIO`` times its
compressed size), and arrays that do not fit in the available memory. Dtype policy: observations,
actions, qpos and qvel must be float32 or float64 in the machine's byte order; bool, integer,
float16 or byte-swapped arrays are refused, not converted (a converted uint8 image or a float16
state would train silently on something else than the file says). :func:`check_widths` compares the
widths with the env family's (or the OGBench env's spaces), :func:`check_terminals` reads
the raw ``terminals`` (0 or 1 only) before OGBench's compact loader rewrites the last one, and
:func:`check_values` the finite values (qpos and qvel included). :func:`read_members` runs all of
them and returns the raw arrays (``probe data filter`` and ``probe data info`` read through it).
:func:`resolve_dataset` runs the header and width checks on the train and val files and
compares their sha256 with the metadata before any command touches a run directory.
"""

from __future__ import annotations

import dataclasses
import io
import os
import re
import stat
import zipfile
from pathlib import Path

import numpy as np

from probe.core import io as pio
from probe.core.errors import ProbeError
from probe.core.io import sha256_file
from probe.core.zips import check_member_names
from probe.data.npy_header import read_npy_header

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
# The members probe reads: OGBench's loader reads button_states too when it is there. Any other member is ignored.
READ_KEYS = REQUIRED_KEYS + ("qpos", "qvel", "button_states")
# Deflate codes a 258-byte match in at least 2 bits, so no deflate stream inflates beyond 1032:1; a member
# whose size claims more is corrupt or crafted. Other zip compressions (bzip2, lzma) have no such bound.
DEFLATE_MAX_RATIO = 1032
MEMORY_FACTOR = 2  # a member in memory twice: the raw array and OGBench's float32 copy or compact arrays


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
            check_terminals(_read_checked(path, ("terminals",))["terminals"], str(path))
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


def check_regular_file(path: Path, what: str = "dataset") -> None:
    """ProbeError unless ``path`` is a regular file (stat first: opening a FIFO or a device could block)."""
    try:
        mode = os.stat(path).st_mode
    except OSError as exc:
        raise ProbeError(f"{what} {path} cannot be read: {exc.strerror or exc}") from None
    if stat.S_ISDIR(mode):
        raise ProbeError(f"{path} is a directory, not an npz file" if what == "dataset"
                         else f"{what} {path} is a directory, not a file")
    if not stat.S_ISREG(mode):
        raise ProbeError(f"{what} {path} is not a regular file (a FIFO, socket or device); probe reads files only")


def npz_headers(path: str | Path) -> dict[str, tuple[tuple[int, ...], np.dtype]]:
    """``{member: (shape, dtype)}`` of the members probe reads, from :func:`npz_entries` (nothing allocated),
    with the required keys present and equal row counts."""
    path = Path(path)
    headers = npz_entries(path)[0]
    missing = [k for k in REQUIRED_KEYS if k not in headers]
    if missing:
        raise ProbeError(f"{path}: missing keys {missing} (an OGBench file has {list(REQUIRED_KEYS)})")

    def rows(key):
        shape = headers[key][0]
        return shape[0] if shape else "no"

    for key in READ_KEYS:
        if key in headers and rows(key) != rows("observations"):
            raise ProbeError(f"{path}: {key} has {rows(key)} rows but observations has {rows('observations')}")
    return headers


def npz_entries(path: str | Path, keys: tuple[str, ...] = READ_KEYS, text_keys: tuple[str, ...] = (),
                data: bytes | None = None) -> tuple[dict[str, tuple[tuple[int, ...], np.dtype]], list[str]]:
    """The one reader of an npz's entries: ``({key: (shape, dtype)} of the members probe reads, [ignored entries])``.

    Each key of ``READ_KEYS`` maps to the entry ``np.load`` opens for it (``key`` itself, else
    ``key.npy``); only those members' headers are read, and each is checked (:func:`_check_member`,
    :func:`_check_stored_size`) and their total against the available memory, before anything is
    allocated. The other entries are listed, never opened. ``keys``: the members to read (another file kind's,
    e.g. an embeddings file's); ``text_keys``: those of them that may be short unicode strings (a sha256);
    ``data``: the file's bytes, already read (then the file is not opened again, and ``path`` names it in errors).
    """
    path = Path(path)
    _check_zip_file(path, data)
    size = len(data) if data is not None else path.stat().st_size
    headers, total = {}, 0
    try:
        with zipfile.ZipFile(path if data is None else io.BytesIO(data)) as z:
            check_member_names(path, z)
            infos = z.infolist()
            chosen = {key: _entry_for(path, infos, key) for key in keys}
            for key, info in chosen.items():
                if info is not None:
                    headers[key], nbytes = _member_header(path, z, info, key, size, key in text_keys)
                    total += nbytes
    except (zipfile.BadZipFile, EOFError, OSError, ValueError, KeyError, NotImplementedError) as exc:
        raise ProbeError(f"{path}: not a readable npz (truncated or corrupt: {type(exc).__name__}: "
                         f"{str(exc).splitlines()[0][:120] if str(exc) else ''})") from None
    available = available_memory()
    if available is not None and total * MEMORY_FACTOR > available:
        raise ProbeError(f"{path}: its arrays need {total * MEMORY_FACTOR / 2**30:.3g} GiB to load, "
                         f"more than the {available / 2**30:.3g} GiB of memory available")
    used = {info.filename for info in chosen.values() if info is not None}
    return headers, [i.filename for i in infos if i.filename not in used]


def _entry_for(path: Path, infos: list, key: str):
    """The zip entry ``np.load`` reads for ``key`` (None when absent); ProbeError when two entries could be it."""
    matches = [i for i in infos if i.filename in (key, key + ".npy")]
    if len(matches) > 1:
        raise ProbeError(f"{path}: {len(matches)} entries for {key} ({', '.join(i.filename for i in matches)}): "
                         "ambiguous npz (a duplicate or shadowing entry)")
    return matches[0] if matches else None


def _member_header(path: Path, z: zipfile.ZipFile, info: zipfile.ZipInfo, key: str, archive_size: int,
                   text: bool = False) -> tuple[tuple[tuple[int, ...], np.dtype], int]:
    """``((shape, dtype), data bytes)`` of one member from its header, checked before anything is allocated."""
    _check_compression(path, info, key, archive_size)
    with z.open(info) as member:  # parsed without recursion: numpy's literal_eval of a crafted header recurses
        shape, _, dtype, header_bytes = read_npy_header(member, f"{path}: entry {info.filename}")
    if not (text and np.issubdtype(dtype, np.str_) and dtype.itemsize <= 4 * 256 and int(np.prod(shape)) <= 1):
        _check_member(path, key, shape, dtype)
    nbytes = dtype.itemsize
    for dim in shape:
        nbytes *= dim  # Python ints: no overflow, however large the header's claim
    if nbytes != info.file_size - header_bytes:
        raise ProbeError(f"{path}: {key}'s header declares shape {shape} ({nbytes} bytes of {dtype}) but the member "
                         f"holds {info.file_size - header_bytes} bytes: corrupt or crafted file")
    return (shape, dtype), nbytes


def _check_compression(path: Path, info: zipfile.ZipInfo, key: str, archive_size: int) -> None:
    """ProbeError when a member's sizes in the zip cannot be true of a file of ``archive_size`` bytes."""
    if info.compress_type not in (zipfile.ZIP_STORED, zipfile.ZIP_DEFLATED):
        raise ProbeError(f"{path}: {key} is compressed with zip method {info.compress_type}; probe reads stored "
                         "or deflated members (np.savez, np.savez_compressed)")
    bound = info.compress_size if info.compress_type == zipfile.ZIP_STORED else info.compress_size * DEFLATE_MAX_RATIO
    if info.compress_size > archive_size or info.file_size > bound:
        raise ProbeError(f"{path}: {key} claims {info.file_size} bytes from {info.compress_size} stored in a "
                         f"{archive_size}-byte file: corrupt or crafted zip")


def available_memory() -> int | None:
    """Bytes this process can still allocate, None when unknown: the least of the machine's available memory
    (psutil's ``available``), the headroom of its cgroup (``memory.max`` less ``memory.current``) and of its
    address-space and data limits (``RLIMIT_AS``, ``RLIMIT_DATA``) less what it maps now. A limit of the process
    or its container is what a load runs into (a MemoryError or an OOM kill), not the machine's free pages."""
    import resource

    import psutil

    try:
        bounds = [psutil.virtual_memory().available]
        mapped = psutil.Process().memory_info()
    except (OSError, psutil.Error):
        return None
    for limit, used in ((resource.RLIMIT_AS, mapped.vms), (resource.RLIMIT_DATA, getattr(mapped, "data", mapped.vms))):
        soft = resource.getrlimit(limit)[0]
        if soft != resource.RLIM_INFINITY:
            bounds.append(max(0, soft - used))
    headroom = _cgroup_headroom()
    if headroom is not None:
        bounds.append(headroom)
    return min(bounds)


# (limit, usage, stat) files of the memory cgroup as a container sees its own: v2, then v1.
_CGROUP_FILES = (("/sys/fs/cgroup/memory.max", "/sys/fs/cgroup/memory.current", "/sys/fs/cgroup/memory.stat"),
                 ("/sys/fs/cgroup/memory/memory.limit_in_bytes", "/sys/fs/cgroup/memory/memory.usage_in_bytes",
                  "/sys/fs/cgroup/memory/memory.stat"))


def _cgroup_headroom() -> int | None:
    """The memory cgroup's limit less its usage (v2 or v1), None when it sets no limit or there is none. The usage
    leaves out the inactive page cache, which the kernel reclaims before it kills (as ``docker stats`` counts)."""
    for limit_file, usage_file, stat_file in _CGROUP_FILES:
        try:
            limit = Path(limit_file).read_text().strip()
            if limit == "max" or int(limit) >= 1 << 60:  # v1 writes "no limit" as a huge number
                return None
            usage = int(Path(usage_file).read_text().strip())
            fields = dict(line.split()[:2] for line in Path(stat_file).read_text().splitlines() if " " in line)
            cache = int(fields.get("inactive_file", fields.get("total_inactive_file", 0)))
            return max(0, int(limit) - max(0, usage - cache))
        except (OSError, ValueError):
            continue
    return None


def _check_zip_file(path: Path, data: bytes | None = None) -> None:
    """ProbeError unless ``path`` is an existing regular file (or ``data``, its bytes) that starts as a zip archive."""
    if data is None:
        if not path.exists():
            raise ProbeError(f"dataset file not found: {path}")
        check_regular_file(path, "dataset")
        with open(path, "rb") as f:
            magic = f.read(6)
    else:
        magic = data[:6]
    if magic == b"\x93NUMPY":
        raise ProbeError(f"{path}: not an npz file (a single .npy array under an .npz name; save with np.savez)")
    if not magic.startswith(b"PK"):
        raise ProbeError(f"{path}: not an npz file (no zip archive)")


def _check_member(path: Path, key: str, shape: tuple[int, ...], dtype: np.dtype) -> None:
    """ProbeError for a member probe reads that is pickled, not real numbers, outside the dtype policy
    (module docstring), or whose header claims too many rows or a negative size."""
    if dtype.hasobject:
        raise ProbeError(f"{path}: {key} contains pickled (object) data, which probe never loads")
    if np.issubdtype(dtype, np.complexfloating):
        raise ProbeError(f"{path}: {key} has complex dtype {dtype}; expected real numbers")
    if dtype.kind not in "biuf" or dtype.subdtype is not None:
        raise ProbeError(f"{path}: {key} has non-numeric dtype {dtype}")
    if not dtype.isnative:
        raise ProbeError(f"{path}: {key} has byte-swapped dtype {dtype.str}; probe reads the machine's byte order "
                         f"(save it with arr.astype(arr.dtype.newbyteorder('=')))")
    if key in VALUE_KEYS and not (np.issubdtype(dtype, np.floating) and dtype.itemsize in (4, 8)):
        raise ProbeError(f"{path}: {key} has dtype {dtype}; probe reads float32 or float64 {key} "
                         "(convert them, e.g. arr.astype(np.float32))")
    if any(dim < 0 for dim in shape):
        raise ProbeError(f"{path}: {key}'s header claims a negative size {shape}; corrupt file?")
    if shape and shape[0] > MAX_ROWS:
        raise ProbeError(f"{path}: {key}'s header claims {shape[0]} rows (more than {MAX_ROWS}); corrupt file?")


def check_widths(headers: dict, widths: dict[str, int], family: str | None, path: str | Path) -> None:
    """ProbeError when a member's width (columns) differs from the env family's expected width, or when a
    value member is not 2-D or ``terminals`` not 1-D."""
    for key, width in widths.items():
        if key not in headers:
            continue
        shape = headers[key][0]
        found = shape[1] if len(shape) == 2 else None
        if found != width:
            raise ProbeError(f"{path}: {key} has shape {shape}, but {family} expects (steps, {width})")
    for key in VALUE_KEYS:
        if key in headers and len(headers[key][0]) != 2:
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


def _read_checked(path: Path, keys, data: bytes | None = None) -> dict:
    """The members ``keys`` of an npz whose entries :func:`npz_entries` has checked (np.load reads them lazily,
    by the same entry names), from ``data`` when given (the file's bytes, already read)."""
    try:
        with np.load(path if data is None else io.BytesIO(data), allow_pickle=False) as raw:
            return {key: raw[key] for key in keys}
    except (zipfile.BadZipFile, EOFError, OSError, ValueError, KeyError) as exc:
        raise ProbeError(f"{path}: not a readable npz ({type(exc).__name__}: {exc})") from None


def read_arrays(path: str | Path, keys: tuple[str, ...], text_keys: tuple[str, ...] = (),
                data: bytes | None = None) -> dict:
    """The members ``keys`` (those present) of an npz that is not a dataset, through the same checks as a
    dataset's (:func:`npz_entries`); ``text_keys`` may be one short unicode string each. ``data``: the file's
    bytes when the caller has read them already (so the arrays are those of the bytes it hashed)."""
    path = Path(path)
    headers, _ignored = npz_entries(path, keys, text_keys, data)
    return _read_checked(path, tuple(headers), data)


def read_members(path: str | Path, family: str | None = None) -> dict:
    """The raw arrays of the members probe reads from one npz, after every check training runs: headers
    (:func:`npz_headers`), widths (with ``family``), raw terminals and finite values. Other members are not read."""
    path = Path(path)
    headers = npz_headers(path)
    check_widths(headers, expected_widths(family, path.name.removesuffix(".npz")) if family else {}, family, path)
    arrays = _read_checked(path, headers)
    check_terminals(arrays["terminals"], str(path))
    check_values(arrays, str(path))
    return arrays


def load_dataset(path: str | Path, family: str | None = None) -> dict:
    """Load one OGBench ``.npz`` with OGBench's loader (compact, with qpos/qvel) and validate it.

    The headers are checked first (:func:`npz_headers`; with ``family``, also the widths),
    then the raw terminals (:func:`check_terminals`), then the values (:func:`validate`).
    """
    import ogbench

    path = Path(path)
    headers = npz_headers(path)
    check_widths(headers, expected_widths(family, path.name.removesuffix(".npz")) if family else {}, family, path)
    check_terminals(_read_checked(path, ("terminals",))["terminals"], str(path))
    try:
        data = ogbench.load_dataset(str(path), compact_dataset=True, add_info=True)
    except (zipfile.BadZipFile, EOFError, OSError, ValueError, KeyError) as exc:
        raise ProbeError(f"{path}: not a readable npz ({type(exc).__name__}: {exc})") from None
    validate(data, str(path))
    return data


def check_values(data: dict, where: str) -> None:
    """ProbeError when observations, actions, qpos or qvel are not 2-D real numbers, finite and within ``MAX_ABS``."""
    for key in VALUE_KEYS:
        if key not in data:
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
    return out
