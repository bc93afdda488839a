"""User-facing errors: the CLI prints these as one line on stderr and exits with code 2."""


class ProbeError(Exception):
    """Bad input or usage: a missing file, wrong shapes, an unknown name. Never a bug."""
