"""``probe train-ablations``: train CARL and its three ablations on one dataset."""

from __future__ import annotations

import argparse
import os

from probe.cli.commands._common import (
    RUN_SECONDS_LEGEND,
    add_data_options,
    add_run_options,
    capped,
    parse_list,
    positive_int,
    print_table,
    seed_list,
)
from probe.cli.option_types import name_list
from probe.config import defaults as config
from probe.core.runtime import Runtime

# The library is imported inside the functions below, not here: probe --help imports every command module,
# and the library loads torch, scikit-learn, umap, rerun or MuJoCo.

NAME = "train-ablations"
HELP = "train CARL, Single-Action CARL, Multi-Action IDM and Single-Action IDM (resumable)"


class _RenamedTau(argparse.Action):
    """``--tau``, the InfoNCE temperature's former name: a one-line usage error (exit 2) naming ``--temperature``.

    Refused rather than kept as an alias: in OGBench ``tau`` is the target-update rate, so a
    flag ported from there would silently change the temperature.
    """

    def __call__(self, parser, namespace, values, option_string=None):
        """Refuse the option."""
        parser.error("--tau is now --temperature (the InfoNCE temperature); OGBench's tau is the target-update "
                     "rate, tau_target here, not an option of train-ablations")


def configure(p) -> None:
    """Options of train-ablations."""
    add_data_options(p)
    p.add_argument("--methods", default=None, type=name_list("method"),
                   help="comma-separated methods to train (default: the four trained methods: carl, "
                        "single-action-carl, multi-action-idm, single-action-idm)")
    p.add_argument("--steps", type=capped("steps"), default=None, help="gradient steps (default: the preset's)")
    p.add_argument("--batch-size", type=capped("batch_size"), default=None, help="batch size (default: the preset's)")
    p.add_argument("--seeds", default="0", type=seed_list, help="comma-separated seeds or ranges (0-7)")
    p.add_argument("--vectorize", action="store_true",
                   help="train each method's seeds as one batched model (probe.training.seed_stack); every seed still "
                        "writes its own run directory")
    p.add_argument("--compile", action="store_true", help="run the training loss through torch.compile (opt-in)")
    p.add_argument("--k", type=capped("k"), default=None, help="segment horizon k (default: the env family's)")
    p.add_argument("--temperature", type=capped("temperature"), default=None,
                   help="InfoNCE temperature τ (default: the env family's)")
    p.add_argument("--tau", nargs="?", action=_RenamedTau, help=argparse.SUPPRESS)
    p.add_argument("--surface", action="store_true", help="goal s_{t+k} only, instead of interior goals i ~ U{1..k}")
    p.add_argument("--drop-xy", action="store_true",
                   help="φ without the observation's global (x, y) (maze envs); trains into <method>-drop-xy/")
    p.add_argument("--preset", default="cpu", choices=config.PRESETS,
                   help="cpu: the measured CPU budget; paper: 1M steps at batch 1024")
    p.add_argument("--precision", default=None, choices=("fp32", "bf16"),
                   help="forward-pass precision (default: the config's; bf16 = autocast, fp32 weights)")
    p.add_argument("--jobs", type=positive_int, default=min(2, os.cpu_count() or 1),
                   help="runs trained at once (with --vectorize: methods), each in its own process with "
                        "cores/jobs torch threads")
    add_run_options(p)


def run(args) -> int:
    """Train every requested method and seed; print final losses."""
    from probe.training.launch import AblationOptions, loss_legend, train_ablations

    methods = () if args.methods is None else tuple(parse_list(args.methods, "method"))  # None: the four
    options = AblationOptions(
        env=args.env, dataset=args.dataset, methods=methods, seeds=tuple(args.seeds), steps=args.steps,
        batch_size=args.batch_size, k=args.k, temperature=args.temperature, precision=args.precision,
        surface=args.surface, drop_xy=args.drop_xy, preset=args.preset, jobs=args.jobs, vectorize=args.vectorize,
        out=args.out)
    result = train_ablations(options, Runtime(args.device, args.compile, not args.no_progress))
    rows, ref = result["rows"], result["ref"]
    print("\nwrote:")
    for row in rows:
        print(f"  {row.pop('directory')}/{{config.json, checkpoint.pt, metrics.jsonl}}")
    print()
    kinds = list(dict.fromkeys(r["loss_kind"] for r in rows))
    print_table(rows, ["method", "seed", "loss_kind", "step", "train_loss", "val_loss", "wall_s", "this_run_s"],
                legend=f"loss_kind: the method's training loss; step: its last logged step; train_loss, val_loss: "
                       f"the loss there, {loss_legend(kinds, result['base']['batch_size'])}; {RUN_SECONDS_LEGEND}")
    print(f"dataset {ref.name} ({ref.source}), {result['steps']} steps")
    return 0
