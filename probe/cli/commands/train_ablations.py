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
from probe.config import defaults as config
from probe.core.errors import ProbeError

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
    p.add_argument("--methods", default=None,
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


def resolve_methods(text: str | None) -> list[str]:
    """Validate a comma-separated method list against the trained methods (None: all of them)."""
    from models import TRAINED_METHODS  # torch: imported by a run, not by --help

    methods = list(TRAINED_METHODS) if text is None else parse_list(text, "method")
    unknown = [m for m in methods if m not in TRAINED_METHODS]
    if unknown:
        raise ProbeError(f"unknown method {unknown[0]!r}: choose from {', '.join(TRAINED_METHODS)}")
    return methods


def run(args) -> int:
    """Train every requested method and seed; print final losses."""
    from probe.data import datasets
    from probe.data.segments import SegmentIndex
    from probe.envs.ids import check_xy_family
    from probe.training.launch import loss_legend, train_methods
    from probe.training.run_config import build_run_config, resolve_run_dataset

    methods = list(dict.fromkeys(resolve_methods(args.methods)))  # carl,carl is one run
    seeds = list(dict.fromkeys(args.seeds))  # checked by seed_list; a repeated seed is one run
    ref, family_name = resolve_run_dataset(args.env, args.dataset, progress=not args.no_progress)
    train_data = datasets.load_dataset(ref.train_path)
    val_data = datasets.load_dataset(ref.val_path) if ref.val_path else None
    print(f"dataset {ref.name} ({ref.source}): {len(train_data['observations'])} steps from {ref.train_path}")
    if val_data is None:
        print(f"warning: no validation file beside {ref.train_path}; no validation loss will be logged")
    options = (("steps", args.steps), ("batch_size", args.batch_size), ("k", args.k),
               ("temperature", args.temperature), ("precision", args.precision))
    overrides = {key: value for key, value in options if value is not None}
    if args.surface:
        overrides["interior"] = False
    # One config per method differs only in the seed; the method itself is not a config key.
    base = build_run_config("method", methods[0], ref, family_name, seed=seeds[0], preset=args.preset,
                            overrides=overrides)
    arm = "{}"
    if args.drop_xy:  # set only when asked, so runs made before the key existed still resume
        check_xy_family(datasets.env_family(family_name))
        base["drop_xy"], arm = True, "{}-drop-xy"
    SegmentIndex(train_data, base["k"], base["stride"])  # a k longer than every trajectory fails here, not in a worker
    rows = train_methods(methods, seeds, base, train_data, val_data, args.out, ref.name, arm=arm, jobs=args.jobs,
                         vectorize=args.vectorize, device=args.device, compile=args.compile,
                         progress=not args.no_progress)
    print("\nwrote:")
    for row in rows:
        print(f"  {row.pop('directory')}/{{config.json, checkpoint.pt, metrics.jsonl}}")
    print()
    kinds = list(dict.fromkeys(r["loss_kind"] for r in rows))
    print_table(rows, ["method", "seed", "loss_kind", "step", "train_loss", "val_loss", "wall_s", "this_run_s"],
                legend=f"loss_kind: the method's training loss; step: its last logged step; train_loss, val_loss: "
                       f"the loss there, {loss_legend(kinds, base['batch_size'])}; {RUN_SECONDS_LEGEND}")
    print(f"dataset {ref.name} ({ref.source}), {len(train_data['observations'])} steps")
    return 0
