"""Training speed of the hierarchical agents (probe train) on the real pointmaze dataset.

    OMP_NUM_THREADS=1 .venv/bin/python bench/agent_throughput.py [--agents hiql,hiql+carl] \
        [--batch-sizes 256,1024] [--steps 30] [--threads 1] [--device cpu]

For each agent and batch size: 3 warm-up steps, then ``--steps`` timed full training
steps (goal sampling, loss, backward, Adam, target update) with the paper's networks;
prints ms/step and steps/s, and the matmul roofline of this machine for reference.
"""

from __future__ import annotations

import argparse
import platform
import time

import numpy as np
import torch

from probe.config import defaults as config
from probe.data import datasets
from probe.data.goal_sampling import AgentBatcher
from probe.training.loop import make_optimizer
from probe.training.runs import build_agent_for


def make_step(batcher, rng, bs, agent, opt):
    """One full training step of ``agent`` on a batch of ``bs`` (sampled with ``rng``), as a function."""
    def step():
        batch = batcher.sample(rng, bs, aux=agent.aux is not None, single=agent.single)
        loss, _ = agent.loss(batch)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        agent.update_target()

    return step


def main() -> None:
    """Parse options, time every agent and batch size, print one table."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--agents", default=",".join(config.AGENTS))
    p.add_argument("--batch-sizes", default="256,1024")
    p.add_argument("--steps", type=int, default=30)
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--device", default="cpu")
    p.add_argument("--env", default="pointmaze")
    args = p.parse_args()
    torch.set_num_threads(args.threads)
    ref = datasets.resolve_dataset(args.env)
    data = datasets.load_dataset(ref.train_path)
    a, b = torch.randn(1024, 512), torch.randn(512, 512)
    t0 = time.perf_counter()
    for _ in range(20):
        a @ b
    gflops = 2 * 1024 * 512 * 512 * 20 / (time.perf_counter() - t0) / 1e9
    print(f"{platform.processor() or platform.machine()}, {args.threads} thread(s), device {args.device}, "
          f"1024x512x512 fp32 matmul {gflops:.0f} GFLOP/s, dataset {ref.name}")
    print(f"{'agent':26s} {'batch':>5s} {'ms/step':>8s} {'steps/s':>8s}")
    for name in args.agents.split(","):
        cfg = config.agent_config(name, ref.name)
        batcher = AgentBatcher(data, cfg, args.device, with_segments=cfg["aux"] is not None)
        torch.manual_seed(0)
        agent = build_agent_for(dict(cfg, obs_dim=data["observations"].shape[1],
                                     action_dim=data["actions"].shape[1])).to(args.device)
        opt = make_optimizer(agent.parameters(), cfg)
        rng = np.random.default_rng(0)
        for bs in [int(x) for x in args.batch_sizes.split(",")]:
            step = make_step(batcher, rng, bs, agent, opt)
            for _ in range(3):
                step()
            if args.device == "cuda":
                torch.cuda.synchronize()
            t0 = time.perf_counter()
            for _ in range(args.steps):
                step()
            if args.device == "cuda":
                torch.cuda.synchronize()
            dt = (time.perf_counter() - t0) / args.steps
            print(f"{name:26s} {bs:5d} {dt * 1e3:8.1f} {1 / dt:8.2f}", flush=True)


if __name__ == "__main__":
    main()
