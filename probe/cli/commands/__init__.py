"""One module per ``probe`` sub-command (see probe.cli)."""
