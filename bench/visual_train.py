"""Training steps per second of probe's visual models on the CPU: CARL, Multi-Action IDM and HIQL on 64×64 frames.

    .venv/bin/python bench/visual_train.py [--batches 64,256] [--precisions fp32,bf16] [--threads 1]
        [--models carl,multi-action-idm,hiql,hiql+carl] [--seconds 20] [--rounds 2]

Each cell is a fresh process at ``--threads`` torch threads: the model of the visual-humanoidmaze config (impala_small
trunks, k 100, stride 4; HIQL's five trunks as OGBench's visual HIQL) built as a run builds it
(:mod:`probe.training.trainables`), its batches drawn by the run's sampler from a synthetic uint8 frame dataset
(30,030 frames, the humanoid sample's size), and :class:`probe.training.steps.PlainStep` — the loop's own step,
bf16 as ``--precision bf16`` runs it — timed over ``--seconds`` after 3 warm-up steps, sampling included.
``--rounds`` alternate the cells' order; the table gives the median steps/s and frames/s (batch × steps/s),
with the 1-minute load average at each cell's start (the machine may be shared), the CPU and the date.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "bench"))


def frames_dataset(n: int = 30_030, episode: int = 1001, action_dim: int = 21) -> dict:
    """A compact dataset of random uint8 frames (OGBench's visual layout), trajectories of ``episode`` steps."""
    rng = np.random.default_rng(0)
    valids = np.ones(n, np.float32)
    valids[episode - 1::episode] = 0.0
    valids[-1] = 0.0
    return {"observations": rng.integers(0, 256, (n, 64, 64, 3), dtype=np.uint8),
            "actions": rng.uniform(-1, 1, (n, action_dim)).astype(np.float32),
            "terminals": (1.0 - valids).astype(np.float32), "valids": valids}


def cell(model_name: str, batch: int, precision: str, threads: int, seconds: float) -> dict:
    """Runs in a fresh process: steps/s of one (model, batch, precision) cell."""
    sys.path.insert(0, str(ROOT))
    import torch

    from probe.config import defaults as config
    from probe.data.observations import observation_sizes
    from probe.training.steps import PlainStep, autocast, make_optimizer
    from probe.training.trainables import trainable_for

    torch.set_num_threads(threads)
    data = frames_dataset()
    name = "visual-humanoidmaze-medium-navigate-v0"
    cfg = (config.agent_config(model_name, name) if model_name.startswith("hiql")
           else dict(config.config_for("visual-humanoidmaze"), method=model_name))
    cfg.update(batch_size=batch, precision=precision, seed=0, **observation_sizes(data["observations"].shape),
               action_dim=21)
    if "agent" in cfg:
        cfg["method"] = model_name
    trainable = trainable_for(cfg)
    torch.manual_seed(0)
    model = trainable.build(cfg)
    sample, _ = trainable.samplers(data, None, [cfg], [model], "cpu", None)
    step = PlainStep(model, autocast(cfg), trainable.after_step(model))
    step.start([make_optimizer(model.parameters(), cfg)])
    rng = np.random.default_rng(0)
    for s in range(3):
        step.step([sample(0, rng, s)])
    n, t0, c0 = 0, time.perf_counter(), time.process_time()
    while time.perf_counter() - t0 < seconds or n < 2:
        step.step([sample(0, rng, n)])
        n += 1
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    return {"steps_per_s": n / wall, "steps_per_cpu_s": n / cpu, "steps": n}


def main() -> None:
    """Run the cells in fresh processes, alternating their order per round, and print the table."""
    from peer_ogbench import cpu_line

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--batches", default="64,256")
    p.add_argument("--precisions", default="fp32,bf16")
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--models", default="carl,multi-action-idm,hiql,hiql+carl")
    p.add_argument("--seconds", type=float, default=20.0)
    p.add_argument("--rounds", type=int, default=2)
    p.add_argument("--cell", default=None, help=argparse.SUPPRESS)
    args = p.parse_args()
    if args.cell:
        model, batch, precision = args.cell.split(":")
        print(json.dumps(cell(model, int(batch), precision, args.threads, args.seconds)))
        return
    cells = [(m, int(b), pr) for m in args.models.split(",") for b in args.batches.split(",")
             for pr in args.precisions.split(",")]
    results: dict[tuple, list] = {c: [] for c in cells}
    loads: dict[tuple, list] = {c: [] for c in cells}
    env = dict(os.environ, OMP_NUM_THREADS=str(args.threads))
    for r in range(args.rounds):
        for c in (cells if r % 2 == 0 else cells[::-1]):
            loads[c].append(f"{os.getloadavg()[0]:.1f}")
            out = subprocess.run([sys.executable, __file__, "--cell", ":".join(map(str, c)), "--threads",
                                  str(args.threads), "--seconds", str(args.seconds)], capture_output=True, text=True,
                                 env=env)
            if out.returncode != 0:
                raise SystemExit(f"cell {c} failed:\n{out.stderr[-3000:]}")
            results[c].append(json.loads(out.stdout.strip().splitlines()[-1]))
            print(f"  round {r} {c}: {results[c][-1]['steps_per_s']:.3f} steps/s (load {loads[c][-1]})", flush=True)
    print(f"\n{cpu_line()}; torch threads {args.threads}; {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}\n")
    print("| model | batch | precision | steps/s (median) | frames/s | steps per CPU-second | load (1-min) per round |")
    print("|---|---|---|---|---|---|---|")
    for c in cells:
        rate = statistics.median(x["steps_per_s"] for x in results[c])
        cpu = statistics.median(x["steps_per_cpu_s"] for x in results[c])
        print(f"| {c[0]} | {c[1]} | {c[2]} | {rate:.3f} | {rate * c[1]:.0f} | {cpu:.3f} | {' '.join(loads[c])} |")


if __name__ == "__main__":
    main()
