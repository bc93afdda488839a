"""Embed every segment of a dataset, φ(s_t, s_{t+k}) with i = k, cached on disk.

The cache sits beside the run: ``<run>/embeddings.npy`` and its key ``embeddings.json``
(checkpoint sha256, k, dataset sha256, number of segments). A changed checkpoint, k or
dataset invalidates it, and so does a cache that is not float32 (segments, the model's
width) or holds a non-finite value (:func:`cache_fits`). The random encoder has no checkpoint; its cache lives under
``<out>/<dataset>/random/seed<S>/`` keyed by the sha256 of its parameters.
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import time
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from probe.core import io as pio
from probe.data.npy_header import read_npy_header
from probe.data.observations import gather, is_image_array, obs_tensor, observation_sizes, pairs_tensor
from probe.data.segments import SegmentIndex
from probe.training.runs import load_method, random_encoder

CACHE_FORMAT = 1
EMBED_BATCH = 8192  # segments per forward pass
# frame pairs per forward pass: the Impala trunk's first activations are 64·64·16 floats per pair (128 MiB at 512)
IMAGE_EMBED_BATCH = 512
# What the random baseline copies from the trained run beside it (probe umap, probe neighbours).
ARCHITECTURE_KEYS = ("k", "stride", "temperature", "phi_hidden", "psi_hidden", "head_hidden", "rep_dim", "layer_norm",
                     "drop_xy", "encoder", "obs_shape")


def segment_goals(index: SegmentIndex) -> np.ndarray:
    """Goal index of every segment with i = k (truncated at trajectory ends)."""
    return index.goal_indices(index.starts, index.k)


@torch.no_grad()
def _embed_batches(model, n: int, batch, batch_size: int, progress: bool, device: str, desc: str) -> np.ndarray:
    """(n, rep_dim) float32 ``model.embed(*batch(a, b))`` over consecutive row ranges [a, b),
    with a progress bar in segments/s. The output is preallocated once its width is known:
    no list of chunks plus a concatenated copy."""
    model = model.to(device).eval()
    out = None
    with tqdm(total=n, desc=desc, unit="seg", unit_scale=True, disable=not progress, dynamic_ncols=True) as bar:
        for a in range(0, n, batch_size):
            b = min(a + batch_size, n)
            z = model.embed(*batch(a, b)).float().cpu().numpy()
            if out is None:
                out = np.empty((n, z.shape[1]), np.float32)
            out[a:b] = z
            bar.update(b - a)
    if out is None:
        return np.zeros((0, 0), np.float32)
    return out


def embed_segments(model, data: dict, index: SegmentIndex, batch_size: int = EMBED_BATCH,
                   progress: bool = True, device: str = "cpu", desc: str = "embed") -> np.ndarray:
    """(len(index), rep_dim) float32 φ(s_t, s_{t+k}) for every segment, batched (states gathered
    per batch on ``device``), with a progress bar in segments/s."""
    obs = obs_tensor(data["observations"], device)  # frames stay uint8 on the CPU; a batch of rows moves
    starts = index.starts
    goals = np.asarray(segment_goals(index), np.int64)
    if is_image_array(data["observations"]):
        batch_size = min(batch_size, IMAGE_EMBED_BATCH)

    def batch(a: int, b: int):
        """States and goals of rows a..b-1, as tensors on the device."""
        return gather(obs, starts[a:b], device), gather(obs, goals[a:b], device)

    return _embed_batches(model, len(starts), batch, batch_size, progress, device, desc)


def embed_pairs(model, s: np.ndarray, g: np.ndarray, batch_size: int = EMBED_BATCH, progress: bool = False,
                device: str = "cpu", desc: str = "embed") -> np.ndarray:
    """(n, rep_dim) float32 φ(s, g) for arrays of states and goals (n, obs_dim), batched."""

    if is_image_array(s):
        batch_size = min(batch_size, IMAGE_EMBED_BATCH)

    def batch(a: int, b: int):
        """States and goals of rows a..b-1, as tensors on the device (frames as uint8)."""
        return pairs_tensor(s[a:b], device), pairs_tensor(g[a:b], device)

    return _embed_batches(model, len(s), batch, batch_size, progress, device, desc)


def random_config(family_cfg: dict, run_cfg: dict | None) -> dict:
    """The random baseline's config: the family defaults with the architecture (and k, stride,
    τ) of the trained run it is compared with, so that only training differs."""
    cfg = dict(family_cfg)
    if run_cfg:
        cfg.update({key: run_cfg[key] for key in ARCHITECTURE_KEYS if key in run_cfg})
    return cfg


def params_sha256(model) -> str:
    """sha256 over a model's parameters and buffers (names, shapes and bytes), in order."""
    h = hashlib.sha256()
    for name, t in model.state_dict().items():
        h.update(name.encode())
        h.update(str(tuple(t.shape)).encode())
        h.update(t.detach().cpu().contiguous().numpy().tobytes())
    return h.hexdigest()


def _read_key(path: Path) -> dict | None:
    """A cache's key (None when missing or torn: the cache is recomputed); ProbeError for a symlink, a file that
    is not regular or not text (:func:`probe.core.io.read_text_bounded`), which a rewrite would replace."""
    if not pio.check_regular(path):
        return None
    try:
        return pio.loads_json_bounded(pio.read_text_bounded(path), str(path))  # nested too deep: ProbeError, kept
    except ValueError:
        return None


def read_cache(npy: Path) -> np.ndarray | None:
    """A cached ``embeddings.npy``: None when it is torn or holds something else than a 2-D float32 array (it is
    embedded again and rewritten); ProbeError, the file kept, when its header is not one ``np.save`` writes
    (:func:`probe.data.npy_header.read_npy_header`: read without recursion, before numpy parses it)."""
    with pio.open_bounded(npy, pio.READ_CAPS["array"]) as f:
        shape, fortran, dtype, header_bytes = read_npy_header(f, f"embeddings cache {npy}")
        nbytes = dtype.itemsize
        for dim in shape:
            nbytes *= dim  # Python ints: no overflow, however large the header's claim
        if dtype != np.float32 or len(shape) != 2 or fortran or nbytes != os.fstat(f.fileno()).st_size - header_bytes:
            return None
        f.seek(0)
        try:
            return np.load(f, allow_pickle=False)
        except (OSError, ValueError):
            return None


def cache_fits(emb: np.ndarray, model, data: dict, index: SegmentIndex, device: str = "cpu") -> bool:
    """Whether a cached embedding array can be trusted: float32, (segments, the model's width), finite.
    The width is the model's output on the first segment (one row embedded)."""
    if not isinstance(emb, np.ndarray) or emb.dtype != np.float32 or emb.ndim != 2 or emb.shape[0] != len(index) \
            or not np.isfinite(emb).all():
        return False
    if len(index) == 0:
        return True
    t = index.starts[:1]
    obs = np.asarray(data["observations"])
    return embed_pairs(model, obs[t], obs[index.goal_indices(t, index.k)], device=device).shape[1] == emb.shape[1]


def cached_embed(model, key: dict, cache_dir: Path, data: dict, index: SegmentIndex, *, progress: bool = True,
                 device: str = "cpu", desc: str = "embed") -> tuple[np.ndarray, dict]:
    """Embeddings from ``cache_dir`` when its key equals ``key`` (plus format, k, segment
    count); else embed and write the cache. Returns (embeddings, info) with ``cached`` and
    ``seconds`` in info. A cache file that is a symlink or not a regular file is refused (ProbeError) before
    anything is embedded or written."""
    cache_dir = Path(cache_dir)
    key = dict(key, format=CACHE_FORMAT, k=int(index.k), segments=int(len(index)))
    npy, key_path = cache_dir / "embeddings.npy", cache_dir / "embeddings.json"
    t0 = time.perf_counter()
    cached, cached_key = pio.check_regular(npy), _read_key(key_path)  # both checked before any work
    if cached and cached_key == json.loads(json.dumps(key)):
        emb = read_cache(npy)
        if emb is not None and cache_fits(emb, model, data, index, device):
            return emb, {"cached": True, "seconds": round(time.perf_counter() - t0, 3), "path": str(npy)}
    emb = embed_segments(model, data, index, progress=progress, device=device, desc=desc)
    seconds = time.perf_counter() - t0
    buf = io.BytesIO()
    np.save(buf, emb)
    pio.write_bytes_atomic(npy, buf.getvalue())
    pio.write_json_atomic(key_path, key)
    return emb, {"cached": False, "seconds": round(seconds, 3), "path": str(npy),
                 "segments_per_s": round(len(index) / max(seconds, 1e-9), 1)}


def run_embeddings(run_dir: Path, data: dict, dataset_sha256: str, *, progress: bool = True,
                   device: str = "cpu") -> tuple[np.ndarray, dict, SegmentIndex]:
    """Embeddings of every segment for a trained run (its own k), cached in the run directory.
    Returns (embeddings, info, segment index); info holds the config and cache facts."""
    run_dir = Path(run_dir)
    model, cfg = load_method(run_dir)
    index = SegmentIndex(data, cfg["k"], cfg["stride"])
    ckpt_sha = hashlib.sha256(pio.read_bytes_bounded(run_dir / "checkpoint.pt", pio.READ_CAPS["checkpoint"]))
    key = {"encoder": cfg["method"], "checkpoint_sha256": ckpt_sha.hexdigest(),
           "dataset_sha256": dataset_sha256}
    emb, info = cached_embed(model, key, run_dir, data, index, progress=progress, device=device,
                             desc=f"embed {cfg['method']}")
    return emb, dict(info, method=cfg["method"], k=cfg["k"], step=cfg["step"], run_dir=str(run_dir)), index


def random_embeddings(cache_dir: Path, family_cfg: dict, data: dict, k: int, dataset_sha256: str, *,
                      seed: int = 0, progress: bool = True,
                      device: str = "cpu") -> tuple[np.ndarray, dict, SegmentIndex]:
    """Embeddings of every segment under the random encoder (φ at its seeded initialisation),
    cached in ``cache_dir`` (keyed by the sha256 of its parameters)."""
    sizes = observation_sizes(data["observations"].shape)
    action_dim = int(data["actions"].shape[1])
    cfg = dict(family_cfg, k=int(k), **{key: v for key, v in sizes.items() if key != "obs_dim"})
    model, cfg = random_encoder(cfg, sizes["obs_dim"], action_dim, seed)
    stride = cfg["stride"] if k % cfg["stride"] == 0 else 1
    index = SegmentIndex(data, int(k), stride)
    key = {"encoder": "random", "seed": int(seed), "params_sha256": params_sha256(model),
           "dataset_sha256": dataset_sha256}
    emb, info = cached_embed(model, key, Path(cache_dir), data, index, progress=progress, device=device,
                             desc="embed random")
    return emb, dict(info, method="random", k=int(k), step=0, run_dir=str(cache_dir)), index
