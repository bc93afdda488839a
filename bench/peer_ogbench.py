"""Peer benchmark: OGBench's own JAX HIQL against ``probe train --agent hiql``, same data, same sizes.

    .venv/bin/python bench/peer_ogbench.py OGBENCH_CHECKOUT [--venv DIR] [--rounds 2]
        [--batch-sizes 256,1024] [--threads 1,2] [--write-results]

OGBENCH_CHECKOUT is a source checkout of github.com/seohongpark/ogbench (its ``impls/`` is
not in the ogbench pip package). Nothing of it is copied here: the script imports
``impls/agents/hiql.py`` and ``impls/utils/datasets.py`` from the checkout, in a separate
virtual environment (``--venv``, default ~/.cache/probe/peer-ogbench-venv, outside the
repository) that it creates on first use with ``pip install jax flax optax distrax
ml-collections absl-py`` from the package index (a step the user runs by hand; probe
itself never downloads anything). wandb is neither installed nor imported.

Both sides train on the same arrays: the default generated pointmaze-medium dataset
(probe's cache, read only) in OGBench's compact layout (``valids``, doubled
``terminals``), written once to a temporary directory; both use OGBench's HIQL config
with probe's sizes for pointmaze (actor and value MLPs 512-512-512, rep_dim 10). For each
(threads, batch) cell, ``--rounds`` alternating A/B rounds: A = OGBench (after its jit
warm-up, ``--steps`` updates, host-blocked at the end), B = ``probe train --agent hiql``
(a real run into a temporary --out, as ``<this interpreter> -m probe`` with this checkout first on
PYTHONPATH; its rate from metrics.jsonl between the step-50 and step-100 rows, so start-up, the
first steps and the final validation are excluded). One
thread: both processes pinned to one core (sched_setaffinity), OMP_NUM_THREADS=1 and XLA's
single-threaded CPU flags; two threads: both cores, OMP_NUM_THREADS=2, XLA's defaults.
Prints the median steps/s per side and their ratio (probe / OGBench), with the load
average of every round and the CPU's model and flags (``lscpu``, the SIMD subset); with
--write-results, appends the table to bench/RESULTS.md.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
PEER_PACKAGES = ["jax", "flax", "optax", "distrax", "ml-collections", "absl-py", "numpy"]
DEFAULT_VENV = Path.home() / ".cache" / "probe" / "peer-ogbench-venv"
SIZES = {"actor_hidden": (512, 512, 512), "value_hidden": (512, 512, 512), "rep_dim": 10}
PROBE_WINDOW = (50, 100)  # probe's metrics rows (every 50 steps) whose wall clocks bound the timed steps
SIMD_FLAGS = re.compile(r"^(avx\S*|fma|f16c|amx\S*|sse4_2)$")  # the flags that pick GEMM kernels


def cpu_line() -> str:
    """``lscpu``'s model name, core count and SIMD flags (AVX*, AMX*, FMA, F16C, SSE4.2), as one line."""
    try:
        out = subprocess.run(["lscpu"], capture_output=True, text=True, check=True,
                             env=dict(os.environ, LC_ALL="C")).stdout
    except (OSError, subprocess.CalledProcessError):
        return f"CPU unknown (no lscpu), {os.cpu_count()} cores"
    fields = dict(line.split(":", 1) for line in out.splitlines() if ":" in line)
    get = {k.strip(): v.strip() for k, v in fields.items()}.get
    flags = [f for f in get("Flags", "").split() if SIMD_FLAGS.match(f)]
    family = f", family {get('CPU family')} model {get('Model')}" if get("CPU family") else ""
    return (f"CPU: {get('Model name', 'unknown')}{family}, {os.cpu_count()} cores; "
            f"flags: {' '.join(flags) or 'none of AVX/AMX/FMA'}")


def ensure_venv(venv: Path) -> Path:
    """The peer venv's python, creating the venv and installing the JAX stack on first use."""
    python = venv / "bin" / "python"
    if not python.exists():
        print(f"creating {venv} and installing {' '.join(PEER_PACKAGES)} (once)", flush=True)
        subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True)
        subprocess.run([str(python), "-m", "pip", "install", "-q", *PEER_PACKAGES], check=True)
    return python


def prepare_dataset(work: Path, env: str = "pointmaze") -> tuple[Path, Path]:
    """(a copy of the default dataset of ``env`` for probe, its compact arrays for OGBench), in ``work``.

    probe's cache is only read. probe loads its copy with its loader (OGBench's ``load_dataset(compact_dataset=True)``
    for states; for frames probe's own, which gives the same arrays with the frames memory-mapped); the arrays
    handed to OGBench's side are that loader's output, so both sides train on the same compact dataset.
    """
    import shutil

    import numpy as np

    sys.path.insert(0, str(ROOT))
    from probe.data import datasets

    ref = datasets.resolve_dataset(env)
    raw = work / ref.train_path.name
    shutil.copyfile(ref.train_path, raw)
    if ref.val_path:
        shutil.copyfile(ref.val_path, work / ref.val_path.name)
    data = datasets.load_dataset(ref.train_path, datasets.family_of(ref, env))
    compact = work / "ogbench-compact.npz"
    np.savez(compact, **{k: np.asarray(data[k]) for k in ("observations", "actions", "terminals", "valids")})
    return raw, compact


def thread_env(threads: int) -> dict:
    """The environment of a measured process at ``threads`` threads (both sides alike)."""
    env = dict(os.environ, OMP_NUM_THREADS=str(threads), WANDB_MODE="disabled")
    if threads == 1:
        env["XLA_FLAGS"] = "--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1"
    else:
        env.pop("XLA_FLAGS", None)
    return env


def pin(threads: int) -> None:
    """Restrict this process (and its children) to the first ``threads`` CPUs it may run on."""
    cpus = sorted(os.sched_getaffinity(0))
    os.sched_setaffinity(0, set(cpus[:max(1, threads)]))


# OGBench's visual-humanoidmaze HIQL row (impls/hyperparameters.sh): impala_small, discount 0.995, subgoal steps 100,
# low actor gradient into φ (batch 256 there; the batch is the table's).
VISUAL_CONFIG = {"encoder": "impala_small", "discount": 0.995, "subgoal_steps": 100, "low_actor_rep_grad": True}


def jax_worker(impls: str, data_path: str, batch_size: int, steps: int, threads: int, visual: bool = False) -> None:
    """Runs in the peer venv: OGBench's HIQL updates on the dataset; prints steps/s."""
    import numpy as np

    pin(threads)
    sys.path.insert(0, impls)
    import jax
    from agents.hiql import HIQLAgent, get_config
    from utils.datasets import Dataset, HGCDataset

    config = get_config()
    config.batch_size = batch_size
    config.actor_hidden_dims = SIZES["actor_hidden"]
    config.value_hidden_dims = SIZES["value_hidden"]
    config.rep_dim = SIZES["rep_dim"]
    for key, value in (VISUAL_CONFIG.items() if visual else ()):
        config[key] = value
    arrays = dict(np.load(data_path))
    dataset = HGCDataset(Dataset.create(**arrays), config)
    example = dataset.sample(1)
    agent = HIQLAgent.create(0, example["observations"], example["actions"], config)
    for _ in range(5):  # jit compilation and warm-up
        agent, _info = agent.update(dataset.sample(batch_size))
    jax.block_until_ready(agent)
    t0 = time.perf_counter()
    for _ in range(steps):
        agent, _info = agent.update(dataset.sample(batch_size))
    jax.block_until_ready(agent)
    print(f"{steps / (time.perf_counter() - t0):.4f}", flush=True)


def run_jax(python: Path, impls: Path, data: Path, batch_size: int, steps: int, threads: int,
            visual: bool = False) -> float:
    """Steps/s of one OGBench round."""
    out = subprocess.run([str(python), __file__, "--jax-worker", str(impls), "--data", str(data),
                          "--batch-size", str(batch_size), "--steps", str(steps), "--threads", str(threads),
                          *(["--env", "visual-humanoidmaze"] if visual else [])],
                         env=thread_env(threads), capture_output=True, text=True)
    if out.returncode != 0:
        raise SystemExit(f"OGBench round failed:\n{out.stderr[-3000:]}")
    return float(out.stdout.split()[-1])


def run_probe(data: Path, batch_size: int, threads: int) -> float:
    """Steps/s of one ``probe train --agent hiql`` round (steps 50..100 of a real run)."""
    with tempfile.TemporaryDirectory(prefix="peer-probe-") as out:
        cmd = [sys.executable, "-m", "probe", "train", "--agent", "hiql", "--dataset", str(data),
               "--steps", str(PROBE_WINDOW[1] + 1), "--batch-size", str(batch_size), "--device", "cpu",
               "--out", out, "--no-progress"]
        env = thread_env(threads)
        env["PYTHONPATH"] = os.pathsep.join([str(ROOT), *filter(None, [env.get("PYTHONPATH")])])
        proc = subprocess.run(cmd, env=env, capture_output=True, text=True, preexec_fn=lambda: pin(threads))
        if proc.returncode != 0:
            raise SystemExit(f"probe round failed:\n{proc.stderr[-3000:]}")
        metrics = next(Path(out).rglob("metrics.jsonl"))
        rows = {r["step"]: r for r in map(json.loads, metrics.read_text().splitlines())}
        a, b = rows[PROBE_WINDOW[0]], rows[PROBE_WINDOW[1]]
        return (PROBE_WINDOW[1] - PROBE_WINDOW[0]) / (b["wall_s"] - a["wall_s"])


def main() -> None:
    """Alternate the rounds and print (optionally record) the ratio table."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("checkout", nargs="?", help="path of an OGBench source checkout (with impls/)")
    p.add_argument("--venv", type=Path, default=DEFAULT_VENV, help="the peer virtual environment (created if missing)")
    p.add_argument("--rounds", type=int, default=2, help="alternating A/B rounds per cell")
    p.add_argument("--steps", type=int, default=50, help="timed OGBench updates per round (probe: steps 50..100)")
    p.add_argument("--batch-sizes", default="256,1024")
    p.add_argument("--threads", default="1,2")
    p.add_argument("--env", default="pointmaze", choices=("pointmaze", "visual-humanoidmaze"),
                   help="the dataset both sides train on: pointmaze (states) or visual-humanoidmaze (OGBench's "
                        "impala_small HIQL on probe's rendered frames: `probe data generate visual-humanoidmaze`)")
    p.add_argument("--write-results", action="store_true", help="append the table to bench/RESULTS.md")
    p.add_argument("--jax-worker", default=None, help=argparse.SUPPRESS)
    p.add_argument("--data", default=None, help=argparse.SUPPRESS)
    p.add_argument("--batch-size", type=int, default=256, help=argparse.SUPPRESS)
    args = p.parse_args()
    visual = args.env.startswith("visual-")
    if args.jax_worker:
        jax_worker(args.jax_worker, args.data, args.batch_size, args.steps, int(args.threads), visual)
        return
    if not args.checkout:
        p.error("the path of an OGBench source checkout is required")
    impls = Path(args.checkout).resolve() / "impls"
    if not (impls / "agents" / "hiql.py").exists():
        raise SystemExit(f"{args.checkout} is not an OGBench checkout: {impls / 'agents' / 'hiql.py'} is missing")
    python = ensure_venv(args.venv)
    versions = subprocess.run([str(python), "-c", "import jax, flax; print(jax.__version__, flax.__version__)"],
                              capture_output=True, text=True, check=True).stdout.split()
    what = ("visual-humanoidmaze-medium (probe's frames of its humanoid sample), impala_small trunks, discount 0.995, "
            "subgoal steps 100" if visual else "pointmaze-medium (probe's generated dataset)")
    lines = [f"OGBench HIQL (jax {versions[0]}, flax {versions[1]}) vs probe train --agent hiql, {what}, "
             f"MLPs 512x3, rep_dim 10, {os.cpu_count()} cores, "
             f"{time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}; medians of {args.rounds} alternating rounds", "",
             cpu_line(), "",
             "| threads | batch | OGBench steps/s | probe steps/s | probe / OGBench | load (1-min) per round |",
             "|---|---|---|---|---|---|"]
    print(lines[0], flush=True)
    with tempfile.TemporaryDirectory(prefix="peer-data-") as work:
        raw, compact = prepare_dataset(Path(work), args.env)
        for threads in [int(t) for t in args.threads.split(",")]:
            for batch in [int(b) for b in args.batch_sizes.split(",")]:
                jax_rates, probe_rates, loads = [], [], []
                for r in range(args.rounds):
                    order = (("jax", "probe") if r % 2 == 0 else ("probe", "jax"))
                    for side in order:
                        loads.append(f"{os.getloadavg()[0]:.1f}")
                        if side == "jax":
                            jax_rates.append(run_jax(python, impls, compact, batch, args.steps, threads, visual))
                        else:
                            probe_rates.append(run_probe(raw, batch, threads))
                        print(f"  threads {threads} batch {batch} round {r} {side}: "
                              f"{(jax_rates if side == 'jax' else probe_rates)[-1]:.2f} steps/s (load {loads[-1]})",
                              flush=True)
                j, q = statistics.median(jax_rates), statistics.median(probe_rates)
                lines.append(f"| {threads} | {batch} | {j:.2f} | {q:.2f} | {q / j:.2f} | {' '.join(loads)} |")
                print(lines[-1], flush=True)
    print("\n".join(lines))
    if args.write_results:
        results = HERE / "RESULTS.md"
        with results.open("a") as f:
            f.write("\n## Peer benchmark: OGBench JAX HIQL vs probe (bench/peer_ogbench.py)\n\n"
                    + "\n".join(lines) + "\n")
        print(f"appended to {results}")


if __name__ == "__main__":
    main()
