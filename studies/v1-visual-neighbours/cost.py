"""V1's cost measurement (preregistration.md, "Budget"): CPU seconds per training step of visual CARL and
Multi-Action IDM at batch 256 (fp32 and bf16, one torch thread), and per embedded segment, on synthetic uint8
frames [N, 64, 64, 3]. No trial of V1 runs here: the frames are random bytes, not the study's dataset.

    nice -n 10 /work/main/.venv/bin/python studies/v1-visual-neighbours/cost.py [--steps 40] [--pairs 4096]
        [--only embed|train|state] [--methods carl,multi-action-idm] [--precisions fp32,bf16]

Per setting: train() to ``WARM`` steps, then to ``WARM + steps`` in a fresh run directory; the per-step cost is
the difference of the two calls' CPU time (process time, so another process on the same core does not count)
divided by ``steps``; wall time beside it, and the 1-minute load average before and after (the machine is shared).
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from probe.config import defaults as config
from probe.core.runtime import Runtime
from probe.training.loop import train

WARM = 3
QUIET = Runtime(progress=False)


def frames_data(n_traj: int = 2, length: int = 1001, action_dim: int = 21, seed: int = 0) -> dict:
    """Random uint8 frames in trajectories of the humanoid sample's length, with humanoid-sized actions."""
    rng = np.random.default_rng(seed)
    n = n_traj * length
    valids = np.ones(n, np.float32)
    valids[length - 1::length] = 0.0
    return {"observations": rng.integers(0, 256, (n, 64, 64, 3), dtype=np.uint8),
            "actions": rng.uniform(-1, 1, (n, action_dim)).astype(np.float32),
            "terminals": (1.0 - valids).astype(np.float32), "valids": valids}


def cfg_for(method: str, steps: int, precision: str) -> dict:
    """visual-humanoidmaze's config (impala_small, batch 256, k 100, stride 4, τ 0.1) for a timing run."""
    cfg = config.config_for("visual-humanoidmaze")
    cfg.update(method=method, steps=steps, seed=0, precision=precision, eval_interval=10 ** 6,
               checkpoint_interval=10 ** 6, dataset="synthetic-frames", dataset_sha256="0" * 64)
    return cfg


def timed(fn) -> tuple[float, float]:
    """(CPU seconds, wall seconds) of fn()."""
    c, w = time.process_time(), time.perf_counter()
    fn()
    return time.process_time() - c, time.perf_counter() - w


def step_cost(method: str, precision: str, steps: int, data: dict) -> dict:
    """CPU and wall seconds per training step (the difference of a WARM-step and a WARM+steps run)."""
    load0 = os.getloadavg()[0]
    with tempfile.TemporaryDirectory() as tmp:
        short = timed(lambda: train([cfg_for(method, WARM, precision)], [Path(tmp) / "a"], data, None, QUIET))
        long = timed(lambda: train([cfg_for(method, WARM + steps, precision)], [Path(tmp) / "b"], data, None, QUIET))
    return {"method": method, "precision": precision, "steps": steps,
            "cpu_s_per_step": round((long[0] - short[0]) / steps, 4),
            "wall_s_per_step": round((long[1] - short[1]) / steps, 4),
            "load1_before": round(load0, 2), "load1_after": round(os.getloadavg()[0], 2)}


def state_step_cost(steps: int) -> dict:
    """CPU seconds per training step of the state CARL of the secondary (humanoidmaze, the shipped sample)."""
    from probe.data import datasets

    data = datasets.load_dataset(Path(__file__).resolve().parents[2] / "probe" / "data" / "samples"
                                 / "humanoidmaze-medium-navigate-v0.npz")

    def cfg(n: int) -> dict:
        c = config.config_for("humanoidmaze")
        c.update(method="carl", steps=n, seed=0, eval_interval=10 ** 6, checkpoint_interval=10 ** 6,
                 dataset="state-sample", dataset_sha256="0" * 64)
        return c

    load0 = os.getloadavg()[0]
    with tempfile.TemporaryDirectory() as tmp:
        short = timed(lambda: train([cfg(WARM)], [Path(tmp) / "a"], data, None, QUIET))
        long = timed(lambda: train([cfg(WARM + steps)], [Path(tmp) / "b"], data, None, QUIET))
    return {"method": "carl (state humanoidmaze)", "precision": "fp32", "steps": steps,
            "cpu_s_per_step": round((long[0] - short[0]) / steps, 4),
            "wall_s_per_step": round((long[1] - short[1]) / steps, 4),
            "load1_before": round(load0, 2), "load1_after": round(os.getloadavg()[0], 2)}


def embed_cost(pairs: int, data: dict) -> dict:
    """CPU seconds per embedded segment of a visual CARL φ (an untrained one: the cost does not depend on the
    weights), over ``pairs`` segments."""
    from probe.analysis.embed import embed_segments
    from probe.data.segments import SegmentIndex
    from probe.training.runs import load_method

    load0 = os.getloadavg()[0]
    with tempfile.TemporaryDirectory() as tmp:
        train([cfg_for("carl", 1, "fp32")], [Path(tmp) / "r"], data, None, QUIET)
        model, cfg = load_method(Path(tmp) / "r")
        index = SegmentIndex(data, cfg["k"], cfg["stride"])
        index.starts = index.starts[:pairs]
        cpu, wall = timed(lambda: embed_segments(model, data, index, progress=False))
    return {"pairs": pairs, "cpu_s_per_pair": round(cpu / pairs, 6), "wall_s_per_pair": round(wall / pairs, 6),
            "load1_before": round(load0, 2), "load1_after": round(os.getloadavg()[0], 2)}


def main() -> None:
    """Print one JSON line per measurement."""
    p = argparse.ArgumentParser()
    p.add_argument("--steps", type=int, default=30)
    p.add_argument("--pairs", type=int, default=2048)
    p.add_argument("--only", default="", help="embed, train or state (default: all three)")
    p.add_argument("--methods", default="carl,multi-action-idm")
    p.add_argument("--precisions", default="fp32,bf16")
    a = p.parse_args()
    torch.set_num_threads(1)
    data = frames_data()
    print(json.dumps({"torch_threads": torch.get_num_threads(), "cpus": os.cpu_count(), "niceness": os.nice(0)}))
    if a.only in ("", "embed"):
        print(json.dumps(embed_cost(a.pairs, data)), flush=True)
    for method in a.methods.split(","):
        for precision in a.precisions.split(","):
            if a.only in ("", "train"):
                print(json.dumps(step_cost(method, precision, a.steps, data)), flush=True)
    if a.only in ("", "state"):
        print(json.dumps(state_step_cost(5 * a.steps)), flush=True)


if __name__ == "__main__":
    main()
