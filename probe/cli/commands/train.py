"""``probe train``: train a hierarchical agent (HIQL, HGCBC, their CARL variants, HIQL + an ablation)."""

from __future__ import annotations

import time
from pathlib import Path

from probe.cli.commands._common import (
    RUN_SECONDS_LEGEND,
    add_data_options,
    add_run_options,
    capped,
    print_table,
    seed,
    seed_list,
)
from probe.config import defaults as config

NAME = "train"
HELP = "train HIQL, HIQL+CARL, HGCBC, HGCBC+CARL or HIQL+<ablation> on one dataset (resumable)"


def configure(p) -> None:
    """Options of train."""
    add_data_options(p)
    p.add_argument("--agent", default="hiql", choices=config.AGENTS, help="agent to train")
    p.add_argument("--steps", type=capped("steps"), default=None, help="gradient steps (default: the preset's)")
    p.add_argument("--batch-size", type=capped("batch_size"), default=None, help="batch size (default: the preset's)")
    p.add_argument("--seed", type=seed, default=0, help="seed of the weights and the goal sampler")
    p.add_argument("--seeds", type=seed_list, default=None,
                   help="several seeds (comma-separated or ranges, 0-7) instead of --seed, trained one after another")
    p.add_argument("--vectorize", action="store_true",
                   help="with --seeds: train the seeds as one batched model (probe.training.seed_stack); "
                        "each seed still writes its own run directory")
    p.add_argument("--compile", action="store_true", help="run the training loss through torch.compile (opt-in)")
    p.add_argument("--rep-dim", type=capped("rep_dim"), default=None,
                   help="width of φ (default: 10 for hiql/hgcbc, 100 with CARL or an ablation); a non-default "
                        "width trains into <agent>-rep<N>/ (e.g. hiql --rep-dim 100, the paper's matched control)")
    p.add_argument("--preset", default="cpu", choices=config.PRESETS,
                   help=f"cpu: {config.AGENT_CPU_BUDGET['steps']} steps at batch "
                        f"{config.AGENT_CPU_BUDGET['batch_size']}; "
                        "paper: 1M steps at batch 1024")
    add_run_options(p)


def run(args) -> int:
    """Train one agent and seed (or --seeds); print the final losses."""
    from probe.core.errors import ProbeError
    from probe.data import datasets
    from probe.training.loop import train_agent, train_agent_seeds
    from probe.training.run_config import agent_arm, build_run_config, resolve_run_dataset
    from probe.training.runs import final_losses, run_dir

    seeds = list(dict.fromkeys(args.seeds)) if args.seeds else [args.seed]
    if args.vectorize and not args.seeds:
        raise ProbeError("--vectorize trains several seeds as one model: give them with --seeds (e.g. --seeds 0-7)")
    ref, name = resolve_run_dataset(args.env, args.dataset, progress=not args.no_progress)
    arm, overrides = agent_arm(args.agent, args.rep_dim, name, args.preset)
    overrides.update({k: v for k, v in (("steps", args.steps), ("batch_size", args.batch_size)) if v is not None})
    cfg = build_run_config("agent", args.agent, ref, name, seed=seeds[0], preset=args.preset, overrides=overrides)
    train_data = datasets.load_dataset(ref.train_path)
    val_data = datasets.load_dataset(ref.val_path) if ref.val_path else None
    print(f"dataset {ref.name} ({ref.source}): {len(train_data['observations'])} steps from {ref.train_path}")
    if val_data is None:
        print(f"warning: no validation file beside {ref.train_path}; no validation loss will be logged")
    directories = [run_dir(Path(args.out), ref.name, arm, s) for s in seeds]
    progress = not args.no_progress
    rows = []
    start = time.perf_counter()
    if args.vectorize and len(seeds) > 1:
        train_agent_seeds(args.agent, train_data, val_data, cfg, seeds, directories, progress=progress,
                          device=args.device, compile=args.compile)
    else:
        for s, directory in zip(seeds, directories):
            start = time.perf_counter()
            train_agent(args.agent, train_data, val_data, dict(cfg, seed=s), directory, progress=progress,
                        device=args.device, compile=args.compile)
            rows.append(round(time.perf_counter() - start, 1))
    elapsed = round(time.perf_counter() - start, 1)
    table = [{"agent": arm, "seed": s, **final_losses(d), "this_run_s": rows[i] if rows else elapsed}
             for i, (s, d) in enumerate(zip(seeds, directories))]
    print("\nwrote:")
    for directory in directories:
        print(f"  {directory}/{{config.json, checkpoint.pt, metrics.jsonl}}")
    print(f"next: probe eval {directories[0]}\n")
    print_table(table, ["agent", "seed", "step", "train_loss", "val_loss", "wall_s", "this_run_s"],
                legend="step: the run's last logged step; train_loss, val_loss: the agent's loss there (value + "
                       "both actors; with CARL or an ablation (1 - λ) x that + λ x the φ objective); "
                       f"{RUN_SECONDS_LEGEND}")
    return 0
