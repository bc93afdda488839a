"""``probe train``: train a hierarchical agent (HIQL, HGCBC, their CARL variants, HIQL + an ablation)."""

from __future__ import annotations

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
from probe.core.errors import ProbeError
from probe.core.runtime import Runtime

# The library is imported inside the functions below, not here: probe --help imports every command module,
# and the library loads torch, scikit-learn, umap, rerun or MuJoCo.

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
    from probe.training.launch import AgentOptions, train_agents
    from probe.training.runs import final_losses

    if args.vectorize and not args.seeds:
        raise ProbeError("--vectorize trains several seeds as one model: give them with --seeds (e.g. --seeds 0-7)")
    options = AgentOptions(agent=args.agent, env=args.env, dataset=args.dataset,
                           seeds=tuple(args.seeds) if args.seeds else (args.seed,), steps=args.steps,
                           batch_size=args.batch_size, rep_dim=args.rep_dim, preset=args.preset,
                           vectorize=args.vectorize, out=args.out)
    result = train_agents(options, Runtime(args.device, args.compile, not args.no_progress))
    directories = [row["directory"] for row in result["rows"]]
    table = [{"agent": result["arm"], "seed": row["seed"], **final_losses(row["directory"]),
              "this_run_s": row["this_run_s"]} for row in result["rows"]]
    print("\nwrote:")
    for directory in directories:
        print(f"  {directory}/{{config.json, checkpoint.pt, metrics.jsonl}}")
    print(f"next: probe eval {directories[0]}\n")
    print_table(table, ["agent", "seed", "step", "train_loss", "val_loss", "wall_s", "this_run_s"],
                legend="step: the run's last logged step; train_loss, val_loss: the agent's loss there (value + "
                       "both actors; with CARL or an ablation (1 - λ) x that + λ x the φ objective); "
                       f"{RUN_SECONDS_LEGEND}")
    return 0
