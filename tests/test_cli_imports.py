"""The command line answers --help without the heavy libraries: building the parser imports none of torch,
ray, umap or rerun (their import is what made ``probe --help`` take seconds; bench/cli_help.py times it)."""

import json
import subprocess
import sys

HEAVY = ("torch", "ray", "umap", "rerun")

PROBE = f"""
import json, sys
from probe.cli.main import build_parser
parser = build_parser()
sub = next(a for a in parser._actions if a.dest == "command")
print(json.dumps({{"commands": sorted(sub.choices), "loaded": [m for m in {HEAVY!r} if m in sys.modules]}}))
"""


def test_building_the_parser_imports_no_heavy_library():
    out = subprocess.run([sys.executable, "-c", PROBE], capture_output=True, text=True, check=True).stdout
    facts = json.loads(out)
    assert "train-ablations" in facts["commands"] and "neighbours" in facts["commands"]
    assert facts["loaded"] == []


def test_train_ablations_default_methods_are_the_trained_methods():
    from models import TRAINED_METHODS
    from probe.cli.main import build_parser
    from probe.training.launch import AblationOptions, resolve_methods

    assert resolve_methods(AblationOptions().methods) == list(TRAINED_METHODS)
    sub = next(a for a in build_parser()._actions if a.dest == "command")
    help_text = next(a.help for a in sub.choices["train-ablations"]._actions if a.dest == "methods")
    assert all(m in help_text for m in TRAINED_METHODS)
