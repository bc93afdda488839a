"""Segment index + embedding of a 2M-step humanoid-shaped dataset: peak memory and speed,
the 500-bin neighbour search over all its segments, and the sha256 of its inputs file (the check the
embeddings route makes: the file is written again into a temporary directory, hashed and removed).

    .venv/bin/python bench/embed_memory.py [--steps 2000000] [--threads N]

Prints one table: dataset bytes, index bytes, peak RSS after each stage (against the
goal of dataset bytes + 2 GB), embedding segments/s and achieved GFLOP/s (2 × MACs of
φ per segment), and the search time for one reference and for 64 references at once.
Synthetic arrays (obs 69, action 21, trajectories of 1,001 states) stand in for the data.
"""

from __future__ import annotations

import argparse
import resource
import time

import numpy as np
import torch

from probe.analysis.embed import embed_segments
from probe.analysis.encoders.inputs import members_sha256, segment_members
from probe.analysis.neighbours.search import bin_search, normalise
from probe.config import defaults as config
from probe.data.segments import SegmentIndex
from probe.training.runs import random_encoder


def peak_rss_gb() -> float:
    """Peak resident set size of this process so far, GB."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024 / 1e9


def main() -> None:
    """Build, embed, search; print the table."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--steps", type=int, default=2_000_000)
    p.add_argument("--threads", type=int, default=torch.get_num_threads())
    p.add_argument("--bin", type=int, default=500)
    args = p.parse_args()
    torch.set_num_threads(args.threads)
    rows = []
    base = peak_rss_gb()
    rng = np.random.default_rng(0)
    n = args.steps
    valids = np.ones(n, np.float32)
    valids[1000::1001] = 0
    valids[-1] = 0
    data = {"observations": rng.standard_normal((n, 69), dtype=np.float32),
            "actions": rng.random((n, 21), dtype=np.float32) * 2 - 1, "valids": valids}
    data_bytes = sum(a.nbytes for a in data.values())
    rows.append(("dataset arrays", f"{data_bytes / 1e9:.2f} GB", f"peak RSS {peak_rss_gb():.2f} GB"))
    cfg = config.config_for("humanoidmaze")
    t0 = time.perf_counter()
    index = SegmentIndex(data, cfg["k"], cfg["stride"])
    index_bytes = index.starts.nbytes + index.end_of.nbytes + index._end_t.nbytes
    rows.append(("segment index", f"{index_bytes / 1e6:.0f} MB, {time.perf_counter() - t0:.2f} s",
                 f"peak RSS {peak_rss_gb():.2f} GB"))
    model, _ = random_encoder(cfg, 69, 21, seed=0)
    macs = sum(m.in_features * m.out_features for m in model.phi.modules() if isinstance(m, torch.nn.Linear))
    t0 = time.perf_counter()
    emb = embed_segments(model, data, index, progress=False)
    dt = time.perf_counter() - t0
    rows.append(("embed (fp32)",
                 f"{len(emb) / dt:,.0f} seg/s, {2 * macs * len(emb) / dt / 1e9:.0f} GFLOP/s, {dt:.0f} s",
                 f"peak RSS {peak_rss_gb():.2f} GB"))
    unit = normalise(emb, out=emb)  # in place: the search needs only the unit-length rows
    t0 = time.perf_counter()
    sims = unit @ unit[12345]
    bin_search(sims, 12345, args.bin, 30)
    one = time.perf_counter() - t0
    refs = rng.choice(len(unit), 64, replace=False)
    t0 = time.perf_counter()
    for c in range(0, len(refs), 16):  # 16 references per matmul: 2M x 16 floats at a time
        block = refs[c:c + 16]
        many = unit @ unit[block].T
        for j, r in enumerate(block):
            bin_search(many[:, j], int(r), args.bin, 30)
    rows.append(("search, bins of %d" % args.bin, f"1 ref {one * 1e3:.0f} ms; 64 refs {time.perf_counter() - t0:.2f} s",
                 f"peak RSS {peak_rss_gb():.2f} GB"))
    members = segment_members(data, index)
    temp_bytes = sum(int(np.prod(shape)) * dtype.itemsize for shape, dtype, _ in members.values())
    t0 = time.perf_counter()
    members_sha256(members)
    rows.append(("inputs-file sha256", f"{temp_bytes / 1e9:.2f} GB written to a temporary file, "
                 f"{time.perf_counter() - t0:.1f} s", f"peak RSS {peak_rss_gb():.2f} GB"))
    goal = data_bytes / 1e9 + 2
    print(f"# {n:,} steps, {len(index):,} segments, threads {args.threads}; goal: peak RSS <= {goal:.2f} GB "
          f"(dataset + 2 GB); interpreter + torch baseline {base:.2f} GB")
    for name, what, rss in rows:
        print(f"{name:<20} {what:<55} {rss}")


if __name__ == "__main__":
    main()
