"""Training throughput of the four objectives against this CPU's matmul roofline.

    .venv/bin/python bench/train_throughput.py [--batch-size 1024] [--steps 20] [--threads N]
        [--optimizers fused,foreach] [--compile]

Prints one table: per shape (pointmaze: obs 2, action 2, k 25; humanoid: obs 69,
action 21, k 100, stride 4), objective and precision (fp32, bf16 autocast), the time
per step, steps/s, achieved GFLOP/s (6 × B × Σ in·out over the linear layers, plus the
InfoNCE logits) and the fraction of the measured 1024×512×512 matmul roofline of the
same precision. Also the time to draw a batch from the segment sampler, as a fraction
of a step. The training step is probe.training.loop's (its optimiser and autocast); ``foreach``
is PyTorch's default Adam, for comparison; ``--compile`` wraps the loss in torch.compile.
"""

from __future__ import annotations

import argparse
import itertools
import platform
import time

import numpy as np
import torch

from models import TRAINED_METHODS, build_method
from probe.config import defaults as config
from probe.data.segments import SegmentBatcher, SegmentIndex
from probe.training.loop import autocast, make_optimizer

SHAPES = {
    "pointmaze": dict(obs=2, act=2, family="pointmaze"),
    "humanoid": dict(obs=69, act=21, family="humanoidmaze"),
}


def matmul_gflops(dtype: torch.dtype, reps: int = 50) -> float:
    """GFLOP/s of a 1024×512 @ 512×512 matmul in the given dtype."""
    a, b = torch.randn(1024, 512, dtype=dtype), torch.randn(512, 512, dtype=dtype)
    for _ in range(5):
        a @ b
    t0 = time.perf_counter()
    for _ in range(reps):
        a @ b
    return 2 * 1024 * 512 * 512 * reps / (time.perf_counter() - t0) / 1e9


def step_flops(model, batch_size: int) -> float:
    """FLOPs of one training step: forward + backward ≈ 3 × forward over linear layers."""
    macs = sum(m.in_features * m.out_features for m in model.modules() if isinstance(m, torch.nn.Linear))
    flops = 6 * batch_size * macs
    if model.contrastive:
        flops += 6 * batch_size * batch_size * model.phi.net[-1].out_features
    return float(flops)


def synthetic_dataset(obs: int, act: int, steps: int = 200_000, traj: int = 1000) -> dict:
    """Random arrays in OGBench's compact layout (trajectories of ``traj`` states)."""
    rng = np.random.default_rng(0)
    valids = np.ones(steps, np.float32)
    valids[traj - 1::traj] = 0
    return {"observations": rng.standard_normal((steps, obs), dtype=np.float32),
            "actions": rng.uniform(-1, 1, (steps, act)).astype(np.float32), "valids": valids}


def bench(shape: str, method: str, precision: str, batch_size: int, steps: int,
          optimizer: str = "fused", compiled: bool = False) -> dict:
    """Time ``steps`` training steps (after 3 warm-up steps) of one objective."""
    spec = SHAPES[shape]
    cfg = dict(config.config_for(spec["family"]), batch_size=batch_size, precision=precision)
    data = synthetic_dataset(spec["obs"], spec["act"])
    batcher = SegmentBatcher(data, SegmentIndex(data, cfg["k"], cfg["stride"]))
    torch.manual_seed(0)
    model = build_method(method, spec["obs"], spec["act"], cfg, window_len=batcher.index.window_len)
    opt = (make_optimizer(model.parameters(), cfg) if optimizer == "fused"
           else torch.optim.Adam(model.parameters(), lr=cfg["lr"], foreach=True))
    rng = np.random.default_rng(0)

    def loss_of(batch):
        with autocast(cfg):
            return model.loss(batch)[0]

    loss_fn = torch.compile(loss_of, dynamic=False) if compiled else loss_of
    sample_s = 0.0
    for i in range(steps + 3):
        if i == 3:
            t0, sample_s = time.perf_counter(), 0.0
        ts = time.perf_counter()
        batch = batcher.sample(rng, batch_size, single=model.single, interior=cfg["interior"])
        sample_s += time.perf_counter() - ts
        loss = loss_fn(batch)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
    per_step = (time.perf_counter() - t0) / steps
    return {"shape": shape, "method": method, "precision": precision, "optimizer": optimizer,
            "ms_per_step": per_step * 1e3,
            "steps_per_s": 1 / per_step, "gflops": step_flops(model, batch_size) / per_step / 1e9,
            "sample_frac": sample_s / steps / per_step}


def main() -> None:
    """Run every combination and print the table."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--batch-size", type=int, default=1024)
    p.add_argument("--steps", type=int, default=20)
    p.add_argument("--threads", type=int, default=torch.get_num_threads())
    p.add_argument("--shapes", default="pointmaze,humanoid")
    p.add_argument("--methods", default=",".join(TRAINED_METHODS))
    p.add_argument("--precisions", default="fp32,bf16")
    p.add_argument("--optimizers", default="fused", help="fused (probe's) and/or foreach (PyTorch's default Adam)")
    p.add_argument("--compile", action="store_true",
                   help="torch.compile the loss (one graph: the losses make no .item() call)")
    args = p.parse_args()
    torch.set_num_threads(args.threads)
    roof = {"fp32": matmul_gflops(torch.float32), "bf16": matmul_gflops(torch.bfloat16)}
    print(f"# {platform.processor() or platform.machine()}, torch {torch.__version__}, threads {args.threads}, "
          f"batch {args.batch_size}; roofline fp32 {roof['fp32']:.0f} GFLOP/s, bf16 {roof['bf16']:.0f} GFLOP/s")
    print(f"{'shape':<10} {'method':<19} {'prec':<5} {'adam':<7} {'ms/step':>8} {'steps/s':>8} "
          f"{'GFLOP/s':>8} {'roof':>5} {'sample':>6}")
    for shape, method, precision, optimizer in itertools.product(
            args.shapes.split(","), args.methods.split(","), args.precisions.split(","), args.optimizers.split(",")):
        r = bench(shape, method, precision, args.batch_size, args.steps, optimizer, args.compile)
        print(f"{shape:<10} {method:<19} {precision:<5} {optimizer:<7} {r['ms_per_step']:8.1f} {r['steps_per_s']:8.1f} "
              f"{r['gflops']:8.1f} {r['gflops'] / roof[precision]:5.2f} {r['sample_frac']:6.2f}", flush=True)

if __name__ == "__main__":
    main()
