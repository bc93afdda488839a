"""The ``probe`` command line: the entry point (:mod:`probe.cli.main`), option types and one module per command."""

from probe.cli.main import main

__all__ = ["main"]
