"""Peak memory of training on, and embedding, a 1M-frame visual dataset (12.3 GB of uint8 frames).

    .venv/bin/python bench/visual_memory.py [--frames 1000000] [--steps 100] [--work DIR] [--keep]

Writes a synthetic ``visual-humanoidmaze-medium-navigate-v0.npz`` (uint8 [N, 64, 64, 3] frames from a seeded
generator, humanoid-sized actions, a trajectory end every 1,001 steps) as probe's generator writes one (an
uncompressed npz, written in chunks), then, each in a fresh process:

- ``train``: probe's loader (frames memory-mapped), the segment index (k 100, stride 4) and ``--steps`` steps of
  visual CARL (impala_small, batch 256, one thread) through the one training loop;
- ``embed``: every segment embedded by a random visual φ (:func:`probe.analysis.embed.embed_segments`).

A sampler thread reads ``/proc/self/status`` every 0.2 s: ``VmRSS`` (all resident pages), ``RssAnon`` (the
process's own memory: what must fit in RAM) and ``RssFile`` (pages of the mapped file, which the kernel drops
under pressure). Prints one markdown row per phase with the peaks, the wall time and the load average.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
NAME = "visual-humanoidmaze-medium-navigate-v0"
EPISODE = 1001


def status_kb() -> dict[str, int]:
    """VmRSS, RssAnon and RssFile of this process, in kB."""
    out = {}
    for line in Path("/proc/self/status").read_text().splitlines():
        key, _, value = line.partition(":")
        if key in ("VmRSS", "RssAnon", "RssFile"):
            out[key] = int(value.split()[0])
    return out


class PeakSampler:
    """Records the maxima of :func:`status_kb` every ``every`` seconds on a daemon thread."""

    def __init__(self, every: float = 0.2):
        self.peak = status_kb()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, args=(every,), daemon=True)
        self._thread.start()

    def _run(self, every: float) -> None:
        while not self._stop.wait(every):
            self.peak = {k: max(v, self.peak.get(k, 0)) for k, v in status_kb().items()}

    def stop(self) -> dict[str, int]:
        """The peaks, sampled once more now."""
        self._stop.set()
        self._thread.join()
        self.peak = {k: max(v, self.peak.get(k, 0)) for k, v in status_kb().items()}
        return self.peak


def write_dataset(path: Path, frames: int) -> None:
    """The synthetic dataset, in chunks of 10,000 frames (one chunk in memory at a time)."""
    sys.path.insert(0, str(ROOT))
    from probe.data.generate.stored_npz import write_stored_npz

    chunk = 10_000
    rng = np.random.default_rng(0)

    def frame_chunks():
        for a in range(0, frames, chunk):
            yield rng.integers(0, 256, (min(chunk, frames - a), 64, 64, 3), dtype=np.uint8)

    terminals = np.zeros(frames, bool)
    terminals[EPISODE - 1::EPISODE] = True
    terminals[-1] = True
    actions = np.random.default_rng(1).uniform(-1, 1, (frames, 21)).astype(np.float32)
    write_stored_npz(path, {"observations": ((frames, 64, 64, 3), np.uint8, frame_chunks()),
                            "actions": (actions.shape, np.float32, [actions]),
                            "terminals": (terminals.shape, bool, [terminals])})


def phase(kind: str, path: Path, steps: int) -> dict:
    """Runs in a fresh process: load, then train or embed; the peaks and the wall time."""
    sys.path.insert(0, str(ROOT))
    import torch

    from probe.analysis.embed import embed_segments
    from probe.config import defaults as config
    from probe.core.runtime import Runtime
    from probe.data import datasets
    from probe.data.segments import SegmentIndex
    from probe.training.loop import train
    from probe.training.runs import random_encoder

    torch.set_num_threads(1)
    sampler = PeakSampler()
    t0 = time.perf_counter()
    data = datasets.load_dataset(path, "visual-humanoidmaze")
    loaded = time.perf_counter() - t0
    cfg = dict(config.config_for("visual-humanoidmaze"), seed=0, dataset=NAME, dataset_sha256="0" * 64)
    if kind == "train":
        with tempfile.TemporaryDirectory() as out:
            train([dict(cfg, method="carl", steps=steps, eval_batches=0, checkpoint_interval=steps)],
                  [Path(out) / "carl"], data, None, Runtime(progress=False))
        work = f"{steps} CARL steps"
    else:
        model, _ = random_encoder(dict(cfg, obs_shape=[64, 64, 3]), 64 * 64 * 3, 21, 0)
        index = SegmentIndex(data, cfg["k"], cfg["stride"])
        emb = embed_segments(model, data, index, progress=False)
        work = f"{len(emb):,} segments embedded ({emb.nbytes / 2**20:.0f} MiB of float32)"
    peak = sampler.stop()
    return {"phase": kind, "work": work, "load_s": round(loaded, 2), "wall_s": round(time.perf_counter() - t0, 1),
            "frames_mapped": isinstance(data["observations"], np.memmap), **peak}


def main() -> None:
    """Write the dataset, run both phases in fresh processes, print the table."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--frames", type=int, default=1_000_000)
    p.add_argument("--steps", type=int, default=100)
    p.add_argument("--work", type=Path, default=None, help="where the dataset is written (default: a temp dir)")
    p.add_argument("--keep", action="store_true", help="keep the dataset")
    p.add_argument("--phase", default=None, help=argparse.SUPPRESS)
    p.add_argument("--path", type=Path, default=None, help=argparse.SUPPRESS)
    args = p.parse_args()
    if args.phase:
        print(json.dumps(phase(args.phase, args.path, args.steps)))
        return
    work = args.work or Path(tempfile.mkdtemp(prefix="visual-memory-"))
    path = work / f"{NAME}.npz"
    t0 = time.perf_counter()
    if not path.exists():
        write_dataset(path, args.frames)
    print(f"dataset: {path} ({path.stat().st_size / 1e9:.2f} GB, {args.frames:,} frames), written in "
          f"{time.perf_counter() - t0:.0f} s", flush=True)
    rows = []
    for kind in ("train", "embed"):
        load = os.getloadavg()[0]
        out = subprocess.run([sys.executable, __file__, "--phase", kind, "--path", str(path), "--steps",
                              str(args.steps)], capture_output=True, text=True,
                             env=dict(os.environ, OMP_NUM_THREADS="1"))
        if out.returncode != 0:
            raise SystemExit(f"{kind} failed:\n{out.stderr[-3000:]}")
        row = json.loads(out.stdout.strip().splitlines()[-1])
        rows.append(f"| {kind} | {row['work']} | {row['frames_mapped']} | {row['VmRSS'] / 2**20:.2f} | "
                    f"{row['RssAnon'] / 2**20:.2f} | {row['RssFile'] / 2**20:.2f} | {row['load_s']} | {row['wall_s']} "
                    f"| {load:.1f} |")
        print(rows[-1], flush=True)
    print("\n| phase | work | frames memory-mapped | peak VmRSS GiB | peak RssAnon GiB | peak RssFile GiB | load s "
          "| wall s | load avg |\n|---|---|---|---|---|---|---|---|---|")
    print("\n".join(rows))
    if not args.keep:
        path.unlink()


if __name__ == "__main__":
    main()
