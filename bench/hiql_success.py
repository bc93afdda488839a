"""HIQL vs HIQL+CARL success on pointmaze-medium at a CPU budget, over seeds (issue 7, item 7).

    .venv/bin/python bench/hiql_success.py --steps 10000 --batch-size 256 --seeds 0,1,2 \
        [--agents hiql,hiql+carl] [--episodes 20] [--jobs 2] [--out /work/hiql_runs]

For every agent and seed: ``probe train`` (resumable: rerunning continues where a run
stopped) and then ``probe eval`` with the paper's 20 episodes per task, kept as
``eval_step<N>.json`` beside the run and skipped when that file exists, so rerunning with
a larger ``--steps`` continues the same runs and adds a budget. ``--jobs`` runs that many agent/seed
pairs at once, each in its own process with one torch thread. Prints one table: success
per seed, mean and a 95 % t-interval over seeds (the paper reports mean ± std over 8
seeds: HIQL 79 ± 4.3, HIQL+CARL 84.4 ± 3.1 at 1M steps, batch 1024), wall time and
steps/s of each run.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
PROBE = [sys.executable, "-m", "probe"]
DATASET = "pointmaze-medium-navigate-v0"
PAPER = {"hiql": "79 ± 4.3", "hiql+carl": "84.4 ± 3.1"}
# two-sided 95 % Student t quantiles by degrees of freedom
T95 = {1: 12.706, 2: 4.303, 3: 3.182, 4: 2.776, 5: 2.571, 6: 2.447, 7: 2.365}


def run_one(agent: str, seed: int, args) -> dict:
    """Train (or resume) and evaluate one agent/seed; returns its eval.json plus training facts."""
    run = Path(args.out) / DATASET / agent / f"seed{seed}"
    env = dict(os.environ, OMP_NUM_THREADS="1", MUJOCO_GL="egl")
    with open(Path(args.out) / f"{agent}_seed{seed}.log", "a") as log:
        subprocess.run(PROBE + ["train", "--agent", agent, "--env", "pointmaze", "--seed", str(seed), "--steps",
                                str(args.steps), "--batch-size", str(args.batch_size), "--out", str(args.out),
                                "--no-progress"], check=True, env=env, cwd=ROOT, stdout=log, stderr=subprocess.STDOUT)
        kept = run / f"eval_step{args.steps}.json"
        done = json.loads(kept.read_text()) if kept.exists() else None
        if not done or done.get("step") != args.steps or done.get("episodes_per_task") != args.episodes:
            subprocess.run(PROBE + ["eval", str(run), "--episodes", str(args.episodes), "--no-progress"], check=True,
                           env=env, cwd=ROOT, stdout=log, stderr=subprocess.STDOUT)
            done = json.loads((run / "eval.json").read_text())
            kept.write_text(json.dumps(done, indent=1))
    rows = [json.loads(line) for line in (run / "metrics.jsonl").read_text().splitlines()]
    at = next(r for r in rows if r["step"] == args.steps)
    return dict(done, train_wall_s=at["wall_s"], steps_per_s=args.steps / at["wall_s"])


def interval(values: list[float]) -> tuple[float, float]:
    """Mean and the half-width of its two-sided 95 % Student t interval."""
    v = np.asarray(values, dtype=float)
    if len(v) < 2:
        return float(v.mean()), float("nan")
    return float(v.mean()), float(T95.get(len(v) - 1, 1.96) * v.std(ddof=1) / np.sqrt(len(v)))


def main() -> None:
    """Run every agent and seed, then print the table."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--agents", default="hiql,hiql+carl")
    p.add_argument("--seeds", default="0,1,2")
    p.add_argument("--steps", type=int, required=True)
    p.add_argument("--batch-size", type=int, default=256)
    p.add_argument("--episodes", type=int, default=20)
    p.add_argument("--jobs", type=int, default=2)
    p.add_argument("--out", default="runs_hiql_success")
    args = p.parse_args()
    Path(args.out).mkdir(parents=True, exist_ok=True)
    pairs = [(a, int(s)) for s in args.seeds.split(",") for a in args.agents.split(",")]
    with ThreadPoolExecutor(args.jobs) as pool:
        results = dict(zip(pairs, pool.map(lambda pair: run_one(*pair, args), pairs)))
    print(f"# {DATASET}, {args.steps} steps at batch {args.batch_size}, {args.episodes} episodes x 5 tasks per run")
    print(f"{'agent':<11} {'seed':>4} {'success %':>9} {'per task %':<26} {'train s':>8} {'steps/s':>7}")
    for agent in args.agents.split(","):
        mine = [results[(a, s)] for a, s in pairs if a == agent]
        for (a, s), r in ((pair, results[pair]) for pair in pairs if pair[0] == agent):
            tasks = " ".join(f"{100 * t['success']:.0f}" for t in r["tasks"])
            print(f"{agent:<11} {s:>4} {100 * r['overall_success']:9.1f} {tasks:<26} {r['train_wall_s']:8.0f} "
                  f"{r['steps_per_s']:7.2f}")
        mean, half = interval([100 * r["overall_success"] for r in mine])
        print(f"{agent:<11} {'all':>4} {mean:9.1f} ± {half:.1f} (95 % t-interval, n={len(mine)}); "
              f"paper at 1M steps: {PAPER.get(agent, '-')}")


if __name__ == "__main__":
    main()
