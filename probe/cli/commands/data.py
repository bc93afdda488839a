"""``probe data generate|filter|info``: make OGBench-format datasets offline, filter one, describe any."""

from __future__ import annotations

import json
from pathlib import Path

from probe.cli.commands._common import int_at_least, positive_int, seed, writable_dir

# The library is imported inside the functions below, not here: probe --help imports every command module,
# and the library loads torch, scikit-learn, umap, rerun or MuJoCo.

percent = int_at_least(0, 100)
NAME = "data"
HELP = "generate OGBench-format datasets offline (pointmaze oracle, humanoid MPC) or describe one"


def configure(p) -> None:
    """Register ``data generate``, ``data filter`` and ``data info``."""
    sub = p.add_subparsers(dest="data_command", metavar="ACTION", required=True)
    g = sub.add_parser("generate", help="generate a dataset (train, -val and metadata files)")
    g.add_argument("name", help="dataset name or env short name, e.g. pointmaze-medium-navigate-v0 or pointmaze")
    g.add_argument("--episodes", type=positive_int, default=None,
                   help="train episodes (pointmaze default 1000; +10%% val; a visual dataset: the source's first N "
                        "trajectories)")
    g.add_argument("--transitions", type=positive_int, default=None, help="train transitions (humanoid generator)")
    g.add_argument("--episode-steps", type=positive_int, default=None,
                   help="steps per episode (default: the generator's)")
    g.add_argument("--workers", type=positive_int, default=None,
                   help="worker processes; the bytes do not depend on it (pointmaze default: the CPU cores, "
                        "humanoid default 1)")
    g.add_argument("--seed", type=seed, default=0, help="random seed")
    g.add_argument("--source", default=None, metavar="PATH",
                   help="the state dataset a visual dataset is rendered from, beside its -val.npz "
                        "(default: probe's shipped humanoid sample)")
    g.add_argument("--out", default=None, metavar="DIR", type=writable_dir,
                   help="output directory (default: $PROBE_DATA or ~/.cache/probe/data)")
    g.add_argument("--force", action="store_true",
                   help="allow a non-default generation (other --episodes, --transitions, --episode-steps or --seed) "
                        "under the default name in the default data directory, replacing the default dataset")
    g.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    f = sub.add_parser("filter",
                       help="the paper's coverage or imbalance copy of a maze dataset (left half of the maze), "
                            "or its first N trajectories")
    f.add_argument("name", nargs="?", default="pointmaze", help="dataset name or env short name (default: pointmaze)")
    f.add_argument("--dataset", default=None, metavar="PATH", help="filter this .npz instead of the named dataset")
    which = f.add_mutually_exclusive_group(required=True)
    which.add_argument("--imbalance", type=percent, metavar="P",
                       help="remove P %% of the k-step chunks that start in the left half of the maze and move down")
    which.add_argument("--coverage", type=percent, metavar="P",
                       help="keep P %% of the k-step chunks that start in the left half of the maze")
    which.add_argument("--trajectories", type=positive_int, metavar="N",
                       help="keep the first N trajectories, whole (a data-size curve; any env)")
    f.add_argument("--chunk", type=positive_int, default=None, help="chunk length (default: the family's k)")
    f.add_argument("--seed", type=seed, default=0, help="seed of the chunks removed")
    f.add_argument("--out", default=None, metavar="DIR", type=writable_dir,
                   help="output directory (default: $PROBE_DATA or ~/.cache/probe/data)")
    i = sub.add_parser("info", help="steps, trajectories, shapes, source and sha256 of a dataset")
    i.add_argument("name", help="dataset name, env short name, or a path to an .npz")
    i.add_argument("--env", default=None,
                   help="env family of a file with a name of its own, checked as training checks it "
                        "(default: pointmaze, training's default)")
    i.add_argument("--json", action="store_true", help="print JSON instead of text")


def run(args) -> int:
    """Dispatch to generate, filter or info."""
    from probe.data import datasets, generate

    if args.data_command == "generate":
        name = datasets.canonical_name(args.name)
        out = Path(args.out).expanduser() if args.out else datasets.data_dir()
        paths = generate.run_generator(name, out, seed=args.seed, episodes=args.episodes, transitions=args.transitions,
                                       episode_steps=args.episode_steps, workers=args.workers, source=args.source,
                                       progress=not args.no_progress, force=args.force)
        print("wrote:")
        for path in paths:
            print(f"  {path}")
        return 0
    if args.data_command == "filter":
        from probe.data.filters import filter_dataset, first_trajectories

        if args.trajectories is not None:
            result = first_trajectories(args.name, args.dataset, trajectories=args.trajectories, out=args.out)
            c = result["meta"]["counts"]
            line = (f"{result['name']}: the first {c['trajectories']} of {c['trajectories_in_source']} trajectories "
                    f"({c['rows_kept']} of {c['rows']} steps)")
        else:
            kind = "imbalance" if args.imbalance is not None else "coverage"
            result = filter_dataset(args.name, args.dataset, kind=kind, percent=getattr(args, kind), seed=args.seed,
                                    chunk=args.chunk, out=args.out)
            c = result["meta"]["counts"]
            line = (f"{result['name']}: {c['removed_chunks']} of {c['candidate_chunks']} candidate chunks removed "
                    f"({c['removed_rows']} of {c['rows']} steps, and {c['lone_rows_removed']} steps left alone "
                    f"between gaps), {c['trajectories']} trajectories left")
        print(line)
        print("wrote:")
        for path in result["paths"]:
            print(f"  {path}")
        return 0
    return _info(args)


def _info(args) -> int:
    from probe.data.info import dataset_info, info_lines  # the library (and numpy) load when the command runs

    info = dataset_info(args.name, args.env)
    print(json.dumps(info, indent=2) if args.json else "\n".join(info_lines(info)))
    return 0
