"""``probe sweep``: run every trial of a sweep spec on Ray (local by default, ``--address`` for a cluster)."""

from __future__ import annotations

from probe.cli.commands._common import device, positive_int, print_table, writable_dir

# The library is imported inside the functions below, not here: probe --help imports every command module,
# and the library loads torch, scikit-learn, umap, rerun or MuJoCo.

NAME = "sweep"
HELP = "run a grid of trials (agents or methods x seeds) from a TOML spec on Ray; resumable, skips finished trials"


def configure(p) -> None:
    """Options of ``probe sweep``."""
    p.add_argument("spec", metavar="SPEC.toml",
                   help="sweep spec (see studies/*/spec.toml and probe.experiments.sweep_spec)")
    p.add_argument("--address", default=None,
                   help="an existing Ray cluster to attach to ('auto' inside a job that ran `ray start`); "
                        "default: start a local Ray instance. A trial whose worker or node is lost is "
                        "resubmitted and resumes from its checkpoint")
    p.add_argument("--workers", type=positive_int, default=None,
                   help="local Ray CPUs = trials at once, one torch thread each (default: every core)")
    p.add_argument("--out", default=None, metavar="DIR", type=writable_dir,
                   help="runs directory (default: the spec's `out`)")
    p.add_argument("--device", default="auto", type=device, metavar="{auto,cpu,cuda}",
                   help="torch device of every trial: auto is cuda when CUDA is present, else cpu")
    p.add_argument("--vectorize", action="store_true",
                   help="train each arm's unfinished seeds as one batched model in one task (each seed still "
                        "writes its own run directory); pays off on a GPU, not on a 2-core CPU (bench/RESULTS.md)")
    p.add_argument("--arms", default=None, metavar="A,B",
                   help="run only these arms of the spec (comma-separated names); the others resume later")
    p.add_argument("--dry-run", action="store_true",
                   help="check the spec, the dataset and the committed results; list what would run; start nothing")
    p.add_argument("--no-progress", action="store_true", help="hide the progress line")


def run(args) -> int:
    """Run the sweep; print one row per trial and the failures."""
    from probe.experiments.sweep import run_sweep
    from probe.experiments.sweep_spec import load_spec

    arms = [a.strip() for a in args.arms.split(",") if a.strip()] if args.arms is not None else None
    spec = load_spec(args.spec, out=args.out, arms=arms)
    summary = run_sweep(spec, address=args.address, workers=args.workers, device=args.device,
                        progress=not args.no_progress, vectorize=args.vectorize, dry_run=args.dry_run)
    if args.dry_run:
        print(f"sweep {spec.name} (dry run): {summary['trials']} trials, {summary['skipped']} already finished, "
              f"{len(summary['to_run'])} to run" + (f": {', '.join(summary['to_run'])}" if summary["to_run"] else ""))
        return 0
    rows = [{"arm": r["arm"], "seed": r["seed"], "step": r["steps"], **r["final"], "train_wall_s": r["train_wall_s"]}
            for r in summary["records"]]
    print(f"\nsweep {spec.name}: {summary['done']}/{summary['trials']} trials done "
          f"({summary['skipped']} already finished, {summary['ran']} run now, {len(summary['failed'])} failed)")
    if rows:
        print_table(rows, list(dict.fromkeys(k for r in rows for k in r)),
                    legend="step: the trial's training steps; overall_success (agents): the share of evaluation "
                           "episodes reaching the goal at the final step; train_loss, val_loss: the losses there; "
                           "train_wall_s: the trial's training time over all its sessions")
    for label, error in summary["failed"].items():
        print(f"failed: {label}: {error}")
    print(f"next: probe report {spec.out / summary['dataset']}")
    return 1 if summary["failed"] else 0
