"""Run directories: layout, checkpoints, metrics files and the loaders.

A run lives in ``<out>/<dataset>/<method or agent>/seed<S>/`` with ``config.json``,
``checkpoint.pt`` and ``metrics.jsonl``, all written atomically. Checkpoints load with
the safe (weights-only) unpickler only. Everything that reads a run (probe umap,
neighbours, eval, rooms, sweeps, notebooks) goes through the loaders here.

One validation layer for runs: :func:`load_checkpoint` checks every field of a checkpoint
(config with a known method or agent, k, stride and widths; the RNG state; the step;
finite weights), :func:`check_layout` checks that a run's method and env family are the
ones its place in ``<out>/<dataset>/<method>/seed<S>`` names, and :func:`lock_run` takes
a lock per run directory (``<run>/.lock``, released by the OS when the process dies)
before anything in it is written; stale temp files of a killed write are removed then.
A config.json is written after its checkpoint, never ahead of it.
"""

from __future__ import annotations

import io
import json
import os
import re
from pathlib import Path

import torch

from models import Method, build_method
from models.agents import HierarchicalAgent, build_agent
from probe.config import schema
from probe.core import io as pio
from probe.core.errors import ProbeError
from probe.data.segments import window_len
from probe.training.trainables import trainable_for

# Format 2 keeps only tensors and plain containers in the pickle (model, optimiser) and
# everything else (sampler RNG, step, config) as one JSON string, so that every checkpoint
# loads with ``torch.load(weights_only=True)``: a checkpoint can never run code.
CHECKPOINT_FORMAT = 2
READABLE_FORMATS = (1, 2)  # format 1 (earlier versions) is read when the safe loader accepts it
# Config entries that define a run: a checkpoint trained with other values is not resumed. They, the values an
# older run without a later identity key means, and the renamed keys are the run specs' (probe.config.schema).
IDENTITY_KEYS = schema.MethodSpec.identity_keys()
AGENT_IDENTITY_KEYS = schema.AgentSpec.identity_keys()
LATER_IDENTITY_DEFAULTS = {**schema.MethodSpec.later_defaults(), **schema.AgentSpec.later_defaults()}
LEGACY_KEYS = schema.LEGACY_KEYS
upgrade_config = schema.upgrade_keys


def build_agent_for(cfg: dict) -> HierarchicalAgent:
    """The agent of a run config (``obs_dim``, ``action_dim`` and the agent's settings), its
    auxiliary objective sized to the config's segment window (``k``, ``stride``)."""
    aux_window = window_len(cfg["k"], cfg["stride"]) if cfg.get("aux") else None
    return build_agent(cfg["obs_dim"], cfg["action_dim"], cfg, aux_window)


def run_dir(out: Path, dataset_name: str, method: str, seed: int) -> Path:
    """``<out>/<dataset>/<method>/seed<S>``."""
    return Path(out) / dataset_name / method / f"seed{seed}"


def jsonable_config(cfg) -> dict:
    """``cfg`` (a dict or a :class:`probe.config.schema.RunSpec`) as plain JSON types, as config.json and the
    checkpoint store it."""
    return pio.jsonable(dict(cfg))


def load_checkpoint(path: Path) -> dict:
    """Load and check a checkpoint with the safe (weights-only) unpickler.

    Returns ``{"model", "optimizer", "rng", "step", "config"}``. A corrupt file, a file the
    safe loader refuses (a crafted pickle, or an old checkpoint holding other objects) and a
    checkpoint whose fields are malformed raise ProbeError; the file stays untouched and is
    never unpickled unsafely. A symlink, FIFO, device or directory in its place is refused unopened.
    """
    path = Path(path)
    with pio.open_bounded(path, pio.READ_CAPS["checkpoint"]) as f:  # a regular file only: never a FIFO
        check_archive(f, path)
        ckpt = _safe_load(f, path)
    if not isinstance(ckpt, dict) or ckpt.get("format") not in READABLE_FORMATS or "model" not in ckpt:
        raise ProbeError(f"corrupt checkpoint {path}: not a probe checkpoint (format {CHECKPOINT_FORMAT})")
    if ckpt["format"] >= 2:
        meta = ckpt.get("meta")
        if not isinstance(meta, str) or len(meta) > pio.READ_CAPS["json"]:
            raise ProbeError(f"corrupt checkpoint {path}: its meta record is not JSON text of at most "
                             f"{pio.READ_CAPS['json']} characters")
        try:
            meta = pio.loads_json_bounded(meta, f"corrupt checkpoint {path}: its meta record")
        except ValueError:
            raise ProbeError(f"corrupt checkpoint {path}: its meta record is not JSON") from None
    else:
        meta = ckpt
    if not isinstance(meta, dict):
        raise ProbeError(f"corrupt checkpoint {path}: its meta record is not a mapping")
    out = {"model": ckpt["model"], "optimizer": ckpt.get("optimizer"), "rng": meta.get("rng"),
           "step": meta.get("step"), "config": meta.get("config")}
    if not isinstance(out["model"], dict):
        raise ProbeError(f"corrupt checkpoint {path}: its model weights are not a state dict")
    if not isinstance(out["config"], dict) or not (out["config"].get("method") or out["config"].get("agent")):
        raise ProbeError(f"corrupt checkpoint {path}: missing or malformed config")
    if not _is_int(out["step"], 0):
        raise ProbeError(f"corrupt checkpoint {path}: step {out['step']!r} is not a non-negative integer")
    out["config"] = upgrade_config(out["config"])
    _check_config(out["config"], path, out["model"])
    rng = out["rng"]
    if not (isinstance(rng, dict) and isinstance(rng.get("bit_generator"), str) and isinstance(rng.get("state"), dict)):
        raise ProbeError(f"corrupt checkpoint {path}: its sampler RNG state is missing or malformed")
    for name, tensor in out["model"].items():
        if not isinstance(tensor, torch.Tensor):
            raise ProbeError(f"corrupt checkpoint {path}: weight {name!r} is not a tensor")
        if tensor.is_floating_point() and not bool(torch.isfinite(tensor).all()):
            raise ProbeError(f"corrupt checkpoint {path}: weight {name!r} has non-finite values (NaN or inf)")
    return out


def check_archive(f, path: Path) -> None:
    """ProbeError unless the open checkpoint ``f`` is a zip archive as ``torch.save`` writes one, read from its
    directory before anything is unpickled: every member stored uncompressed (torch inflates deflated members too,
    so a crafted file of megabytes could fill gigabytes), each member's size its stored size within the file, and
    their total within the memory available. ``f`` is left at its start."""
    import zipfile

    from probe.core.zips import check_member_names
    from probe.data.datasets import available_memory

    size = os.fstat(f.fileno()).st_size
    try:
        with zipfile.ZipFile(f) as archive:
            check_member_names(path, archive)
            infos = archive.infolist()
    except (zipfile.BadZipFile, EOFError, OSError, ValueError) as exc:
        raise ProbeError(f"corrupt checkpoint {path}: not a zip archive as torch.save writes ({type(exc).__name__}: "
                         f"{str(exc).splitlines()[0][:120] if str(exc) else ''})") from None
    total = 0
    for info in infos:
        if info.compress_type != zipfile.ZIP_STORED:
            raise ProbeError(f"corrupt checkpoint {path}: member {info.filename[:80]!r} is compressed (zip method "
                             f"{info.compress_type}); torch.save stores every member as it is, so this file is "
                             "crafted (it could inflate far beyond its size)")
        if info.file_size != info.compress_size or info.file_size > size:
            raise ProbeError(f"corrupt checkpoint {path}: member {info.filename[:80]!r} claims {info.file_size} "
                             f"bytes from {info.compress_size} stored in a {size}-byte file: corrupt or crafted zip")
        total += info.file_size
    available = available_memory()
    if available is not None and total > available:
        raise ProbeError(f"checkpoint {path} needs {total / 2**30:.3g} GiB to load, more than the "
                         f"{available / 2**30:.3g} GiB of memory available")
    f.seek(0)


def _safe_load(f, path: Path):
    """``torch.load`` of the open checkpoint ``f`` with the weights-only unpickler; ProbeError when it fails."""
    import pickle

    try:
        return torch.load(f, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as exc:
        first = str(exc).splitlines()[0][:160] if str(exc) else type(exc).__name__
        raise ProbeError(f"refused checkpoint {path}: the safe loader rejects it ({first}); probe never runs "
                         f"code from a checkpoint. If an older probe wrote it, remove {path.parent} and train it "
                         "again") from None
    except Exception as exc:  # torch raises many types for truncated/corrupt zips
        raise ProbeError(f"corrupt checkpoint {path}: {type(exc).__name__}: "
                         f"{str(exc).splitlines()[0][:120] if str(exc) else ''}") from None


def _is_int(value, minimum: int) -> bool:
    return isinstance(value, int) and not isinstance(value, bool) and value >= minimum


def _check_config(cfg: dict, path: Path, weights: dict | None = None) -> None:
    """A checkpoint's config names a known method or agent, with positive integer k, stride and widths, every
    size within :data:`probe.config.limits.LIMITS`, and (``weights``: its state dict) the tensor names and
    shapes of the model it describes, built on the meta device first so that nothing is allocated."""
    from models import METHODS
    from probe.config import limits
    from probe.config.defaults import AGENTS

    agent, method = cfg.get("agent"), cfg.get("method")
    if schema.spec_class(cfg) is schema.AgentSpec:
        if agent not in AGENTS:
            raise ProbeError(f"corrupt checkpoint {path}: unknown agent {agent!r} (known: {', '.join(AGENTS)})")
    elif method not in METHODS:
        raise ProbeError(f"corrupt checkpoint {path}: unknown method {method!r} (known: {', '.join(METHODS)})")
    for key in ("k", "stride", "obs_dim", "action_dim"):
        if not _is_int(cfg.get(key), 1):
            raise ProbeError(f"corrupt checkpoint {path}: config {key} is {cfg.get(key)!r}, "
                             "expected a positive integer")
    try:
        for key, value in cfg.items():
            limits.check_config_value(key, value, f"config {key}")
    except ProbeError as exc:
        raise ProbeError(f"corrupt checkpoint {path}: {exc}") from None
    if weights is not None and cfg.get("actor_inputs", "state") == "state":  # the phi variant's builder is analysis'
        _check_shapes(cfg, weights, path)


def _check_shapes(cfg: dict, weights: dict, path: Path) -> None:
    """ProbeError unless ``weights`` has the tensor names and shapes of the model ``cfg`` describes."""
    try:
        with torch.device("meta"):  # shapes only: a config that claims huge layers allocates nothing
            model = trainable_for(cfg).build(cfg)
    except KeyError:  # a partial config (older formats, hand-made tests): its sizes are capped, shapes checked at load
        return
    except (TypeError, ValueError, RuntimeError) as exc:
        raise ProbeError(f"corrupt checkpoint {path}: its config does not describe a model "
                         f"({type(exc).__name__}: {str(exc).splitlines()[0][:120] if str(exc) else ''})") from None
    expected = {k: tuple(v.shape) for k, v in model.state_dict().items()}
    found = {k: tuple(v.shape) for k, v in weights.items() if isinstance(v, torch.Tensor)}
    if expected == found:
        return
    name = next(iter(sorted(set(expected) ^ set(found))), None) or next(k for k in expected if expected[k] != found[k])
    raise ProbeError(f"corrupt checkpoint {path}: its weights do not match its config ({cfg.get('dataset')}, "
                     f"{cfg.get('agent') or cfg.get('method')}): {name} is {found.get(name, 'missing')} in the "
                     f"weights, {expected.get(name, 'absent')} in the config")


def check_layout(directory: Path, cfg: dict) -> None:
    """ProbeError unless a run in ``<out>/<dataset>/<method>/seed<S>`` holds that method (or agent)
    and a run of that dataset's env family (name and observation width). Run directories
    outside that layout (a copy elsewhere) are not checked."""
    from models import METHODS
    from probe.config.defaults import AGENTS
    from probe.data import datasets

    directory = Path(directory)
    if not re.fullmatch(r"seed\d+", directory.name):
        return
    named = directory.parent.name
    found = cfg.get("agent") or cfg.get("method")
    if (named in METHODS or named in AGENTS) and found != named:
        raise ProbeError(f"{directory} holds a {found!r} run, not {named!r} as its directory says; "
                         "remove it or train it again")
    family = datasets.env_family(directory.parent.parent.name)
    if family in datasets.FAMILY_WIDTHS:
        run_family = datasets.env_family(str(cfg.get("dataset", "")))
        if run_family in datasets.FAMILY_WIDTHS and run_family != family:
            raise ProbeError(f"{directory} holds a run trained on {cfg.get('dataset')!r} ({run_family}), not a "
                             f"{family} run; remove it or train it again")
        width = datasets.FAMILY_WIDTHS[family]["observations"]
        if cfg.get("obs_dim") != width:
            raise ProbeError(f"{directory}: its run has observation width {cfg.get('obs_dim')}, but {family} "
                             f"expects {width}; remove it or train it again")


def save_checkpoint(path: Path, model_state: dict, optimizer_state: dict, rng_state: dict, step: int,
                    cfg: dict) -> None:
    """torch.save (tensors and plain containers only; the rest as JSON) into memory, then an atomic write."""
    meta = json.dumps({"rng": rng_state, "step": int(step), "config": jsonable_config(cfg)})
    buf = io.BytesIO()
    torch.save({"format": CHECKPOINT_FORMAT, "model": model_state, "optimizer": optimizer_state, "meta": meta}, buf)
    pio.write_bytes_atomic(path, buf.getvalue())


def read_run(directory: Path) -> tuple[Path, dict]:
    """A run directory's checkpoint path and its loaded checkpoint (checked against the directory's place)."""
    ckpt_path = Path(directory) / "checkpoint.pt"
    if not pio.check_regular(ckpt_path):
        raise ProbeError(f"no checkpoint in {directory}")
    ckpt = load_checkpoint(ckpt_path)
    check_layout(Path(directory), ckpt["config"])
    return ckpt_path, ckpt


def restored(model, ckpt: dict, ckpt_path: Path):
    """``model`` with the checkpoint's weights, in eval mode, and the run's config with ``step``."""
    try:
        model.load_state_dict(ckpt["model"])
    except RuntimeError as exc:
        raise ProbeError(f"checkpoint {ckpt_path} does not match its config: {str(exc).splitlines()[0]}") from None
    model.eval()
    return model, dict(ckpt["config"], step=ckpt["step"])


def load_method(directory: Path) -> tuple[Method, dict]:
    """The trained method and its config from a run directory (for embedding)."""
    ckpt_path, ckpt = read_run(directory)
    trainable = trainable_for(ckpt["config"])
    model, cfg = restored(trainable.build(ckpt["config"]), ckpt, ckpt_path)
    return trainable.encoder(model), cfg  # an agent's (probe train) is its φ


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
    import fcntl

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
    import ctypes
    import signal
    import sys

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
    import math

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
        if not _is_int(row.get("step", 0), 0):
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


def find_runs(out: Path, dataset_name: str) -> dict[str, list[Path]]:
    """Every run directory with a checkpoint under ``<out>/<dataset>/``, by method name."""
    root = Path(out) / dataset_name
    runs: dict[str, list[Path]] = {}
    if not root.is_dir():
        return runs
    for ckpt in sorted(root.glob("*/seed*/checkpoint.pt")):
        runs.setdefault(ckpt.parent.parent.name, []).append(ckpt.parent)
    return runs


def random_encoder(family_cfg: dict, obs_dim: int, action_dim: int, seed: int = 0) -> tuple[Method, dict]:
    """The paper's random baseline: φ at its initialisation (seeded), never trained."""
    cfg = dict(family_cfg, method="random", seed=seed, obs_dim=obs_dim, action_dim=action_dim, step=0)
    torch.manual_seed(seed)
    model = build_method("random", obs_dim, action_dim, cfg, window_len=window_len(cfg["k"], cfg["stride"]))
    model.eval()
    return model, cfg


def load_agent(directory: Path, device: str = "cpu"):
    """The trained hierarchical agent and its config (with ``step``) from a ``probe train`` run directory."""

    ckpt_path, ckpt = read_run(directory)
    cfg = ckpt["config"]
    if schema.spec_class(cfg) is not schema.AgentSpec:
        raise ProbeError(f"{directory} is a {cfg.get('method')} encoder run, not an agent (probe train) run")
    agent, cfg = restored(build_agent_for(cfg), ckpt, ckpt_path)
    return agent.to(device), cfg


def load_encoder(directory: Path):
    """φ of an agent run (a module with ``embed(s, g)``) and its config: what probe umap/neighbours embed with."""
    agent, cfg = load_agent(directory)
    return agent.encoder, cfg
