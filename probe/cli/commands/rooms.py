"""``probe rooms``: the five-rooms skill-reuse experiment (paper §5.1, Q1), or its 20-room variant.

Parses the options, calls :func:`probe.analysis.rooms.study.run_rooms` and prints what it wrote and the
table: per arm the mean and 95 % t interval over seeds of the training-room and held-out
success, rooms solved, the oracle-subgoal test and the invariance probe; the floors; the paired
differences. Study R1's reading of them is its reader's (``studies/r1-rooms/read.py``).
"""

from __future__ import annotations

from probe.cli.commands._common import capped, device, parse_list, print_table, seed, writable_dir
from probe.config import defaults as config
from probe.core.errors import ProbeError
from probe.core.runtime import Runtime

# The library is imported inside the functions below, not here: probe --help imports every command module,
# and the library loads torch, scikit-learn, umap, rerun or MuJoCo.

NAME = "rooms"
HELP = "train HIQL and HIQL+CARL in the training rooms, evaluate zero-shot in every room; print rooms solved"


def configure(p) -> None:
    """Options of rooms."""
    p.add_argument("--rooms", type=int, default=5, choices=[5, 20],
                   help="5: train in room 0, test in rooms 1-4; 20: train in rooms 0-3, test in 4-19")
    p.add_argument("--agents", default="hiql,hiql+carl", help="comma-separated agents")
    p.add_argument("--steps", type=capped("steps"), default=None,
                   help=f"gradient steps (default {config.ROOMS['steps']})")
    p.add_argument("--batch-size", type=capped("batch_size"), default=None,
                   help=f"batch size (default {config.ROOMS['batch_size']})")
    p.add_argument("--seed", type=seed, default=None, help="one seed of data, weights and sampler (default 0)")
    p.add_argument("--seeds", default=None, metavar="LIST",
                   help="seeds to run and aggregate, e.g. 0-4 (the R1 study: at least 5)")
    p.add_argument("--actor-inputs", default="state", choices=["state", "phi", "both"],
                   help="state: the actors see [s; g] and [s; z] (the paper's Algorithm 2); phi: both actors see "
                        "the state only through φ (π^h(z | φ(s, g)), π^ℓ(a | z)); both: run and report the two")
    p.add_argument("--out", default="runs", metavar="DIR", type=writable_dir, help="runs directory")
    p.add_argument("--device", default="auto", type=device, metavar="{auto,cpu,cuda}",
                   help="torch device: auto is cuda when CUDA is present, else cpu")
    p.add_argument("--no-progress", action="store_true", help="hide progress bars")


def run(args) -> int:
    """Run every seed and arm; print the written paths and the table."""
    from probe.analysis.rooms.study import RoomsOptions, run_rooms
    from probe.envs.rooms import SOLVED_AT
    from probe.experiments.sweep_spec import parse_seeds

    if args.seed is not None and args.seeds:
        raise ProbeError("give --seed or --seeds, not both")
    seeds = list(parse_seeds(args.seeds)) if args.seeds else [args.seed if args.seed is not None else 0]
    options = RoomsOptions(rooms=args.rooms, agents=parse_list(args.agents, "agent"), seeds=seeds, steps=args.steps,
                           batch_size=args.batch_size, out=args.out, actor_inputs=args.actor_inputs)
    out = run_rooms(options, Runtime(args.device, progress=not args.no_progress), log=print)
    print("\nwrote:")
    for path in out["paths"]:
        print(f"  {path}")
    print(f"\nheld-out rooms, mean [95 % t interval] over {len(seeds)} seed(s):")
    rows = out["rows"]
    print_table(rows, list(dict.fromkeys(k for r in rows for k in r)),
                legend="seeds: seeds behind the interval; train_success / held_out_success: share of episodes "
                       "solved in the training / held-out rooms; held_out_solved: held-out rooms where at "
                       f"least {SOLVED_AT:.0%} of the tasks succeed; "
                       "oracle_subgoal_success: held-out success with the hand-computed subgoal fed through φ (the "
                       "low-level actor alone); invariance_cos: cosine of φ between the same local pair placed in "
                       "two rooms, chance_cos the same with unrelated pairs; floor rows: policies without "
                       "learning; A - B rows: the paired difference over seeds")
    return 0
