"""N1 training driver (studies/n1-neighbours.md): one method and seed on probe's shipped humanoid
sample, trained to the budget in stages with a copy of the run directory after each stage, so
that the validation-best step's checkpoint exists without a retrain (a resumed run is
bit-identical to an uninterrupted one at the same thread count).

    nice -n 10 .venv/bin/python studies/n1-neighbours/train.py --seed 0 [--method M] [--drop-xy]
        [--dataset PATH --name N] [--out runs/n1]

writes ``<out>/<name>/budget/...`` (the run, resumed stage by stage) and
``<out>/<name>/step<S>/<dataset>/<method>/seed<S>`` (copies), ``name`` = the method, plus
``-drop-xy``, unless ``--name`` says otherwise (the data-size runs: ``--dataset`` a
``probe data filter humanoidmaze --trajectories N`` copy, ``--name carl-first<N>``).
The config is train-ablations' (probe.training.run_config.build_run_config: the family's CPU
config plus the dataset's identity and the seed), with ``drop_xy`` set when asked (as `probe
train-ablations --drop-xy` sets it).
"""

from __future__ import annotations

import argparse
import shutil
import time
from pathlib import Path

import torch


def main() -> None:
    """Train in stages and copy the run directory after each."""
    from probe.core.runtime import Runtime
    from probe.data import datasets
    from probe.training.loop import train
    from probe.training.run_config import build_run_config, resolve_run_dataset
    from probe.training.runs import run_dir

    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--seed", type=int, required=True)
    p.add_argument("--method", default="carl")
    p.add_argument("--drop-xy", action="store_true")
    p.add_argument("--stages", default="250,500,750,1000,1250,1500,2000,2500,3000")
    p.add_argument("--dataset", default=None, metavar="PATH", help="train on this file (default: the shipped sample)")
    p.add_argument("--name", default=None, help="the run's folder under --out (default: the method [+ -drop-xy])")
    p.add_argument("--out", default="runs/n1")
    args = p.parse_args()
    torch.set_num_threads(1)
    ref, family_name = resolve_run_dataset("humanoidmaze", args.dataset, progress=False)
    train_data = datasets.load_dataset(ref.train_path)
    val = datasets.load_dataset(ref.val_path)
    base = build_run_config(args.method, ref, family_name, seed=args.seed)
    if args.drop_xy:  # set only when asked, as train-ablations does, so earlier runs still resume
        base = base.replace(drop_xy=True)
    name = args.name or args.method + ("-drop-xy" if args.drop_xy else "")
    root = Path(args.out) / name
    run = run_dir(root / "budget", ref.name, args.method, args.seed)
    t0 = time.perf_counter()
    for steps in (int(s) for s in args.stages.split(",")):
        row = train([dict(base, steps=steps, method=args.method)], [run], train_data, val, Runtime(progress=False))[0]
        copy = run_dir(root / f"step{steps}", ref.name, args.method, args.seed)
        shutil.copytree(run, copy, dirs_exist_ok=True, ignore=shutil.ignore_patterns(".lock", "embeddings.*"))
        print(f"{name} seed {args.seed}: step {steps} val {row.get('val_loss')} "
              f"({time.perf_counter() - t0:.0f} s)", flush=True)


if __name__ == "__main__":
    main()
