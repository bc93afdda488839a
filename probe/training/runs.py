"""Run storage: saving and resuming a run directory, its lock, and its metrics file.

A run lives in ``<out>/<dataset>/<method or agent>/seed<S>/`` (:mod:`probe.training.layout`) with
``config.json``, ``checkpoint.pt`` (:mod:`probe.training.checkpoints`, the format and its safe reader) and
``metrics.jsonl``, all written atomically; :mod:`probe.training.discovery` finds and loads trained runs.
:func:`resume_run` takes a lock per run directory (``<run>/.lock``, released by the OS when the process
dies) before anything in it is written, removes the stale temp files of a killed write, and resumes only a
checkpoint that agrees on the run's identity keys (:mod:`probe.config.schema`). A config.json is written
after its checkpoint, never ahead of it. The names of those three modules are importable from here too.
"""

from __future__ import annotations

import ctypes
import fcntl
import json
import math
import os
import signal
import sys
from pathlib import Path

import torch

from probe.config import schema
from probe.core import io as pio
from probe.core.errors import ProbeError
from probe.training.checkpoints import (  # noqa: F401 (re-exported: the format's names)
    CHECKPOINT_FORMAT,
    READABLE_FORMATS,
    check_archive,
    is_count,
    jsonable_config,
    load_checkpoint,
    save_checkpoint,
)
from probe.training.discovery import (  # noqa: F401 (re-exported: finding and loading runs)
    find_runs,
    load_agent,
    load_encoder,
    load_method,
    random_encoder,
    read_run,
    restored,
)
from probe.training.layout import check_layout, run_dir  # noqa: F401 (re-exported)
from probe.training.trainables import build_agent_for  # noqa: F401 (re-exported)

# Config entries that define a run: a checkpoint trained with other values is not resumed. They, the values an
# older run without a later identity key means, and the renamed keys are the run specs' (probe.config.schema).
IDENTITY_KEYS = schema.MethodSpec.identity_keys()
AGENT_IDENTITY_KEYS = schema.AgentSpec.identity_keys()
LATER_IDENTITY_DEFAULTS = {**schema.MethodSpec.later_defaults(), **schema.AgentSpec.later_defaults()}
LEGACY_KEYS = schema.LEGACY_KEYS
upgrade_config = schema.upgrade_keys


def save_run(directory: Path, model, opt, rng, step: int, cfg: dict, metrics: list[dict]) -> None:
    """Checkpoint (model, optimiser, sampler RNG, step, config), then config.json and metrics, each
    atomically: config.json is never ahead of the checkpoint. config.json also records the torch
    thread count (``torch_threads``): CPU results are bit-identical only at one thread count, so
    :func:`resume_run` warns when a run resumes with another (it is not an identity key)."""
    save_checkpoint(directory / "checkpoint.pt", model.state_dict(), opt.state_dict(), rng.bit_generator.state,
                    step, cfg)
    pio.write_json_atomic(Path(directory) / "config.json",
                          jsonable_config(dict(cfg, torch_threads=torch.get_num_threads())))
    write_metrics(directory / "metrics.jsonl", metrics)


_HELD_LOCKS: dict[Path, int] = {}  # run directory -> open lock file descriptor, in this process


def lock_run(directory: Path) -> Path:
    """Take ``<directory>/.lock`` (fcntl.flock, exclusive, not waiting) for this process, then
    remove stale temp files of a killed write. A second process gets a ProbeError naming the
    holder. Taking a lock this process holds is a no-op; the OS releases it when the process dies.
    A ``.lock`` that is a symlink or not a regular file is refused (:func:`probe.core.io.open_regular`).
    """
    directory = Path(directory)
    key = directory.resolve()
    if key in _HELD_LOCKS:
        return directory
    directory.mkdir(parents=True, exist_ok=True)
    lock_path = directory / ".lock"
    fd = pio.open_regular(lock_path, os.O_RDWR | os.O_CREAT)  # never through a symlink: it would truncate its target
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        holder = os.pread(fd, 200, 0).decode(errors="replace").strip() or "another process"
        os.close(fd)
        raise ProbeError(f"run directory {directory} is in use by {holder} (lock {lock_path}); wait for it "
                         "to finish or use another --out") from None
    os.ftruncate(fd, 0)
    os.pwrite(fd, f"pid {os.getpid()} on {os.uname().nodename}\n".encode(), 0)
    _HELD_LOCKS[key] = fd
    for stale in directory.glob(".*.tmp"):  # a write killed between its temp file and the rename
        if stale.is_symlink() or not stale.is_dir():
            stale.unlink(missing_ok=True)
    return directory


def release_run(directory: Path) -> None:
    """Release this process's lock on ``directory`` (no-op when not held)."""
    fd = _HELD_LOCKS.pop(Path(directory).resolve(), None)
    if fd is not None:
        os.close(fd)


def die_with_parent() -> None:
    """Ask the kernel to SIGKILL this process when its parent dies (Linux prctl PR_SET_PDEATHSIG;
    a no-op elsewhere): worker processes never outlive the command that started them."""
    if not sys.platform.startswith("linux"):
        return
    libc = ctypes.CDLL(None, use_errno=True)
    PR_SET_PDEATHSIG = 1
    libc.prctl(PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0)
    if os.getppid() == 1:  # the parent died before the prctl
        os._exit(1)


def check_finite_row(row: dict, directory: Path) -> None:
    """ProbeError when a metrics row's train or val loss is not finite: the run stops before it
    checkpoints, so the last good checkpoint in ``directory`` is kept."""
    bad = [k for k in ("train_loss", "val_loss") if isinstance(row.get(k), float) and not math.isfinite(row[k])]
    if bad:
        ckpt = Path(directory) / "checkpoint.pt"
        kept = (f"the last good checkpoint (step {load_checkpoint(ckpt)['step']}) is kept" if pio.check_regular(ckpt)
                else "no checkpoint was written")
        raise ProbeError(f"training diverged at step {row['step']}: {bad[0]} is {row[bad[0]]} (mean over the logged "
                         f"window); {kept} in {directory}; check the dataset's values or lower lr/--temperature")


def check_identity(cfg: dict, saved: dict, where: Path, keys: tuple[str, ...]) -> None:
    """Raise ProbeError unless ``cfg`` and a run's ``saved`` config agree on every identity key."""
    def value(config, k):
        return config.get(k, LATER_IDENTITY_DEFAULTS.get(k))

    diffs = [f"{k}: {value(saved, k)!r} in the run, {value(cfg, k)!r} now" for k in keys
             if jsonable_config({k: value(saved, k)}) != jsonable_config({k: value(cfg, k)})]
    if diffs:
        raise ProbeError(f"checkpoint in {where} was trained with other settings ({'; '.join(diffs[:3])}); "
                         "use another --out or remove that run")


def resume_run(directory: Path, cfg: dict, model, opt, rng, identity_keys: tuple[str, ...]) -> tuple[int, list[dict]]:
    """Restore model, optimiser and sampler RNG from ``directory``'s checkpoint, if any, after
    :func:`check_identity`; write config.json; return (step, the metrics rows up to that step).

    The inverse of :func:`save_run`. Takes the run directory's lock first (:func:`lock_run`;
    released by :func:`release_run`). config.json is written now only for a run without a
    checkpoint; otherwise :func:`save_run` rewrites it after the next checkpoint.
    """
    lock_run(directory)
    ckpt_path = Path(directory) / "checkpoint.pt"
    step = 0
    has_checkpoint = pio.check_regular(ckpt_path)
    if has_checkpoint:
        ckpt = load_checkpoint(ckpt_path)
        check_layout(Path(directory), ckpt["config"])
        check_identity(cfg, ckpt["config"], directory, identity_keys)
        try:
            model.load_state_dict(ckpt["model"])
            opt.load_state_dict(ckpt["optimizer"])
            rng.bit_generator.state = ckpt["rng"]
        except (RuntimeError, ValueError, KeyError, TypeError, AttributeError) as exc:
            raise ProbeError(f"checkpoint {ckpt_path} does not match {cfg['method']}: "
                             f"{str(exc).splitlines()[0]}") from None
        step = int(ckpt["step"])
        _warn_thread_count(Path(directory))
    metrics = read_metrics(Path(directory) / "metrics.jsonl", step)
    if not has_checkpoint:
        pio.write_json_atomic(Path(directory) / "config.json", jsonable_config(cfg))
    return step, metrics


def _warn_thread_count(directory: Path) -> None:
    """Print a warning when the run's config.json records another torch thread count than now (ProbeError when
    config.json is a symlink, not a regular file, or not text; a torn one warns nothing: it is rewritten)."""
    path = directory / "config.json"
    if not pio.check_regular(path):
        return
    try:
        saved = pio.loads_json_bounded(pio.read_text_bounded(path), str(path)).get("torch_threads")
    except (ValueError, AttributeError):
        return
    if saved is not None and saved != torch.get_num_threads():
        print(f"warning: {directory} was trained with {saved} torch threads, resumed with {torch.get_num_threads()}: "
              "the result will not be bit-identical to an uninterrupted run (pass the same --jobs)")


def read_metrics(path: Path, upto_step: int) -> list[dict]:
    """The rows of a metrics.jsonl up to ``upto_step`` (none if the file is missing; torn lines skipped).

    ProbeError for a file that is a symlink, not a regular file, not text, or has a row that is not a JSON
    object with a non-negative integer ``step``: such a file is not probe's, and is left as it is.
    """
    if not pio.check_regular(path):
        return []
    rows = []
    for number, line in enumerate(pio.read_text_bounded(path, pio.READ_CAPS["metrics"]).splitlines(), 1):
        try:
            row = pio.loads_json_bounded(line, f"{path}: line {number}")
        except ValueError:
            continue  # a line from a crashed write; the checkpoint decides what is kept
        if not isinstance(row, dict):
            raise ProbeError(f"{path}: line {number} is a JSON {type(row).__name__}, not an object; "
                             "corrupt or not probe's? Remove it")
        if not is_count(row.get("step", 0)):
            raise ProbeError(f"{path}: line {number} has step {row.get('step')!r}, not a non-negative integer; "
                             "corrupt or not probe's? Remove it")
        if row.get("step", 0) <= upto_step:
            rows.append(row)
    return rows


def write_metrics(path: Path, rows: list[dict]) -> None:
    """Write metrics rows as JSON lines, atomically."""
    pio.write_bytes_atomic(path, "".join(json.dumps(r) + "\n" for r in rows).encode())


def final_losses(directory: Path) -> dict:
    """Last train and val loss recorded in a run's metrics.jsonl."""
    rows = read_metrics(Path(directory) / "metrics.jsonl", 1 << 62)
    train = next((r["train_loss"] for r in reversed(rows) if "train_loss" in r), None)
    val = next((r["val_loss"] for r in reversed(rows) if r.get("val_loss") is not None), None)
    step = rows[-1]["step"] if rows else 0
    wall = rows[-1].get("wall_s") if rows else None
    return {"step": step, "train_loss": train, "val_loss": val, "wall_s": wall}
