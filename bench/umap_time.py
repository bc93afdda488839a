"""Wall time of the UMAP fit that `probe umap` runs, at its default probe size.

    .venv/bin/python bench/umap_time.py [--per-direction 500] [--dim 100] [--repeats 3]

`probe umap` fits one 2-D UMAP (probe.analysis.umap.metrics.fit_umap: cosine, 15 neighbours, fixed
random_state, so single-threaded) per method and probe set, on 4 × ``--per-direction``
embeddings of dimension 100. The table gives the first fit in a fresh process (numba
compiles UMAP's kernels then) and the following fits, on four noisy direction clusters
plus the time of the cosine silhouette the command computes beside it.
"""

from __future__ import annotations

import argparse
import platform
import time

import numpy as np

from probe.analysis.umap.metrics import fit_umap, silhouette


def main() -> None:
    """Time the fits and print one table."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--per-direction", type=int, default=500)
    p.add_argument("--dim", type=int, default=100)
    p.add_argument("--repeats", type=int, default=3)
    args = p.parse_args()
    rng = np.random.default_rng(0)
    n = 4 * args.per_direction
    centres = rng.standard_normal((4, args.dim))
    labels = np.repeat(np.arange(4), args.per_direction)
    emb = (centres[labels] + 0.8 * rng.standard_normal((n, args.dim))).astype(np.float32)
    print(f"# {platform.machine()}, {n} points x {args.dim} dims (probe umap default: 4 directions x "
          f"{args.per_direction})")
    print(f"{'fit':<8} {'UMAP s':>7} {'silhouette s':>12}")
    for i in range(args.repeats + 1):
        t0 = time.perf_counter()
        fit_umap(emb, seed=i)
        t1 = time.perf_counter()
        silhouette(emb, labels, "cosine")
        t2 = time.perf_counter()
        print(f"{'first' if i == 0 else f'warm {i}':<8} {t1 - t0:7.2f} {t2 - t1:12.3f}", flush=True)


if __name__ == "__main__":
    main()
