"""N seeds as one vectorised model (probe.training.seed_stack) against N separate processes.

    .venv/bin/python bench/vectorize.py [--kind carl|hiql+carl|hiql] [--ns 1,4,8] [--batch-size 256]
        [--steps 20] [--device cpu|cuda] [--threads N]

For each N: the seed-steps/s of one process training N seeds as one batched model (all
torch threads), and of N separate processes started together, each training one seed with
max(1, threads // N) torch threads (what train-ablations --jobs N does), summed over the
processes. The training step is probe's (fused Adam, the loss, the target update); the
batches come from the default pointmaze dataset (read only). Every process runs with
probe's thread rule (probe.cli.main.apply_thread_rule). Nothing is written. Prints the load
average before and after each row: the machine may be shared.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))
from probe.cli.main import apply_thread_rule  # noqa: E402

apply_thread_rule()  # probe's default (OMP_WAIT_POLICY=PASSIVE), before torch loads; the workers inherit it

import numpy as np  # noqa: E402
import torch  # noqa: E402


def build(kind: str, seeds: list[int], batch_size: int, device: str, data_path: str | None = None):
    """Models, their batch sampler, the target pairs and the config, for ``kind`` (a method or an agent).

    ``data_path``: an OGBench-format pointmaze file (default: probe's default pointmaze dataset).
    """
    from models import build_method
    from probe.config import defaults as config
    from probe.data import datasets
    from probe.data.goal_sampling import AgentBatcher, aux_stream
    from probe.data.segments import SegmentBatcher, SegmentIndex
    from probe.training.runs import build_agent_for

    ref = datasets.resolve_dataset("pointmaze", data_path)
    data = datasets.load_dataset(ref.train_path)
    obs, act = data["observations"].shape[1], data["actions"].shape[1]
    rngs = [np.random.default_rng(s) for s in seeds]
    if kind in ("carl", "single-action-carl", "multi-action-idm", "single-action-idm"):
        cfg = dict(config.config_for("pointmaze"), batch_size=batch_size)
        index = SegmentIndex(data, cfg["k"], cfg["stride"])
        batcher = SegmentBatcher(data, index, device)
        models = []
        for s in seeds:
            torch.manual_seed(s)
            models.append(build_method(kind, obs, act, cfg, window_len=index.window_len).to(device))
        single = models[0].single

        def sample(i, step):
            return batcher.sample(rngs[i], batch_size, single=single)
        pairs = []
    else:
        cfg = dict(config.agent_config(kind, "pointmaze-medium-navigate-v0"), batch_size=batch_size)
        models = [build_agent_for(dict(cfg, seed=s, obs_dim=obs, action_dim=act)).to(device) for s in seeds]
        aux = models[0].aux is not None
        batcher = AgentBatcher(data, cfg, device, with_segments=aux)

        def sample(i, step):
            return batcher.sample(rngs[i], batch_size, aux=aux, single=models[0].single,
                                  aux_rng=aux_stream(seeds[i], step) if aux else None)
        pairs = models[0].target_pairs()
    return models, sample, pairs, cfg


def time_vectorised(kind: str, n: int, batch_size: int, steps: int, device: str, precision: str = "fp32",
                    compiled: bool = False, data_path: str | None = None) -> float:
    """Seed-steps/s of N seeds as one batched model (N = 1: the plain step of probe.training.loop.fit).

    ``precision``: fp32 or bf16 (autocast); ``compiled``: the loss through torch.compile.
    """
    from probe.core.devices import prepare
    from probe.training.loop import autocast, make_optimizer
    from probe.training.seed_stack import SeedStack, stack_batches

    prepare(device)
    models, sample, pairs, cfg = build(kind, list(range(n)), batch_size, device, data_path)
    cfg = dict(cfg, precision=precision)
    amp = autocast(cfg, device)
    if n == 1:  # the plain single-model step, as probe.training.loop.fit runs it
        model, opt = models[0], make_optimizer(models[0].parameters(), cfg)
        loss_fn = torch.compile(model.loss, dynamic=False) if compiled else model.loss

        def step(k):
            with amp:
                loss, _ = loss_fn(sample(0, k))
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            if hasattr(model, "update_target"):
                model.update_target()
    else:
        stack = SeedStack(models, pairs)
        opt = make_optimizer(stack.parameters(), cfg)
        tau = float(cfg.get("tau_target", 0.0))
        loss_fn = torch.compile(stack.loss, dynamic=False) if compiled else stack.loss

        def step(k):
            with amp:
                losses, _ = loss_fn(stack_batches([sample(i, k) for i in range(n)]))
            opt.zero_grad(set_to_none=True)
            losses.sum().backward()
            opt.step()
            stack.update_target(tau)
    for k in range(3):
        step(k)
    if device == "cuda":
        torch.cuda.synchronize()
    t0 = time.perf_counter()
    for k in range(steps):
        step(k)
    if device == "cuda":
        torch.cuda.synchronize()
    return n * steps / (time.perf_counter() - t0)


def time_separate(kind: str, n: int, batch_size: int, steps: int, threads: int) -> float:
    """Summed seed-steps/s of N processes started together, one seed each."""
    per = max(1, threads // n)
    cmd = [sys.executable, __file__, "--worker", "--kind", kind, "--batch-size", str(batch_size),
           "--steps", str(steps), "--threads", str(per)]
    procs = [subprocess.Popen(cmd, stdout=subprocess.PIPE, text=True) for _ in range(n)]
    rates = [float(p.communicate()[0].strip().splitlines()[-1]) for p in procs]
    return sum(rates)


def load() -> str:
    """The 1-minute load average, as text."""
    return f"{os.getloadavg()[0]:.2f}"


def main() -> None:
    """Print the table."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--kind", default="carl")
    p.add_argument("--ns", default="1,4,8")
    p.add_argument("--batch-size", type=int, default=256)
    p.add_argument("--steps", type=int, default=20)
    p.add_argument("--device", default="cpu")
    p.add_argument("--threads", type=int, default=os.cpu_count() or 1)
    p.add_argument("--no-separate", action="store_true", help="only the vectorised rows (e.g. on a GPU)")
    p.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    args = p.parse_args()
    torch.set_num_threads(args.threads)
    if args.worker:
        print(time_vectorised(args.kind, 1, args.batch_size, args.steps, "cpu"), flush=True)
        return
    print(f"# {args.kind}, batch {args.batch_size}, {args.steps} timed steps, device {args.device}, "
          f"{args.threads} threads, torch {torch.__version__}, {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}")
    print(f"{'N':>3} {'vectorised seed-steps/s':>24} {'N processes seed-steps/s':>25} {'ratio':>6}  load before/after")
    for n in [int(x) for x in args.ns.split(",")]:
        before = load()
        vec = time_vectorised(args.kind, n, args.batch_size, args.steps, args.device)
        sep = None if args.no_separate or args.device != "cpu" else time_separate(
            args.kind, n, args.batch_size, args.steps, args.threads)
        ratio = f"{vec / sep:6.2f}" if sep else "     -"
        print(f"{n:>3} {vec:>24.2f} {sep if sep else float('nan'):>25.2f} {ratio}  {before}/{load()}", flush=True)


if __name__ == "__main__":
    main()
