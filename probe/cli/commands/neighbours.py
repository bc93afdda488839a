"""``probe neighbours``: nearest-neighbour segments of a reference behaviour, per method, as
centred humanoid replays (rerun, viser, mp4) and label agreement (paper Q4);
:func:`probe.analysis.neighbours.find.find_neighbours`."""

from __future__ import annotations

from probe.analysis.neighbours.labels import LABELS
from probe.analysis.neighbours.search import DEFAULT_BIN, DEFAULT_REFERENCES, MIN_BINS_PER_TOP, PAPER_BIN
from probe.cli.commands._common import (
    add_data_options,
    add_run_options,
    bin_size,
    capped,
    parse_list,
    port,
    positive_float,
    print_table,
    seed,
    writable_dir,
)
from probe.cli.option_types import add_encoder_option, add_projector_option, encoders_of, state_run, state_runs_of
from probe.core.runtime import Runtime

# The library is imported inside the functions below, not here: probe --help imports every command module,
# and the library loads torch, scikit-learn, umap, rerun or MuJoCo.

NAME = "neighbours"
HELP = "nearest neighbours of a reference segment (backward-walk, stand-up, ... or index:T): replays + label agreement"
AGREEMENT_LEGEND = ("agreement: share of the --reference segment's top neighbours (leaked ones excluded) that carry "
                    "the label; mean, ci_low, ci_high: that share averaged over `references` references (one per "
                    "bin holding the label), with its 95 % bootstrap interval clustered by trajectory; excluded: "
                    "neighbours left out over all references (window overlapping the reference's, or from its "
                    "trajectory); base_rate: share of all segments carrying the label, what random picks give")
DIFFERENCE_LEGEND = ("difference: mean agreement of the first method minus the second over the same references, "
                     "ci_low, ci_high its 95 % interval; references, trajectories: what it was computed over")


def references_count(text: str) -> int | None:
    """``--references``: a count of at least 1, or ``all`` (None)."""
    return None if text == "all" else capped("references")(text)


def configure(p) -> None:
    """Options of neighbours."""
    add_data_options(p, default_env="humanoidmaze")
    p.add_argument("--reference", required=True, metavar="NAME|index:T",
                   help=f"a behaviour ({', '.join(LABELS)}): the segment that fits it best; or index:T, the "
                        "segment starting at dataset index T")
    p.add_argument("--methods", default="carl,random",
                   help="comma-separated methods: trained runs under --out (carl, single-action-carl, ...), random "
                        "(φ at initialisation) and oracle (hand-made features of the whole window: a ceiling)")
    add_encoder_option(p)
    p.add_argument("--top", type=capped("top"), default=30, help="neighbours kept across bins")
    p.add_argument("--bin", default=DEFAULT_BIN, type=bin_size, metavar="auto|N",
                   help=f"segments per bin. auto (the default): the largest bin (<= {PAPER_BIN}, >= k) leaving "
                        f"{MIN_BINS_PER_TOP} x top bins, which is {PAPER_BIN} on data of at least "
                        f"{PAPER_BIN} x {MIN_BINS_PER_TOP} x top segments; {PAPER_BIN}: the paper's setting, which "
                        "on smaller data pulls agreement towards the base rate")
    p.add_argument("--references", type=references_count, default=DEFAULT_REFERENCES, metavar="N|all",
                   help="label agreement over references: one per bin holding a segment of the label (its "
                        "best-fitting one), up to N bins evenly spaced, or all")
    p.add_argument("--seed", type=seed, default=0, help="seed of the trained runs to use, and of the random encoder")
    p.add_argument("--dest", default=None, metavar="DIR", type=writable_dir,
                   help="output directory (default: <out>/<dataset>/neighbours/<reference>, with -seed<S> for a "
                        "seed other than 0)")
    p.add_argument("--no-video", action="store_true", help="skip the mp4 render (an earlier run's mp4/png are removed)")
    p.add_argument("--fps", type=positive_float, default=None,
                   help="mp4 frame rate (default: real time, one frame per dataset step, 1/dt = 40 for humanoidmaze)")
    p.add_argument("--full-windows", action="store_true",
                   help="match only segments whose k-step window ends inside its trajectory (the paper embeds "
                        "'every k step segment'); by default every segment may match and shorter windows are "
                        "marked truncated")
    p.add_argument("--serve", type=port, default=None, metavar="PORT",
                   help="after writing, serve the scene live with viser on 127.0.0.1:PORT, with a GUI to pick the "
                        "method, the view and the neighbour (Ctrl-C stops)")
    p.add_argument("--state-run", action="append", default=None, metavar="[METHOD=]DIR", type=state_run,
                   help="a run trained on the state twin of a visual dataset (the same segments, e.g. "
                        "humanoidmaze-medium-navigate-v0 for visual-humanoidmaze-medium-navigate-v0), searched as "
                        "state-METHOD and paired with the visual METHOD (default carl): paired differences of "
                        "agreement, visual - state, over the same references; repeatable")
    p.add_argument("--state-dataset", default=None, metavar="PATH",
                   help="the state runs' dataset (default: the visual dataset's state twin, resolved as --env)")
    add_projector_option(p)
    add_run_options(p)


def run(args) -> int:
    """Embed, label, search, write replays and agreement; print the agreement table."""
    from probe.analysis.neighbours.find import find_neighbours
    from probe.analysis.neighbours.options import NeighbourOptions
    from probe.analysis.neighbours.report import difference_rows, result_notes
    from viz.serve import check_port_free

    if args.serve is not None:
        check_port_free(args.serve)
    options = NeighbourOptions(
        args.reference, env=args.env, dataset=args.dataset, methods=parse_list(args.methods, "method"), top=args.top,
        bin_option=args.bin, references=args.references, seed=args.seed, out=args.out, video=not args.no_video,
        full_windows_only=args.full_windows, fps=args.fps, dest=args.dest, encoders=encoders_of(args),
        projector=args.projector, state_runs=state_runs_of(args.state_run),
        state_dataset=args.state_dataset)
    r = find_neighbours(options, Runtime(args.device, progress=not args.no_progress), log=print)
    print("\nwrote:")
    for v in list(r["written"].values()) + [{"path": str(r["json"])}]:
        print(f"  {v['path']}")
    print()
    if r["table"]:
        print_table(r["table"], list(r["table"][0].keys()), legend=AGREEMENT_LEGEND)
        rows = difference_rows(r["comparisons"])
        if rows:
            print("\npaired differences of agreement (leaked neighbours excluded; 95 % bootstrap over trajectories):")
            print_table(rows, list(rows[0].keys()), legend=DIFFERENCE_LEGEND)
    else:
        print(f"the reference carries no label: no agreement to report (labels: {r['report']['labels']['counts']})")
    for line in result_notes(r["report"], agreement=bool(r["table"])):
        print(line)
    if args.serve is not None:
        from probe.analysis.neighbours.replay import serve_groups

        print()
        serve_groups(r["groups"], r["env_name"], port=args.serve, log=print)
    return 0
