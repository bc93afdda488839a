"""Cost of the ONNX route: 1M humanoid segments embedded through an exported φ vs probe's native torch path.

A CARL φ with humanoidmaze's architecture (69-d observations, 512x512x512 GELU MLP, rep_dim 100) at its seeded
initialisation is exported by probe's own exporter (``probe.analysis.encoders.export``), then the same 1M
(s, g) pairs (random float32, the cost does not depend on the values) are embedded in batches of 8,192 by
probe's native path (:func:`probe.analysis.embed.embed_pairs`, torch) and by the ONNX encoder (onnxruntime,
CPU). Prints one table: segments/s each way, the largest difference, torch's thread count.

    python bench/encoders_onnx.py [--segments 1000000]
"""

from __future__ import annotations

import argparse
import platform
import tempfile
import time
from pathlib import Path

import numpy as np
import torch


def main() -> None:
    """Time both routes and print the table."""
    from probe.analysis.embed import embed_pairs
    from probe.analysis.encoders.base import SEGMENT_BATCH
    from probe.analysis.encoders.export import _phi_module, _write
    from probe.analysis.encoders.load import load_encoder
    from probe.config import defaults as config
    from probe.training.runs import random_encoder

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--segments", type=int, default=1_000_000)
    args = parser.parse_args()
    cfg = dict(config.config_for("humanoidmaze"))
    model, cfg = random_encoder(cfg, 69, 21, 0)
    rng = np.random.default_rng(0)
    s = rng.normal(size=(args.segments, 69)).astype(np.float32)
    g = rng.normal(size=(args.segments, 69)).astype(np.float32)
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "phi.onnx"
        _write(_phi_module(model), "onnx", str(path), 69)
        encoder = load_encoder("onnx", path)
        t0 = time.perf_counter()
        native = embed_pairs(model, s, g, SEGMENT_BATCH)
        t_native = time.perf_counter() - t0
        t0 = time.perf_counter()
        onnx = encoder.embed(s, g, SEGMENT_BATCH)
        t_onnx = time.perf_counter() - t0
    print(f"machine: {platform.processor() or platform.machine()}, torch threads {torch.get_num_threads()}, "
          f"{args.segments:,} segments, batch {SEGMENT_BATCH}")
    print("route   seconds   segments/s")
    print(f"native  {t_native:7.1f}   {args.segments / t_native:10,.0f}")
    print(f"onnx    {t_onnx:7.1f}   {args.segments / t_onnx:10,.0f}")
    print(f"max |onnx - native| = {float(np.abs(onnx - native).max()):.3g}")


if __name__ == "__main__":
    main()
