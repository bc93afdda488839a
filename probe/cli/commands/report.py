"""``probe report``: success per arm with 95 % t-intervals, the paired difference and its verdict."""

from __future__ import annotations

import sys

from probe.cli.commands._common import writable_dir
from probe.cli.option_types import named_path
from probe.core.errors import ProbeError

# The library is imported inside the functions below, not here: probe --help imports every command module,
# and the library loads torch, scikit-learn, umap, rerun or MuJoCo.

NAME = "report"
HELP = "report.md, report.json and curves.png from finished trials: mean ± 95-percent CI over seeds, paired differences"


def configure(p) -> None:
    """Options of ``probe report``."""
    p.add_argument("dirs", nargs="+", metavar="DIR", type=named_path,
                   help="directories holding trials (run directories or their copies)")
    p.add_argument("--spec", default=None, metavar="SPEC.toml",
                   help="the sweep spec: its compare pair, the paper's numbers and its name as the title")
    p.add_argument("--compare", default=None, metavar="A,B", help="paired difference A − B (default: the spec's)")
    p.add_argument("--dest", default=None, metavar="DIR", type=writable_dir,
                   help="output directory (default: the first DIR)")


def run(args) -> int:
    """Write the report; print its summary and verdict."""
    from probe.experiments.report import report_markdown, write_report
    from probe.experiments.sweep_spec import load_spec

    spec = load_spec(args.spec) if args.spec else None
    compare = spec.compare if spec else None
    if args.compare:
        parts = [x.strip() for x in args.compare.split(",")]
        if len(parts) != 2 or not all(parts):
            raise ProbeError(f"--compare must be two arms A,B, got {args.compare!r}")
        compare = tuple(parts)
    title = f"{spec.name}" if spec else "probe report"
    planned = {"trials": len(spec.trials()), "steps": spec.steps} if spec else None
    out = write_report(args.dirs, args.dest or args.dirs[0], compare, spec.paper if spec else None, title, planned,
                       spec.paper_seeds if spec else None)
    for s in out["report"]["skipped"]:
        print(f"probe: warning: a malformed trial left out: {s['why']}", file=sys.stderr)
    print(report_markdown(out["report"], title))
    if out["report"]["skipped"]:
        print(f"left out {len(out['report']['skipped'])} malformed trial(s); see the warnings above")
    print("wrote:")
    for path in out["paths"]:
        print(f"  {path}")
    return 0
