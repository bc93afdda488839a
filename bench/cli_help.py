"""How long ``probe --help`` and every ``probe <command> --help`` take, each in a fresh process.

    .venv/bin/python bench/cli_help.py [--repeats 3]

Each row runs ``python -m probe [<command>] --help`` ``--repeats`` times in a new interpreter
(the way a user's shell runs the console script) and reports the fastest and the slowest wall
time, and whether torch was imported along the way (one more untimed run under ``-X importtime``).
The commands are the ones the parser registers (probe.cli.main.build_parser). Prints one table
and the 1-minute load average; nothing is written. The target is under 1 s per row (issue #29).
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.join(HERE, "..")
sys.path.insert(0, ROOT)


def commands() -> list[str]:
    """The sub-commands ``probe --help`` lists."""
    from probe.cli.main import build_parser

    sub = next(a for a in build_parser()._actions if a.dest == "command")
    return list(sub.choices)


def time_help(argv: list[str], repeats: int) -> dict:
    """Fastest and slowest wall seconds of ``python -m probe <argv> --help``; torch imported or not."""
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        subprocess.run([sys.executable, "-m", "probe", *argv, "--help"], cwd=ROOT, capture_output=True, check=True)
        times.append(time.perf_counter() - start)
    # one more, untimed: -X importtime slows the import it lists
    done = subprocess.run([sys.executable, "-X", "importtime", "-m", "probe", *argv, "--help"], cwd=ROOT,
                          capture_output=True, text=True, check=True)
    torch_seen = any(line.split("|")[-1].strip() == "torch" for line in done.stderr.splitlines())
    return {"command": " ".join(["probe", *argv, "--help"]), "fastest_s": min(times), "slowest_s": max(times),
            "torch": "imported" if torch_seen else "no"}


def main() -> None:
    """Time every --help and print the table."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3, help="fresh processes per command")
    args = ap.parse_args()
    rows = [time_help([], args.repeats)] + [time_help([c], args.repeats) for c in commands()]
    width = max(len(r["command"]) for r in rows)
    print(f"{'command':<{width}}  fastest_s  slowest_s  torch")
    for r in rows:
        print(f"{r['command']:<{width}}  {r['fastest_s']:9.2f}  {r['slowest_s']:9.2f}  {r['torch']}")
    print(f"fastest/slowest of {args.repeats} fresh processes each (python -m probe ... --help); "
          f"torch: whether torch was imported; load average (1 min) {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
