"""Bad input, caps and sweep specs: sizes beyond probe.config.limits.LIMITS through the CLI's options, a sweep
spec's keys and overrides, and a checkpoint's config; sweep spec files that are not text or nest too deeply.

Each row asserts README's promise (exit 2, one stderr line naming the problem, no traceback, every file
already there byte-identical). A row that would allocate or hang without its cap runs in a child process
under a 4 GiB address-space limit and a timeout.
"""

from __future__ import annotations

import resource
import shutil
import subprocess
from pathlib import Path

import pytest
import test_bad_inputs as base
from test_bad_inputs import ROOT, _cli, _Crafting, _env, option_argv, refused, snapshot

from probe.config.limits import LIMITS

fast, small = base.fast, base.small  # the base table's fixtures: FAST settings, the small dataset and runs

CHILD_MEMORY = 4 << 30
HUGE = str(10**9)


def _address_space_cap():
    resource.setrlimit(resource.RLIMIT_AS, (CHILD_MEMORY, CHILD_MEMORY))


def child_refuses(argv: list[str], expect: str, *watch: Path, timeout: float = 90) -> None:
    """Run the CLI in a child (FAST settings, 4 GiB, ``timeout`` s); the same promise as ``refused``."""
    before = snapshot(*watch)
    proc = subprocess.run(_cli(*argv), capture_output=True, text=True, timeout=timeout, env=_env(), cwd=ROOT,
                          preexec_fn=_address_space_cap)
    lines = [line for line in proc.stderr.splitlines() if line.strip()]
    assert (proc.returncode, len(lines)) == (2, 1), (proc.returncode, proc.stderr[-2000:])
    assert expect in lines[0] and "Traceback" not in lines[0], lines
    assert {k: v for k, v in snapshot(*watch).items() if k in before} == before, "a file already there was changed"


# ---------------------------------------------------------------- options: (command, extra, expected message)

def _cap(option: str, quantity: str) -> str:
    limit = LIMITS[quantity]
    return f"{option}: expected an integer in [{limit.low}, {limit.high}]"


HUGE_OPTIONS = [
    ("train-ablations", ["--batch-size", HUGE], _cap("--batch-size", "batch_size")),
    ("train-ablations", ["--k", HUGE], _cap("--k", "k")),
    ("train-ablations", ["--steps", str(10**12)], _cap("--steps", "steps")),
    ("train", ["--rep-dim", HUGE], _cap("--rep-dim", "rep_dim")),
    ("train", ["--seeds", "0-5000,6000-12000"], "at most 10,000 seeds in all"),
    ("neighbours", ["--top", str(10**12)], _cap("--top", "top")),
    ("neighbours", ["--bin", str(10**12)], _cap("--bin", "bin")),
    ("neighbours", ["--references", str(10**12)], _cap("--references", "references")),
    ("umap", ["--per-direction", str(10**12)], _cap("--per-direction", "per_direction")),
    ("umap", ["--umap-seeds", HUGE], _cap("--umap-seeds", "seeds")),
    ("umap", ["--run-seeds", "0-999999999"], "seeds: the number of seeds must be an integer in [1, 10000]"),
    ("rooms", ["--seeds", "0-999999999"], "seeds: the number of seeds must be an integer in [1, 10000]"),
    ("replay", ["index:0", "--k", HUGE], _cap("--k", "k")),
]
TINY_OPTIONS = [
    ("train-ablations", ["--temperature", "1e-30"], "--temperature: expected a number in [0.001, 1000]"),
    ("train-ablations", ["--temperature", "1e9"], "--temperature: expected a number in [0.001, 1000]"),
    ("eval", ["--temperature", "1e9"], "--temperature: expected a number in [0, 1000]"),
]


@pytest.mark.parametrize("command, extra, expect", HUGE_OPTIONS, ids=[f"{c}{''.join(e)}" for c, e, _ in HUGE_OPTIONS])
def test_huge_option_is_refused_in_a_child(tmp_path, small, command, extra, expect):
    """A size beyond its cap: refused at parse time (or when the seed list is read), nothing allocated."""
    out = tmp_path / "out"
    child_refuses(option_argv(command, extra, small, out), expect, small["runs"], small["agents"], small["data"])
    assert not out.exists() or command == "umap", f"{out} was written for a refused option"


@pytest.mark.parametrize("command, extra, expect", TINY_OPTIONS, ids=[f"{c}{''.join(e)}" for c, e, _ in TINY_OPTIONS])
def test_rate_out_of_range_is_refused(capsys, tmp_path, small, command, extra, expect):
    """A temperature far below or above any real one (1e-30 trained to a loss of 2.4e29)."""
    out = tmp_path / "out"
    refused(capsys, option_argv(command, extra, small, out), expect, small["runs"], small["agents"], small["data"])
    assert not out.exists()


# ---------------------------------------------------------------- sweep specs

def _spec(data: Path, out: Path, body: str, kind: str = "method") -> str:
    arms = 'methods = ["carl"]' if kind == "method" else 'agents = ["hgcbc"]'
    return (f'name = "caps"\nkind = "{kind}"\ndataset = "{data}"\nout = "{out}"\nseeds = "0-1"\nsteps = 4\n'
            f"batch_size = 8\n{arms}\n{body}\n")


# case -> (the spec's extra lines, its kind, the expected message)
SPEC_CASES = {
    "phi_hidden_huge": ("[overrides]\nphi_hidden = [1000000000]", "method",
                        "overrides: phi_hidden width must be an integer in [1, 4096]"),
    "phi_hidden_not_a_list": ("[overrides]\nphi_hidden = 512", "method", "phi_hidden must be a list of layer widths"),
    "phi_hidden_too_deep": ("[overrides]\nphi_hidden = [" + ", ".join(["8"] * 100) + "]", "method",
                            "phi_hidden has 100 layers, at most 16"),
    "lr_string": ('[overrides]\nlr = "3e-4"', "method", "overrides: lr must be a number, got '3e-4'"),
    "k_negative": ("[overrides]\nk = -1", "method", "overrides: k must be an integer in [1, 10000], got -1"),
    "k_huge": ("[[arms]]\nname = \"big\"\nmethod = \"carl\"\noverrides = { k = 1000000000 }", "method",
               "arm 'big' overrides: k must be an integer in [1, 10000]"),
    "temperature_zero": ("[overrides]\ntemperature = 0.0", "method", "temperature must be a number in [0.001, 1000]"),
    "temperature_nan": ("[overrides]\ntemperature = nan", "method", "temperature must be a finite number, got nan"),
    "rep_dim_huge": ("[overrides]\nrep_dim = 1000000000", "agent", "rep_dim must be an integer in [1, 4096]"),
    "value_hidden_huge": ("[overrides]\nvalue_hidden = [1000000000, 512]", "agent",
                          "value_hidden width must be an integer in [1, 4096]"),
    "unknown_eval_task": ("eval_tasks = [9]", "agent", "eval_tasks: a task id must be an integer in [1, 5]"),
    "endless_schedule": ("", "method", "the evaluation schedule (steps 1000000000 / eval_every 1) must be an integer "
                                       "in [1, 10000]"),
    "seed_range_huge": ("", "method", "seeds: the number of seeds must be an integer in [1, 10000]"),
    "batch_size_huge": ("", "method", "batch_size must be an integer in [2, 16384]"),
}
SPEC_TEXT_EDITS = {  # cases that change the spec's own lines instead of adding some
    "endless_schedule": lambda t: t.replace("steps = 4", "steps = 1000000000\neval_every = 1"),
    "seed_range_huge": lambda t: t.replace('seeds = "0-1"', 'seeds = "0-999999999"'),
    "batch_size_huge": lambda t: t.replace("batch_size = 8", "batch_size = 1000000000"),
}


def _write_spec(tmp_path: Path, small: dict, case: str) -> tuple[Path, Path]:
    body, kind, _ = SPEC_CASES[case]
    out = tmp_path / "runs"
    text = SPEC_TEXT_EDITS.get(case, lambda t: t)(_spec(small["data"], out, body, kind))
    spec = tmp_path / "spec.toml"
    spec.write_text(text)
    return spec, out


ALLOCATING = {"seed_range_huge", "endless_schedule"}


@pytest.mark.parametrize("case", sorted(SPEC_CASES))
def test_bad_sweep_spec_is_refused_by_dry_run(capsys, tmp_path, small, case):
    """Each spec value beyond the CLI's own checks: ``probe sweep --dry-run`` refuses it before Ray starts."""
    spec, out = _write_spec(tmp_path, small, case)
    argv = ["sweep", str(spec), "--dry-run", "--no-progress"]
    if case in ALLOCATING:
        child_refuses(argv, SPEC_CASES[case][2], spec, small["data"])
    else:
        refused(capsys, argv, SPEC_CASES[case][2], spec, small["data"])
    assert not out.exists()


def test_the_good_spec_of_these_rows_passes_dry_run(capsys, tmp_path, small):
    """The spec the rows edit is itself fine: the rows fail for their one change only."""
    spec = tmp_path / "spec.toml"
    spec.write_text(_spec(small["data"], tmp_path / "runs", "[overrides]\nphi_hidden = [16]\nlr = 1e-3"))
    from probe.cli.main import main

    assert main(["sweep", str(spec), "--dry-run", "--no-progress"]) == 0


SPEC_FILES = {
    "binary": (lambda p: p.write_bytes(b"\x89PNG\r\n\x1a\n" + bytes(range(256)) * 4), "is not UTF-8 text"),
    "deeply_nested_array": (lambda p: p.write_text("x = " + "[" * 50_000 + "]" * 50_000 + "\n"), "nest too deeply"),
    "deeply_nested_table": (lambda p: p.write_text("x = " + "{a = " * 20_000 + "1" + "}" * 20_000 + "\n"),
                            "nest too deeply"),
}


@pytest.mark.parametrize("case", sorted(SPEC_FILES))
def test_spec_file_that_traced_back(capsys, tmp_path, case):
    """A binary file (UnicodeDecodeError) and deeply nested TOML (RecursionError): one line, exit 2."""
    spec = tmp_path / "spec.toml"
    SPEC_FILES[case][0](spec)
    refused(capsys, ["sweep", str(spec), "--dry-run"], SPEC_FILES[case][1], spec)


# ---------------------------------------------------------------- checkpoint configs

# case -> (the config change, the expected message); method runs read by umap, agent runs by eval
METHOD_CONFIGS = {
    "phi_hidden_huge": ({"phi_hidden": [10**9]}, "config phi_hidden width must be an integer in [1, 4096]"),
    "rep_dim_huge": ({"rep_dim": 10**9}, "config rep_dim must be an integer in [1, 4096]"),
    "k_huge": ({"k": 10**9}, "config k must be an integer in [1, 10000]"),
    "psi_hidden_too_deep": ({"psi_hidden": [8] * 1000}, "config psi_hidden has 1000 layers"),
    "widths_unlike_weights": ({"phi_hidden": [64]}, "its weights do not match its config"),
    "rep_dim_unlike_weights": ({"rep_dim": 9}, "its weights do not match its config"),
}
AGENT_CONFIGS = {
    "value_hidden_huge": ({"value_hidden": [10**9, 10**9]},
                          "config value_hidden width must be an integer in [1, 4096]"),
    "rep_dim_huge": ({"rep_dim": 10**9}, "config rep_dim must be an integer in [1, 4096]"),
    "actor_hidden_unlike_weights": ({"actor_hidden": [4096, 4096]}, "its weights do not match its config"),
}


SMALL_CONFIGS = {"psi_hidden_too_deep", "widths_unlike_weights", "rep_dim_unlike_weights",
                 "actor_hidden_unlike_weights"}  # nothing large to allocate: run in this process


def _refuses(capsys, case: str, argv: list[str], expect: str, *watch: Path) -> None:
    if case in SMALL_CONFIGS:
        refused(capsys, argv, expect, *watch)
    else:
        child_refuses(argv, expect, *watch)


def _crafted_run(tmp_path: Path, small: dict, agent: bool, change: dict) -> tuple[Path, Path]:
    """A copy of the fixture's runs (agents or encoders) with its carl/hgcbc checkpoint's config changed."""
    out = tmp_path / ("agents" if agent else "runs")
    shutil.copytree(small["agents" if agent else "runs"], out)
    run = out / small["name"] / ("hgcbc" if agent else "carl") / "seed0"
    crafting = _Crafting(run / "checkpoint.pt", None, tmp_path / "marker")
    crafting.save(cfg=dict(crafting.cfg, **change))
    return out, run


@pytest.mark.parametrize("case", sorted(METHOD_CONFIGS))
def test_method_checkpoint_config_beyond_its_caps_or_weights(capsys, tmp_path, small, case):
    """umap refuses the config before building a model from it."""
    change, expect = METHOD_CONFIGS[case]
    out, _ = _crafted_run(tmp_path, small, False, change)
    argv = ["umap", "--dataset", str(small["data"]), "--out", str(out), "--methods", "carl", "--per-direction", "4",
            "--probe", "dataset", "--no-progress"]
    _refuses(capsys, case, argv, expect, out)


def test_resumed_method_run_with_a_huge_config_is_refused(tmp_path, small):
    """train-ablations resuming a run whose checkpoint claims huge layers: refused, its files kept."""
    out, _ = _crafted_run(tmp_path, small, False, {"phi_hidden": [10**9]})
    child_refuses(["train-ablations", "--dataset", str(small["data"]), "--out", str(out), "--methods", "carl",
                   "--steps", "4", "--batch-size", "8", "--k", "5", "--jobs", "1", "--no-progress"],
                  "config phi_hidden width must be an integer in [1, 4096]", out)


@pytest.mark.parametrize("case", sorted(AGENT_CONFIGS))
def test_agent_checkpoint_config_beyond_its_caps_or_weights(capsys, tmp_path, small, case):
    """eval refuses an agent run's config before building the agent from it."""
    change, expect = AGENT_CONFIGS[case]
    out, run = _crafted_run(tmp_path, small, True, change)
    _refuses(capsys, case, ["eval", str(run), "--episodes", "1", "--no-progress"], expect, out)
