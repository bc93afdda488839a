"""The checkpoint format of a run: what ``checkpoint.pt`` holds, how it is written, and how it is read safely.

A checkpoint is ``torch.save`` of tensors and plain containers only (model and optimiser state), with the rest
(the sampler RNG state, the step and the run's config) as one JSON string; it is written into memory and then
atomically. It is read back only after its zip directory has been checked (no compressed member, sizes within
the file and the memory available, no NUL or repeated member name), with the weights-only unpickler, and with
every field checked: a known method or agent, sizes within :mod:`probe.config.limits`, the tensor names and
shapes of the model the config describes (built on the meta device), finite weights.
"""

from __future__ import annotations

import io
import json
import os
import pickle
import zipfile
from pathlib import Path

import torch

from models import METHODS
from probe.config import limits, schema
from probe.config.defaults import AGENTS
from probe.core import io as pio
from probe.core.errors import ProbeError
from probe.core.zips import check_member_names
from probe.data.npz_files import available_memory
from probe.training.trainables import trainable_for

CHECKPOINT_FORMAT = 2
READABLE_FORMATS = (1, 2)  # format 1 (earlier versions) is read when the safe loader accepts it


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
    meta = _meta_of(ckpt, path)
    out = {"model": ckpt["model"], "optimizer": ckpt.get("optimizer"), "rng": meta.get("rng"),
           "step": meta.get("step"), "config": meta.get("config")}
    if not isinstance(out["model"], dict):
        raise ProbeError(f"corrupt checkpoint {path}: its model weights are not a state dict")
    if not isinstance(out["config"], dict) or not schema.run_name(out["config"]):
        raise ProbeError(f"corrupt checkpoint {path}: missing or malformed config")
    if not _is_int(out["step"], 0):
        raise ProbeError(f"corrupt checkpoint {path}: step {out['step']!r} is not a non-negative integer")
    out["config"] = schema.upgrade_keys(out["config"])
    _check_config(out["config"], path, out["model"])
    rng = out["rng"]
    if not (isinstance(rng, dict) and isinstance(rng.get("bit_generator"), str) and isinstance(rng.get("state"), dict)):
        raise ProbeError(f"corrupt checkpoint {path}: its sampler RNG state is missing or malformed")
    _check_weights(out["model"], path)
    return out


def _meta_of(ckpt: dict, path: Path) -> dict:
    """The meta record of a loaded checkpoint: format 2's JSON string parsed (bounded), format 1's own fields."""
    if ckpt["format"] < 2:
        return ckpt
    meta = ckpt.get("meta")
    if not isinstance(meta, str) or len(meta) > pio.READ_CAPS["json"]:
        raise ProbeError(f"corrupt checkpoint {path}: its meta record is not JSON text of at most "
                         f"{pio.READ_CAPS['json']} characters")
    try:
        meta = pio.loads_json_bounded(meta, f"corrupt checkpoint {path}: its meta record")
    except ValueError:
        raise ProbeError(f"corrupt checkpoint {path}: its meta record is not JSON") from None
    if not isinstance(meta, dict):
        raise ProbeError(f"corrupt checkpoint {path}: its meta record is not a mapping")
    return meta


def _check_weights(weights: dict, path: Path) -> None:
    """Every weight a tensor, every floating one finite."""
    for name, tensor in weights.items():
        if not isinstance(tensor, torch.Tensor):
            raise ProbeError(f"corrupt checkpoint {path}: weight {name!r} is not a tensor")
        if tensor.is_floating_point() and not bool(torch.isfinite(tensor).all()):
            raise ProbeError(f"corrupt checkpoint {path}: weight {name!r} has non-finite values (NaN or inf)")


def check_archive(f, path: Path) -> None:
    """ProbeError unless the open checkpoint ``f`` is a zip archive as ``torch.save`` writes one, read from its
    directory before anything is unpickled: every member stored uncompressed (torch inflates deflated members too,
    so a crafted file of megabytes could fill gigabytes), each member's size its stored size within the file, and
    their total within the memory available. ``f`` is left at its start."""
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


def is_count(value) -> bool:
    """Whether ``value`` is a non-negative integer (a bool is not)."""
    return _is_int(value, 0)


def _is_int(value, minimum: int) -> bool:
    return isinstance(value, int) and not isinstance(value, bool) and value >= minimum


def _check_config(cfg: dict, path: Path, weights: dict | None = None) -> None:
    """A checkpoint's config names a known method or agent, with positive integer k, stride and widths, every
    size within :data:`probe.config.limits.LIMITS`, and (``weights``: its state dict) the tensor names and
    shapes of the model it describes, built on the meta device first so that nothing is allocated."""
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
            model = _trainable(cfg).build(cfg)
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


def save_checkpoint(path: Path, model_state: dict, optimizer_state: dict, rng_state: dict, step: int,
                    cfg: dict) -> None:
    """torch.save (tensors and plain containers only; the rest as JSON) into memory, then an atomic write."""
    meta = json.dumps({"rng": rng_state, "step": int(step), "config": jsonable_config(cfg)})
    buf = io.BytesIO()
    torch.save({"format": CHECKPOINT_FORMAT, "model": model_state, "optimizer": optimizer_state, "meta": meta}, buf)
    pio.write_bytes_atomic(path, buf.getvalue())


def _trainable(cfg):
    return trainable_for(cfg)
