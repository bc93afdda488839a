"""This study's reading of its committed report.json (``probe report``) by its rule (``rule.py``).

    .venv/bin/python studies/s2-hiql100-carl/read.py [report.json]      (default: the committed one beside this file)
"""

from __future__ import annotations

import importlib.util
import json
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent


def load_rule():
    """This study's ``rule.py`` as a module (loaded from its path: the study folders are not packages)."""
    spec = importlib.util.spec_from_file_location(f"study_{HERE.name.replace('-', '_')}_rule", HERE / "rule.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _ci(c) -> str:
    return "-" if c[0] is None else f"[{c[0]:+.1f}, {c[1]:+.1f}]"


def reading(report: dict) -> str:
    """The paired difference at the budget, its intervals, the paper's effect and the rule's verdict."""
    d = report["difference"]
    paper = {k: tuple(v) for k, v in report["paper"].items()}
    effect = load_rule().paper_effect(paper, d["a"], d["b"])
    lines = [f"{HERE.name}: {d['a']} - {d['b']} at step {d['step']}, {d['n']} paired seeds",
             f"per seed {', '.join(f'{x:+.1f}' for x in d['differences'])}; mean {d['mean']:+.1f} points",
             f"paired t 95 % CI {_ci(d['t_ci'])} (decides); seed-level BCa bootstrap 95 % CI {_ci(d['bootstrap_ci'])}",
             "the paper's effect: " + ("not given" if effect is None else f"{effect:+.1f} points"),
             f"verdict: {load_rule().verdict(d['t_ci'], effect, d['a'], d['b'])}"]
    if d["verdict"].startswith("interim"):
        lines.append(f"not final: {d['verdict']}")
    return "\n".join(lines) + "\n"


def main(argv: list[str]) -> int:
    """Print the reading of ``argv[0]`` (default: the committed report.json), or say the study has not run."""
    path = Path(argv[0]) if argv else HERE / "report.json"
    if not path.exists():
        print(f"{HERE.name}: not run yet (no {path.name})")
        return 0
    sys.stdout.write(reading(json.loads(path.read_text())))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
