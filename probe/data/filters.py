"""`probe data filter`: the paper's coverage and imbalance datasets (App. "data sensitivity").

The paper removes data from the left half of the maze in two ways and trains HIQL and
HIQL+CARL on what is left (its Tables "Robustness to reduced dataset coverage" and
"... to dataset imbalance"):

* **coverage** ``keep``: retain ``keep`` % of the data in the left half of the maze;
* **imbalance** ``remove``: remove ``remove`` % of the action sequences in the left half that
  move downwards.

The paper does not say at what granularity data is removed. Here a trajectory is cut into
consecutive, non-overlapping chunks of ``chunk`` steps (default k = 25, the segment length of
the locomotion family), the last one possibly shorter. A chunk is *in the left half* when its
first position's x is below the middle of the maze's free cells, and *moves downwards* when
its displacement (first position to the position after its last step) lies within 45° of −y,
i.e. −y is its dominant axis. Exactly ``round(fraction × n)`` of the n candidate chunks are
dropped, chosen at random from ``seed``. What is left of a trajectory becomes one trajectory
per run of consecutive kept chunks (``terminals`` = 1 on each run's last step), so no
transition crosses a removed gap. A run of one row holds no transition (training refuses a
one-state trajectory), so it goes too: a 1001-step episode's last chunk is one step long, and
it is left alone whenever the chunk before it is removed. Only the train file is filtered: its ``-val`` file is
copied unchanged, so validation losses still measure the original distribution.

A third copy, for data-size curves, is not the paper's: **trajectories** ``n`` keeps the
first ``n`` trajectories of the file, whole (:func:`first_trajectories`).

The filtered file's metadata records the filter, the source's sha256 and ``base_name``, the
dataset name whose env and config the file trains with (see :mod:`probe.training.run_config`).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from probe.config import defaults as config
from probe.core import io as pio
from probe.core.errors import ProbeError
from probe.data import datasets
from probe.data.generate import resolve_or_generate
from probe.envs.ids import make_env
from probe.envs.maze import maze_geometry

KINDS = ("coverage", "imbalance")
DOWN = np.array([0.0, -1.0])
DOWN_MAX_ANGLE_DEG = 45.0  # "moves downwards": −y is the dominant axis of the displacement
# cos 45° as sqrt(1/2): sqrt is correctly rounded on every CPU, while numpy's float64 cos has per-CPU SIMD variants
# (AVX-512 among them) that may differ by an ulp. Here both give 0.7071067811865476, so no filtered file changes.
COS_DOWN_MAX = math.sqrt(0.5)


def chunk_bounds(terminals: np.ndarray, chunk: int) -> np.ndarray:
    """``(n, 2)`` [start, end) rows of the non-overlapping ``chunk``-step chunks of every trajectory."""
    if chunk < 1:
        raise ProbeError(f"chunk must be ≥ 1, got {chunk}")
    ends = np.flatnonzero(np.asarray(terminals).astype(bool)) + 1
    starts = np.concatenate([[0], ends[:-1]])
    bounds = [(s, min(s + chunk, e)) for s, e in zip(starts, ends) for s in range(s, e, chunk)]
    return np.array(bounds, dtype=np.int64).reshape(-1, 2)


def moves_down(displacement: np.ndarray) -> np.ndarray:
    """Whether each (n, 2) displacement lies within 45° of −y (a zero displacement does not)."""
    d = np.asarray(displacement, dtype=np.float64).reshape(-1, 2)
    length = np.linalg.norm(d, axis=1)
    cos = (d @ DOWN) / np.maximum(length, 1e-12)
    return (length > 0) & (cos >= COS_DOWN_MAX)


def candidate_chunks(xy: np.ndarray, terminals: np.ndarray, bounds: np.ndarray, rule: str, x_split: float
                     ) -> np.ndarray:
    """Indices of the chunks a filter may remove: in the left half (coverage), and moving down (imbalance)."""
    if rule not in KINDS:
        raise ProbeError(f"unknown filter {rule!r} (known: {', '.join(KINDS)})")
    left = xy[bounds[:, 0], 0] < x_split
    if rule == "coverage":
        return np.flatnonzero(left)
    # The position after a chunk's last step is the next row's, or the last row's own at a trajectory's end.
    ends_trajectory = np.asarray(terminals).astype(bool)[bounds[:, 1] - 1]
    after = np.where(ends_trajectory, bounds[:, 1] - 1, bounds[:, 1])
    return np.flatnonzero(left & moves_down(xy[after] - xy[bounds[:, 0]]))


def kept_rows(terminals: np.ndarray, xy: np.ndarray, rule: str, fraction: float, x_split: float, chunk: int,
              seed: int) -> tuple[np.ndarray, dict]:
    """Boolean mask of the rows that stay, and counts of what the filter removed.

    ``fraction`` is the share of candidate chunks removed (imbalance) or kept (coverage), in [0, 1].
    """
    if not 0.0 <= fraction <= 1.0:
        raise ProbeError(f"the filter's fraction must be in [0, 1], got {fraction}")
    bounds = chunk_bounds(terminals, chunk)
    candidates = candidate_chunks(xy, terminals, bounds, rule, x_split)
    n_remove = int(round((1.0 - fraction if rule == "coverage" else fraction) * len(candidates)))
    rng = np.random.default_rng(seed)
    removed = rng.choice(candidates, size=n_remove, replace=False) if n_remove else np.zeros(0, dtype=np.int64)
    keep = np.ones(len(terminals), dtype=bool)
    for start, end in bounds[removed]:
        keep[start:end] = False
    removed_rows = int((~keep).sum())
    lone = lone_rows(keep, terminals)
    keep &= ~lone
    return keep, {"chunks": int(len(bounds)), "candidate_chunks": int(len(candidates)),
                  "removed_chunks": int(n_remove), "removed_rows": removed_rows, "lone_rows_removed": int(lone.sum()),
                  "rows": int(len(terminals))}


def lone_rows(keep: np.ndarray, terminals: np.ndarray) -> np.ndarray:
    """The kept rows that would be a trajectory on their own (one state, no transition): each starts a
    trajectory (the row before is gone or ended one) and ends it (it is a terminal or the next row is gone)."""
    keep = np.asarray(keep, dtype=bool)
    terminals = np.asarray(terminals).astype(bool)
    starts = keep & (~np.insert(keep[:-1], 0, False) | np.insert(terminals[:-1], 0, True))
    return starts & keep & ends_after_mask(keep, terminals)


def ends_after_mask(keep: np.ndarray, terminals: np.ndarray) -> np.ndarray:
    """Per row: whether it ends a trajectory once the rows outside ``keep`` are gone (it ended one before,
    or the next row is gone)."""
    return np.asarray(terminals).astype(bool) | ~np.append(np.asarray(keep, dtype=bool)[1:], False)


def apply_mask(arrays: dict, keep: np.ndarray) -> dict:
    """The rows of ``arrays`` under ``keep``, with a trajectory end wherever a removed gap or an old end follows."""
    terminals = np.asarray(arrays["terminals"]).astype(bool)
    n = len(terminals)
    new_terminals = ends_after_mask(keep, terminals)[keep]
    out = {key: np.asarray(value)[keep] for key, value in arrays.items() if np.ndim(value) and len(value) == n}
    out["terminals"] = new_terminals.astype(np.asarray(arrays["terminals"]).dtype)
    return out


def x_split_of(dataset_name: str) -> float:
    """The middle of the maze's free cells along x, for the maze of ``dataset_name`` (an OGBench locomaze)."""
    env = make_env(datasets.env_name_for(dataset_name))
    try:
        free = maze_geometry(env)["free"]
    finally:
        env.close()
    return float((free[:, 0].min() + free[:, 0].max()) / 2.0)


def source_of(env: str | None, dataset: str | Path | None) -> tuple[datasets.DatasetRef, str]:
    """The dataset a copy is made from, and its ``base_name``: the source's own, or, for a copy of a copy,
    the name recorded in its metadata (the env and config it trains with)."""
    ref = resolve_or_generate(env, dataset)
    return ref, datasets.base_name_of(ref) or ref.name


def check_transitions(steps: int, trajectories: int, where: str) -> None:
    """ProbeError unless a file of ``steps`` rows and ``trajectories`` trajectory ends holds a trajectory of two
    or more steps: with 0 or 1 rows, or a terminal on every step, it has no transition to train on (training's
    segment index refuses it), so ``data info`` and ``data filter`` refuse it first."""
    if steps == 0:
        raise ProbeError(f"{where}: has 0 trajectories (0 steps); need at least one trajectory of 2 or more steps")
    if steps <= trajectories:  # each trajectory has at least one step: here every one has exactly one
        raise ProbeError(f"{where}: every trajectory has a single state ({steps} step{'' if steps == 1 else 's'}, "
                         f"{trajectories} trajector{'y' if trajectories == 1 else 'ies'}): no transitions to train on")


def _terminals_checked(arrays: dict, where: str) -> dict:
    """``arrays`` after :func:`check_transitions` of its raw terminals."""
    terminals = np.asarray(arrays["terminals"])
    check_transitions(len(terminals), int(np.count_nonzero(terminals)), where)
    return arrays


def read_arrays(ref: datasets.DatasetRef, env: str | None) -> dict:
    """The arrays probe reads from the train file, after the checks training runs on the train and -val files
    (:func:`probe.data.datasets.read_members`, and :func:`check_transitions`): a copy of data that training would
    refuse is never written. Members probe does not read are not copied."""
    family = datasets.family_of(ref, env)
    arrays = _terminals_checked(datasets.read_members(ref.train_path, family), str(ref.train_path))
    if ref.val_path is not None:
        _terminals_checked(datasets.read_members(ref.val_path, family), str(ref.val_path))
    return arrays


def longest_trajectory(terminals: np.ndarray) -> int:
    """Steps of the longest trajectory of raw ``terminals`` (1 on each trajectory's last step)."""
    starts, ends = datasets.trajectory_bounds(terminals)
    return int((ends - starts + 1).max()) if len(ends) else 0


def filtered_name(base_name: str, kind: str, percent: int) -> str:
    """``pointmaze-medium-navigate-v0`` + imbalance 75 -> ``pointmaze-medium-navigate-v0-imbalance75``."""
    return f"{base_name}-{kind}{percent}"


def filter_dataset(env: str | None = None, dataset: str | Path | None = None, *, kind: str, percent: int,
                   seed: int = 0, chunk: int | None = None, out: str | Path | None = None,
                   x_split: float | None = None) -> dict:
    """Write the coverage- or imbalance-filtered copy of a locomaze dataset; returns what was written.

    ``percent``: coverage keeps that % of the left half's chunks; imbalance removes that % of its
    downward chunks. The file goes to ``out`` (default: the probe data directory) as
    ``<base>-<kind><percent>.npz`` with its ``-val.npz`` (the source's, unchanged) and metadata.
    An existing file of that name is refused unless it records the same filter of the same source.
    """
    if kind not in KINDS:
        raise ProbeError(f"unknown filter {kind!r} (known: {', '.join(KINDS)})")
    if isinstance(percent, bool) or not isinstance(percent, int) or not 0 <= percent <= 100:
        raise ProbeError(f"--{kind} must be a whole percent in 0..100, got {percent!r}")
    if chunk is not None and (isinstance(chunk, bool) or not isinstance(chunk, int) or chunk < 1):
        raise ProbeError(f"--chunk must be a whole number of steps ≥ 1, got {chunk!r}")
    ref, base_name = source_of(env, dataset)
    family = datasets.env_family(base_name)
    if family not in ("pointmaze", "antmaze", "humanoidmaze"):
        raise ProbeError(f"{ref.name}: the left-half filters need a locomaze dataset "
                         "(pointmaze, antmaze, humanoidmaze)")

    chunk = chunk or config.FAMILIES[family]["k"]
    x_split = x_split_of(base_name) if x_split is None else float(x_split)
    arrays = read_arrays(ref, env)
    longest = longest_trajectory(arrays["terminals"])
    if chunk > longest:  # every trajectory would be one chunk: not the filter's granularity, and nothing says so
        raise ProbeError(f"--chunk {chunk} is longer than every trajectory of {ref.name} (the longest has {longest} "
                         f"steps); give 1 to {longest}")
    xy = np.asarray(arrays.get("qpos", arrays["observations"]))[:, :2]
    keep, counts = kept_rows(arrays["terminals"], xy, kind, percent / 100.0, x_split, chunk, seed)
    return write_filtered(ref, base_name, filtered_name(ref.name, kind, percent), arrays, keep, counts,
                          {"kind": kind, "percent": percent, "seed": seed, "chunk": chunk, "x_split": x_split,
                           "down_max_angle_deg": DOWN_MAX_ANGLE_DEG}, out)


def first_trajectories(env: str | None = None, dataset: str | Path | None = None, *, trajectories: int,
                       out: str | Path | None = None) -> dict:
    """Write the copy of a dataset that keeps its first ``trajectories`` trajectories, whole; returns what was written.

    For data-size curves (any env family). The file is ``<base>-first<n>.npz`` in ``out`` (default:
    the probe data directory) with the source's ``-val.npz`` unchanged, so that validation losses
    of every size measure the same distribution. ``n`` must be below the source's trajectory count.
    """
    if isinstance(trajectories, bool) or not isinstance(trajectories, int) or trajectories < 1:
        raise ProbeError(f"--trajectories must be a whole number ≥ 1, got {trajectories!r}")
    ref, base_name = source_of(env, dataset)
    arrays = read_arrays(ref, env)
    ends = np.flatnonzero(np.asarray(arrays["terminals"]).astype(bool)) + 1
    if len(ends) < 2:  # "must be fewer" would ask for fewer than 1
        raise ProbeError(f"{ref.name} has {len(ends)} trajector{'y' if len(ends) == 1 else 'ies'}: a copy of its "
                         "first N needs a source of 2 or more")
    if trajectories >= len(ends):
        raise ProbeError(f"{ref.name} has {len(ends)} trajectories; --trajectories must be fewer (1 to "
                         f"{len(ends) - 1}), got {trajectories}")
    keep = np.zeros(len(arrays["terminals"]), dtype=bool)
    keep[:ends[trajectories - 1]] = True
    counts = {"trajectories_in_source": int(len(ends)), "rows": int(len(keep)), "removed_rows": int((~keep).sum())}
    return write_filtered(ref, base_name, f"{ref.name}-first{trajectories}", arrays, keep, counts,
                          {"kind": "trajectories", "first": trajectories}, out)


def write_filtered(ref, base_name: str, name: str, arrays: dict, keep: np.ndarray, counts: dict, rule: dict,
                   out: str | Path | None) -> dict:
    """Write the rows of ``arrays`` under ``keep`` as dataset ``name`` (train file, the source's -val, metadata).

    An existing file of that name is refused unless its metadata records the same ``rule`` of the
    same source; every file is written atomically.
    """
    filtered = apply_mask(arrays, keep)
    out_dir = pio.check_writable_dir(out if out is not None else datasets.data_dir())
    train_path, meta_path = out_dir / f"{name}.npz", datasets.metadata_path(out_dir / f"{name}.npz")
    source_sha = pio.sha256_file(ref.train_path)
    meta = {"generator": "probe.data.filters", "source": "filtered", "base_name": base_name, "filter": rule,
            "from": {"name": ref.name, "path": str(ref.train_path), "source": ref.source, "sha256": source_sha},
            "counts": dict(counts, trajectories=int(np.asarray(filtered["terminals"]).astype(bool).sum()),
                           rows_kept=int(keep.sum()))}
    old = datasets.read_metadata(meta_path) if meta_path.exists() else None
    if train_path.exists() and (old is None or old.get("filter") != meta["filter"]
                                or old.get("from", {}).get("sha256") != source_sha):
        raise ProbeError(f"{train_path} exists and is not this filter of {ref.name}; remove it or pass --out DIR")
    pio.write_npz_atomic(train_path, filtered)
    written = [train_path]
    sha = {train_path.name: pio.sha256_file(train_path)}
    if ref.val_path is not None:
        val_path = datasets.val_path_for(train_path)
        pio.write_bytes_atomic(val_path, ref.val_path.read_bytes())
        written.append(val_path)
        sha[val_path.name] = pio.sha256_file(val_path)
    meta["sha256"] = sha
    pio.write_json_atomic(meta_path, meta)
    written.append(meta_path)
    return {"name": name, "paths": [str(p) for p in written], "meta": json.loads(json.dumps(meta))}
