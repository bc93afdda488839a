"""``probe umap``: the paper's cluster figure (Q3) as a PNG, a rerun recording and numbers.

Parses the options, calls :func:`probe.analysis.umap.run.run_umap` and prints what it wrote, the
metrics table and the mean ± sd rows with the paired intervals (``umap.png``, ``umap.rrd``,
``metrics.json`` in ``<out>/<dataset>/umap/`` or ``--dest``). A study's verdict is its reader's
(``studies/u1-umap-seeds/read.py``), not this command's.
"""

from __future__ import annotations

from probe.cli.commands._common import (
    add_data_options,
    add_run_options,
    capped,
    parse_list,
    print_table,
    seed,
    writable_dir,
)
from probe.cli.option_types import add_encoder_option, add_projector_option, encoders_of, name_list
from probe.core.runtime import Runtime

# The library is imported inside the functions below, not here: probe --help imports every command module,
# and the library loads torch, scikit-learn, umap, rerun or MuJoCo.

NAME = "umap"
HELP = ("UMAP of cardinal-direction probe pairs per method (pointmaze, antmaze, the visual mazes): umap.png, umap.rrd, "
        "metrics.json")


def configure(p) -> None:
    """Options of ``probe umap``."""
    add_data_options(p)
    p.add_argument("--methods", default=None, type=name_list("method"),
                   help="comma-separated methods (default: the four trained methods, any other method found "
                        "in the runs directory, and random)")
    add_encoder_option(p)
    p.add_argument("--probe", default=None, choices=["dataset", "fixed", "both"],
                   help="which probe set(s) (default: both; dataset on a visual maze, where no goal frame can be "
                        "constructed for the fixed probe)")
    p.add_argument("--per-direction", type=capped("per_direction"), default=500,
                   help="probe pairs per cardinal direction")
    p.add_argument("--seed", type=seed, default=0, help="seed of the probe sampling, UMAP and the random encoder")
    p.add_argument("--run-seed", type=seed, default=None,
                   help="one training seed of the runs to use (default: every seed found)")
    p.add_argument("--run-seeds", default=None, metavar="LIST",
                   help="training seeds to aggregate over, e.g. 0-2 or 0,3 (default: every seed found)")
    p.add_argument("--umap-seeds", type=capped("seeds"), default=1,
                   help="UMAP/k-means seeds per embedding, from --seed on (the U1 study uses 5)")
    p.add_argument("--reference", default=None, metavar="METHOD",
                   help="the method the paired differences start from (default: carl, else the first trained); "
                        "an arm found in the runs directory works too, e.g. carl-b1024")
    p.add_argument("--k", type=capped("k"), default=None,
                   help="probe horizon (default: the runs' k, which must agree)")
    p.add_argument("--dest", default=None, metavar="DIR", type=writable_dir,
                   help="output directory (default: <out>/<dataset>/umap)")
    add_projector_option(p)
    add_run_options(p)


def run(args) -> int:
    """Run the UMAP study; print the written paths and the metrics table."""
    from probe.analysis.umap.captions import COLUMNS_LEGEND
    from probe.analysis.umap.metrics import METRICS, SEPARATION_METRICS
    from probe.analysis.umap.options import UmapOptions
    from probe.analysis.umap.run import run_umap
    from probe.experiments.sweep_spec import parse_seeds

    options = UmapOptions(
        env=args.env, dataset=args.dataset, out=args.out,
        methods=parse_list(args.methods, "method") if args.methods else None, probe=args.probe,
        per_direction=args.per_direction, seed=args.seed, run_seed=args.run_seed,
        run_seeds=list(parse_seeds(args.run_seeds)) if args.run_seeds else None, umap_seeds=args.umap_seeds,
        reference=args.reference, k=args.k, dest=args.dest, encoders=encoders_of(args), projector=args.projector)
    out = run_umap(options, Runtime(args.device, progress=not args.no_progress), log=print)
    print("\nwrote:")
    for path in out["paths"].values():
        print(f"  {path}")
    print()
    print("the drawn cell (each method's lowest training seed, the first UMAP seed):")
    print_table(out["rows"], ["method", "probe", "step", *METRICS, *SEPARATION_METRICS],
                legend=f"step: the run's training step; {COLUMNS_LEGEND}")
    print("\nmean ± sd over training seeds (UMAP seeds averaged within each):")
    rows = out["summary_rows"]
    paired = list(rows[0])[-1] if rows else "the last column"  # summary_rows puts the paired difference last
    print_table(rows, list(rows[0]) if rows else [],
                legend=f"seeds: training seeds; each metric as in the table above, mean ± sd over them; {paired}: "
                       "the reference minus the row's method, paired over training seeds, mean [95 % t interval]")
    return 0
