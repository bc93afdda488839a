"""Torch thread settings on a shared CPU: which default never collapses when the cores are busy.

    .venv/bin/python bench/threads.py [--kind hiql|carl] [--batch-size 256] [--steps 30]
        [--competitor none,one] [--candidates default,passive,free] [--threads 1,2]

Each cell runs in a fresh process (OpenMP reads its environment once, when torch loads):

- ``default``: torch's defaults (OpenMP's spin-then-sleep wait policy), T threads;
- ``passive``: ``OMP_WAIT_POLICY=PASSIVE`` (idle OpenMP threads sleep at once), T threads;
  the rule ``probe`` applies by default (probe.cli.main.apply_thread_rule);
- ``free``: ``OMP_WAIT_POLICY=PASSIVE`` and threads = the cores not busy at start
  (cores - round(1-minute load average), at least 1); the T column is ignored.

``--competitor one`` starts one competing training process first (the same step, torch's
defaults, all cores) and measures while it runs; ``none`` measures without it (idle rows
only mean "idle" when nothing else runs on the machine: the load average is printed with
every row). Prints one table of steps/s; nothing is written.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, ".."))


def worker(kind: str, batch_size: int, steps: int, threads: int, forever: bool) -> None:
    """Time ``steps`` training steps (after 3 warm-up steps) and print steps/s; or train until killed."""
    import torch

    sys.path.insert(0, HERE)
    from vectorize import build  # the same models and batches as bench/vectorize.py

    from probe.training.loop import make_optimizer

    if threads > 0:
        torch.set_num_threads(threads)
    models, sample, _, cfg = build(kind, [0], batch_size, "cpu")
    model, opt = models[0], make_optimizer(models[0].parameters(), cfg)

    def step(k):
        loss, _ = model.loss(sample(0, k))
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        if hasattr(model, "update_target"):
            model.update_target()

    for k in range(3):
        step(k)
    if forever:
        print("ready", flush=True)
        k = 0
        while True:
            step(k)
            k += 1
    t0 = time.perf_counter()
    for k in range(steps):
        step(k)
    print(f"{steps / (time.perf_counter() - t0):.3f} {torch.get_num_threads()}", flush=True)


def env_for(candidate: str) -> dict:
    """The environment of a measured process for one candidate setting."""
    env = {k: v for k, v in os.environ.items() if k not in ("OMP_WAIT_POLICY", "OMP_NUM_THREADS", "GOMP_SPINCOUNT")}
    if candidate in ("passive", "free"):
        env["OMP_WAIT_POLICY"] = "PASSIVE"
    return env


def free_threads() -> int:
    """Cores not busy now: cores - round(1-minute load average), at least 1."""
    cores = os.cpu_count() or 1
    return max(1, min(cores, cores - round(os.getloadavg()[0])))


def measure(kind: str, batch_size: int, steps: int, candidate: str, threads: int) -> tuple[float, int]:
    """(steps/s, threads used) of one candidate in a fresh process."""
    t = free_threads() if candidate == "free" else threads
    out = subprocess.run([sys.executable, __file__, "--worker", "--kind", kind, "--batch-size", str(batch_size),
                          "--steps", str(steps), "--worker-threads", str(t)], env=env_for(candidate),
                         capture_output=True, text=True, check=True)
    rate, used = out.stdout.split()[-2:]
    return float(rate), int(used)


def main() -> None:
    """Print the table."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--kind", default="hiql")
    p.add_argument("--batch-size", type=int, default=256)
    p.add_argument("--steps", type=int, default=30)
    p.add_argument("--threads", default="1,2")
    p.add_argument("--candidates", default="default,passive,free")
    p.add_argument("--competitor", default="one,none", help="one: with a competing training process; none: without")
    p.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    p.add_argument("--forever", action="store_true", help=argparse.SUPPRESS)
    p.add_argument("--worker-threads", type=int, default=0, help=argparse.SUPPRESS)
    args = p.parse_args()
    if args.worker:
        worker(args.kind, args.batch_size, args.steps, args.worker_threads, args.forever)
        return
    print(f"# {args.kind}, batch {args.batch_size}, {args.steps} timed steps, {os.cpu_count()} cores, "
          f"{time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}")
    print(f"{'competitor':<10} {'candidate':<8} {'threads':>7} {'steps/s':>8}  load before/after")
    for competitor in args.competitor.split(","):
        rival = None
        if competitor == "one":
            rival = subprocess.Popen([sys.executable, __file__, "--worker", "--forever", "--kind", args.kind,
                                      "--batch-size", str(args.batch_size)], env=env_for("default"),
                                     stdout=subprocess.PIPE, text=True)
            rival.stdout.readline()  # "ready": its warm-up is done
        try:
            for candidate in args.candidates.split(","):
                for threads in ([0] if candidate == "free" else [int(t) for t in args.threads.split(",")]):
                    before = f"{os.getloadavg()[0]:.2f}"
                    rate, used = measure(args.kind, args.batch_size, args.steps, candidate, threads)
                    print(f"{competitor:<10} {candidate:<8} {used:>7} {rate:>8.2f}  {before}/{os.getloadavg()[0]:.2f}",
                          flush=True)
        finally:
            if rival is not None:
                rival.kill()
                rival.wait()


if __name__ == "__main__":
    main()
