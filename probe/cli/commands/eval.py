"""``probe eval``: evaluate a ``probe train`` run in its real OGBench env; writes ``eval.json``
(with ``--record`` also ``eval_trajectories.npz`` and the rerun recording ``eval.rrd``, with
``--video N`` an mp4 of the first N episodes)."""

from __future__ import annotations

from pathlib import Path

from probe.cli.commands._common import capped, int_list, nonneg_int, positive_int, print_table, seed, writable_dir
from probe.core.errors import ProbeError
from probe.core.runtime import Runtime

# The library is imported inside the functions below, not here: probe --help imports every command module,
# and the library loads torch, scikit-learn, umap, rerun or MuJoCo.

NAME = "eval"
HELP = "evaluate a trained agent on its env's five evaluation tasks (success per task and overall)"


RECORD_HELP = ("also write eval_trajectories.npz (every episode's states and proposed subgoal representations) and "
               "eval.rrd (a rerun recording of the episodes on the maze with their decoded subgoals)")

def configure(p) -> None:
    """Options of eval."""
    p.add_argument("run_dir", metavar="RUN_DIR", type=writable_dir, help="a run directory written by `probe train`")
    p.add_argument("--episodes", type=positive_int, default=20, help="episodes per task (paper: 20)")
    p.add_argument("--tasks", default=None, type=int_list,
                   help="comma-separated task ids (default: all of the env's tasks)")
    p.add_argument("--seed", type=seed, default=0, help="seed of the episodes' initial states")
    p.add_argument("--temperature", type=capped("actor_temperature"), default=0.0,
                   help="std of both actors' Gaussians (0: their means, OGBench's evaluation default)")
    p.add_argument("--record", action="store_true", help=RECORD_HELP)
    p.add_argument("--decode-every", type=positive_int, default=None, metavar="N",
                   help="with --record: decode the proposed subgoal every N steps (default 25)")
    p.add_argument("--decode-candidates", type=positive_int, default=None, metavar="M",
                   help="with --record: candidate waypoints sampled from the run's dataset to decode subgoals among "
                        "(default 2000)")
    p.add_argument("--video", type=nonneg_int, default=0, metavar="N",
                   help="also write eval_video.mp4 of the first N episodes (offscreen, top-down; default 0: none)")
    p.add_argument("--video-every", type=positive_int, default=None, metavar="K",
                   help="with --video: a frame every K steps (default 4)")
    p.add_argument("--max-steps", type=positive_int, default=None, metavar="N",
                   help="end each episode after N steps (default: the env's time limit; a visual step renders a "
                        "frame, 30-150 ms on a CPU)")
    p.add_argument("--no-progress", action="store_true", help="hide progress bars")


def run(args) -> int:
    """Evaluate, write eval.json, print the table."""
    from probe.evaluation.evaluate import EvalOptions, evaluate_run

    run_dir = Path(args.run_dir)
    if not run_dir.is_dir():
        raise ProbeError(f"no run directory {run_dir}")
    # --video, --video-every and the decoding options are checked by EvalOptions before any episode runs
    options = EvalOptions(episodes=args.episodes, tasks=args.tasks, seed=args.seed, temperature=args.temperature,
                          record=args.record, decode_every=args.decode_every, decode_candidates=args.decode_candidates,
                          video=args.video, video_every=args.video_every, max_steps=args.max_steps)
    result = evaluate_run(run_dir, options, Runtime(progress=not args.no_progress))
    written = [run_dir / "eval.json"]
    if args.record:
        written += [run_dir / "eval_trajectories.npz", run_dir / "eval.rrd"]
    if args.video:
        written.append(run_dir / "eval_video.mp4")
    print("\nwrote:")
    print("".join(f"  {p}\n" for p in written))
    if "recording" in result:
        r = result["recording"]
        print(f"subgoals decoded at {r['decoded_steps']} steps among {r['candidates']} candidates in {r['decode_s']} s")
    if "video" in result:
        v = result["video"]
        n = len(v["episode_frames"])
        print(f"video: {v['frames']} frames of {n} episode{'s' if n != 1 else ''} rendered in {v['render_s']} s")
    rows = [dict(r, agent=result["agent"], step=result["step"]) for r in result["tasks"]]
    rows.append({"agent": result["agent"], "step": result["step"], "task_id": "all", "task_name": "overall",
                 "episodes": result["episodes_per_task"] * len(result["tasks"]), "success": result["overall_success"]})
    print_table(rows, ["agent", "step", "task_id", "task_name", "episodes", "success", "mean_length"],
                legend="step: the checkpoint's training step; episodes: episodes run on the task; success: the "
                       "share of them that reached the goal (overall: the mean over tasks); mean_length: their "
                       "mean steps, successes and timeouts together")
    return 0
