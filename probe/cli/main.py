"""``probe`` command line: one sub-command per pipeline stage.

Sub-commands live in ``probe/cli/commands/<name>.py``; each module defines ``NAME``,
``HELP`` (one line), ``configure(parser)`` and ``run(args) -> int``. Exit codes: 0 done,
2 bad input or usage (one line on stderr), 1 an unexpected failure (traceback kept).

Threads: before any command imports torch, :func:`apply_thread_rule` sets OpenMP's wait
policy to PASSIVE unless ``OMP_WAIT_POLICY`` is already set; the worker processes of
``--jobs`` inherit it (bench/threads.py, bench/RESULTS.md).
"""

from __future__ import annotations

import argparse
import errno
import importlib
import os
import pkgutil
import sys

import probe.cli.commands
from probe.cli.commands._common import OneLineParser
from probe.core.errors import ProbeError

THREAD_RULE = {"OMP_WAIT_POLICY": "PASSIVE"}


def apply_thread_rule(environ=None) -> dict:
    """Set the thread defaults that keep a run from collapsing on a shared CPU; returns what it set.

    OpenMP threads that find no work spin for a while before sleeping (GNU OpenMP's default);
    when another process holds the cores, torch's threads then burn their time slices
    spinning and a two-thread step can run many times slower than a one-thread one. With
    ``OMP_WAIT_POLICY=PASSIVE`` idle threads sleep at once. A value the user set is kept.
    It only takes effect in a process that has not loaded torch yet (OpenMP reads it once),
    so :func:`main` applies it before any command module is imported.
    """
    environ = os.environ if environ is None else environ
    applied = {}
    for key, value in THREAD_RULE.items():
        if key not in environ:
            environ[key] = value
            applied[key] = value
    return applied


def name_too_long(path) -> str:
    """The one-line error for a path the file system refuses as too long (any stat, open or mkdir of a path the
    user named, or made from a name the user gave): its longest component, cut short, and the limits."""
    parts = str(path or "").split(os.sep)
    longest = max(parts, key=lambda p: len(os.fsencode(p)), default="")
    shown = longest if len(longest) <= 40 else f"{longest[:20]}...{longest[-12:]}"
    return (f"a path is longer than the file system allows: its component {shown!r} has "
            f"{len(os.fsencode(longest))} bytes (at most 255 per component, 4096 in all); use a shorter name")


def _name_too_long(exc: OSError) -> int:
    """Exit 2 with one line for ENAMETOOLONG; any other OSError goes on as an unexpected failure."""
    if exc.errno != errno.ENAMETOOLONG:
        raise exc
    print(f"probe: error: {name_too_long(exc.filename)}", file=sys.stderr)
    return 2


def _command_modules():
    for info in sorted(pkgutil.iter_modules(probe.cli.commands.__path__), key=lambda m: m.name):
        if not info.name.startswith("_"):
            yield importlib.import_module(f"probe.cli.commands.{info.name}")


class HelpFormatter(argparse.HelpFormatter):
    """The one help formatter of every command: an option's help gains ``(default: X)`` only
    when X says something (not None, not a flag's False), the option is not required, and the
    help does not already state its default."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        quiet = any(action.default is v for v in (None, False, argparse.SUPPRESS)) or action.required \
            or not action.option_strings
        if quiet or "default" in text.lower():
            return text
        return text + " (default: %(default)s)"


def build_parser() -> argparse.ArgumentParser:
    """The full argument parser, with every sub-command registered."""
    parser = OneLineParser(
        prog="probe",
        description="Representation analysis and probing for offline goal-conditioned RL (CARL and its ablations).",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for module in _command_modules():
        for command in (module, *getattr(module, "ALSO", ())):  # a module may define more than one command
            p = sub.add_parser(command.NAME, help=command.HELP.replace("%", "%%"), description=command.HELP,
                               formatter_class=HelpFormatter)
            command.configure(p)
            p.set_defaults(_run=command.run)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``probe`` console script."""
    apply_thread_rule()  # before build_parser imports the commands (and with them torch)
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # a usage error (one line, exit 2) or --help (exit 0)
        return int(exc.code or 0)
    except OSError as exc:  # an option's type (an output directory) stat'ed an over-long path
        return _name_too_long(exc)
    try:
        return int(args._run(args) or 0)
    except ProbeError as exc:
        # one line whatever the message quotes: a path or name holding a newline or CR is shown escaped
        print("probe: error: " + str(exc).replace("\r", "\\r").replace("\n", "\\n"), file=sys.stderr)
        return 2
    except OSError as exc:
        return _name_too_long(exc)
    except KeyboardInterrupt:
        print("probe: interrupted; rerun the same command to resume", file=sys.stderr)
        return 130
    except BrokenPipeError:  # the reader of stdout went away (probe ... | head): nothing left to tell it
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0


if __name__ == "__main__":
    sys.exit(main())
