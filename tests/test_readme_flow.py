"""README's flow against the real CLI: every probe command and option documented in README.md and
the docs/ pages exists in its --help, the rerun flags they document exist in the pinned rerun, the
two commands a new user types are exact (and .ci/run runs the test command), and the dataset line
(name, source, size) is printed first by train-ablations and umap."""

import contextlib
import io
import re
import shutil
import subprocess
import sys
from pathlib import Path

from probe.cli.main import main

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text()
DOCS = (README, *(page.read_text() for page in sorted((ROOT / "docs").glob("*.md"))))
SETUP = "python3 -m venv .venv && .venv/bin/pip install -e . && .venv/bin/probe train-ablations"
TESTS = ".venv/bin/pip install -e '.[dev]' && .venv/bin/python -m pytest -q tests"
OPTION = re.compile(r"(?<![\w-])--[a-z][a-z0-9-]*")


def code_lines(texts: tuple[str, ...] = DOCS) -> list[str]:
    """The code lines (indented four spaces) of ``texts`` (README and the docs/ pages), each with its
    continuation lines joined."""
    out = []
    for page in texts:
        lines = []
        for line in page.splitlines():
            if not line.startswith("    ") or not line.strip():
                continue
            text = line.strip()
            if lines and text.startswith(("[", "--")):  # a wrapped option list
                lines[-1] += " " + text
            else:
                lines.append(text)
        out += lines
    return out


def probe_commands(texts: tuple[str, ...] = DOCS) -> list[tuple[tuple[str, ...], set[str]]]:
    """(sub-command path, options) of every documented ``probe`` command (comments dropped)."""
    found = []
    for line in code_lines(texts):
        for part in line.split("&&"):
            words = part.split("#")[0].split()
            if not words or Path(words[0]).name != "probe" or len(words) < 2 or words[1].startswith("-"):
                continue
            path = tuple(words[1:3]) if words[1] == "data" else (words[1],)
            found.append((path, set(OPTION.findall(" ".join(words[len(path) + 1:])))))
    return found


def help_text(path: tuple[str, ...]) -> str:
    """``probe <path> --help`` run in-process."""
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        try:
            rc = main([*path, "--help"])
        except SystemExit as exit_:
            rc = exit_.code
    assert rc in (0, None), (path, rc)
    return buf.getvalue()


def test_readme_keeps_the_two_commands_exact():
    assert SETUP in README and TESTS in README
    assert TESTS in (ROOT / ".ci" / "run").read_text().splitlines()


def test_every_documented_command_and_option_exists():
    commands = probe_commands()
    names = {path[0] for path, _ in commands}
    # the headline commands of the flow are all documented in README itself
    in_readme = {path[0] for path, _ in probe_commands((README,))}
    assert {"train-ablations", "umap", "neighbours", "data", "replay", "train", "eval", "sweep", "report"} <= in_readme
    top = help_text(())
    for name in names:
        assert name in top, f"README documents `probe {name}`, which `probe --help` does not list"
    helps = {}
    for path, options in commands:
        text = helps.setdefault(path, help_text(path))
        missing = sorted(o for o in options if o not in OPTION.findall(text))
        assert not missing, f"README documents {missing} for `probe {' '.join(path)}`, not in its --help"


def test_documented_rerun_flags_exist_in_the_pinned_rerun():
    lines = [line for line in code_lines() if line.startswith("rerun ")]
    flags = set(OPTION.findall(" ".join(lines)))
    assert {"--web-viewer", "--bind", "--port", "--web-viewer-port"} <= flags
    exe = Path(sys.executable).parent / "rerun"
    text = subprocess.run([str(exe), "--help"], capture_output=True, text=True, check=True).stdout
    assert not sorted(f for f in flags if f not in OPTION.findall(text))


def test_readme_says_where_the_dataset_cache_is():
    assert "~/.cache/probe/data" in README and "PROBE_DATA" in README and "--force" in README


def _first_dataset_line(out: str) -> str:
    lines = [line for line in out.splitlines() if line.strip() and not line.startswith(("warning", "note"))]
    assert lines, out
    return lines[0]


def test_train_ablations_and_umap_print_the_dataset_size_and_source_first(tiny_pointmaze, tiny_runs, tmp_path,
                                                                          capsys):
    want = f"dataset {tiny_pointmaze.name.removesuffix('.npz')} (generated): 1800 steps from {tiny_pointmaze}"
    runs = tmp_path / "runs"
    assert main(["train-ablations", "--dataset", str(tiny_pointmaze), "--methods", "carl", "--steps", "2",
                 "--batch-size", "16", "--k", "10", "--out", str(runs), "--no-progress"]) == 0
    assert _first_dataset_line(capsys.readouterr().out) == want
    shutil.rmtree(runs)
    shutil.copytree(tiny_runs / "pointmaze-medium-navigate-v0" / "carl", runs / "pointmaze-medium-navigate-v0" / "carl")
    assert main(["umap", "--dataset", str(tiny_pointmaze), "--out", str(runs), "--methods", "carl", "--probe", "fixed",
                 "--per-direction", "20", "--dest", str(tmp_path / "umap"), "--no-progress"]) == 0
    assert _first_dataset_line(capsys.readouterr().out) == want
