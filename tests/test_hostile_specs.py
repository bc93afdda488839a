"""Hostile sweep specs and seed lists: every crafted value that would fail every trial, or give a traceback, is a
one-line error (exit 2) from ``probe sweep SPEC --dry-run`` before anything is written, through the checks a trial
makes of its config (:func:`probe.training.run_config.check_run_config`)."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest
from test_bad_inputs import arrays, refused, snapshot

from probe.cli.main import main
from probe.cli.option_types import OneLineParser, name_list
from probe.core.errors import ProbeError


def _data(d: Path, n: int = 400, val_n: int | None = None) -> Path:
    """A pointmaze-shaped train file of two trajectories of ``n / 2`` steps, its -val file of ``val_n`` rows."""
    d.mkdir(parents=True, exist_ok=True)
    np.savez(d / "mine.npz", **arrays(n))
    np.savez(d / "mine-val.npz", **arrays(val_n or n))
    return d / "mine.npz"


def _spec(tmp_path: Path, extra: str = "", kind: str = "method", arms: str | None = None, seeds: str = "0",
          data: Path | None = None, file: str = "spec.toml", **top: str | None) -> Path:
    """A small spec on a hand-made dataset: ``top`` replaces top-level lines (None drops one), ``arms`` the
    methods/agents line or [[arms]] tables, ``extra`` goes last (tables)."""
    fields = {"name": '"hostile"', "kind": f'"{kind}"', "env": '"pointmaze"',
              "dataset": f'"{data or _data(tmp_path / "data")}"', "seeds": f'"{seeds}"', "steps": "20",
              "batch_size": "16", "out": f'"{tmp_path / "runs"}"', **top}
    arms = arms if arms is not None else ('methods = ["carl", "multi-action-idm"]' if kind == "method"
                                          else 'agents = ["hiql+carl"]')
    path = tmp_path / file
    path.write_text("".join(f"{k} = {v}\n" for k, v in fields.items() if v is not None) + f"{arms}\n{extra}\n")
    return path


def _dry_run_refused(capsys, tmp_path: Path, spec: Path, expect: str) -> str:
    """The dry run exits 2 with one line naming ``expect``; no file is added or changed under ``tmp_path``."""
    before = snapshot(tmp_path)
    line = refused(capsys, ["sweep", str(spec), "--dry-run", "--no-progress"], expect, tmp_path)
    assert snapshot(tmp_path) == before, "the refused dry run wrote a file"
    assert not (tmp_path / "runs").exists()
    return line


# ---------------------------------------------------------------- overrides that fail every trial

FAILS_EVERY_TRIAL = {
    "checkpoint_interval 0": ("[overrides]\ncheckpoint_interval = 0", "checkpoint_interval must be an integer in [1,"),
    "eval_interval 0": ("[overrides]\neval_interval = 0", "eval_interval must be an integer in [1,"),
    "checkpoint_interval -5": ("[overrides]\ncheckpoint_interval = -5", "got -5"),
    "precision fp8": ("[overrides]\nprecision = \"fp8\"", "unknown precision 'fp8'; choose one of fp32, bf16"),
    "idm_reduction evil": ("[overrides]\nidm_reduction = \"evil\"", "idm_reduction must be one of"),
    "stride 1000": ("[overrides]\nstride = 1000", "action stride 1000 must be >= 1 and divide k=25"),
    "k 5000": ("[overrides]\nk = 5000", "--k 5000 is longer than every trajectory (the longest has 199"),
}


@pytest.mark.parametrize("case", list(FAILS_EVERY_TRIAL))
def test_the_dry_run_refuses_an_override_that_fails_every_trial(capsys, tmp_path, case):
    extra, expect = FAILS_EVERY_TRIAL[case]
    _dry_run_refused(capsys, tmp_path, _spec(tmp_path, extra), expect)


def test_an_arms_own_override_is_checked_and_named(capsys, tmp_path):
    arms = '[[arms]]\nname = "long-k"\nmethod = "carl"\noverrides = { k = 5000 }'
    line = _dry_run_refused(capsys, tmp_path, _spec(tmp_path, arms=arms), "--k 5000 is longer than every trajectory")
    assert "arm 'long-k'" in line


def test_an_agent_arm_with_an_auxiliary_objective_is_checked_too(capsys, tmp_path):
    for extra, expect in (("[overrides]\nidm_reduction = \"evil\"", "does not build a hiql+multi-action-idm model"),
                          ("[overrides]\nstride = 1000", "action stride 1000 must be >= 1 and divide k=25")):
        spec = _spec(tmp_path, extra, kind="agent", arms='agents = ["hiql+multi-action-idm"]')
        _dry_run_refused(capsys, tmp_path, spec, expect)


def test_a_k_longer_than_every_validation_trajectory_is_named_with_the_val_file(capsys, tmp_path):
    """Trials build a segment index on the -val file too: trajectories of 200 steps there, 2,000 in the train file."""
    data = _data(tmp_path / "data", n=4000, val_n=400)
    line = _dry_run_refused(capsys, tmp_path, _spec(tmp_path, "[overrides]\nk = 500", data=data),
                            "--k 500 is longer than every trajectory (the longest has 199 transitions)")
    assert "mine-val.npz" in line


def test_the_dry_run_passes_a_sane_spec_and_a_trial_refuses_what_the_dry_run_refuses(capsys, tmp_path):
    """The dry run and a trial build the config through one function: the same words from both."""
    from probe.experiments.sweep import dataset_for, trial_config
    from probe.experiments.sweep_spec import load_spec

    ok = _spec(tmp_path, "[overrides]\nk = 10\nstride = 5\ncheckpoint_interval = 5\neval_interval = 5",
               file="ok.toml")
    assert main(["sweep", str(ok), "--dry-run", "--no-progress"]) == 0
    assert "2 to run" in capsys.readouterr().out
    spec = load_spec(_spec(tmp_path, "[overrides]\nprecision = \"fp8\""))
    ref, family_name = dataset_for(spec, progress=False)
    with pytest.raises(ProbeError, match="arm 'carl': unknown precision 'fp8'"):
        trial_config(spec.trials()[0], ref, family_name, "0" * 64)


# ---------------------------------------------------------------- values of the wrong kind: tracebacks before

PAPER = "[paper] carl must be [mean, ci_half_width], two numbers"
WRONG_KIND = {  # (top-level lines, arms line, tables), the words expected
    "dataset = 5": ({"dataset": "5"}, None, "", "spec dataset must name an .npz file (a string), got 5"),
    "results = 5": ({"results": "5"}, None, "", "spec results must name a directory (a string), got 5"),
    "results = ''": ({"results": '""'}, None, "", "spec results must name a directory, got ''"),
    "env = 5": ({"env": "5"}, None, "", "env must be an env name such as 'pointmaze', got 5"),
    "methods = 5": ({}, "methods = 5", "", "methods must be a list of method names"),
    "arms = 5": ({}, "arms = 5", "", "arms must be [[arms]] tables"),
    "paper strings": ({}, None, '[paper]\ncarl = ["a", "b"]', PAPER),
    "paper nested": ({}, None, "[paper]\ncarl = [[1], 2]", PAPER),
    "paper nan": ({}, None, "[paper]\ncarl = [nan, 1.0]", PAPER),
    "paper = 5": ({"paper": "5"}, None, "", "[paper] must be a table"),
}


@pytest.mark.parametrize("case", list(WRONG_KIND))
def test_a_spec_value_of_the_wrong_kind_is_one_line(capsys, tmp_path, case):
    top, arms, tables, expect = WRONG_KIND[case]
    _dry_run_refused(capsys, tmp_path, _spec(tmp_path, tables, arms=arms, **top), expect)


# ---------------------------------------------------------------- names that end in a newline

def test_a_spec_name_ending_in_a_newline_is_refused(capsys, tmp_path):
    _dry_run_refused(capsys, tmp_path, _spec(tmp_path, name='"hostile\\n"'),
                     "name 'hostile\\n' must be letters")


def test_an_arm_name_ending_in_a_newline_is_refused(capsys, tmp_path):
    arms = '[[arms]]\nname = "a\\n"\nmethod = "carl"'
    _dry_run_refused(capsys, tmp_path, _spec(tmp_path, arms=arms), "arm name 'a\\n' must be letters")


def test_a_spec_whose_file_name_ends_in_a_newline_gives_no_name(tmp_path):
    """Without a ``name``, the spec is named after its file: ``x\\n.toml`` is refused as a name (checked through
    the loader: the CLI prints the path as it is, newline included)."""
    from probe.experiments.sweep_spec import load_spec

    with pytest.raises(ProbeError, match="name 'x\\\\n' must be letters"):
        load_spec(_spec(tmp_path, file="x\n.toml", name=None))


# ---------------------------------------------------------------- the spec file itself

def test_a_fifo_spec_is_named_a_fifo_not_missing(capsys, tmp_path):
    fifo = tmp_path / "spec.toml"
    os.mkfifo(fifo)
    line = refused(capsys, ["sweep", str(fifo), "--dry-run"], "is a FIFO, not a regular file", tmp_path)
    assert "not found" not in line


# ---------------------------------------------------------------- seeds and name lists: one rule for CLI and spec

@pytest.mark.parametrize("seeds", ["0,0", "0-3,2"])
def test_a_repeated_seed_is_refused_by_the_spec_and_by_the_cli_alike(capsys, tmp_path, seeds):
    repeated = seeds.split(",")[-1]
    _dry_run_refused(capsys, tmp_path, _spec(tmp_path, seeds=seeds), f"seed {repeated} is listed twice")
    data = tmp_path / "data" / "mine.npz"
    for command in (["train-ablations", "--methods", "carl", "--steps", "1"], ["train", "--steps", "1"]):
        refused(capsys, [*command, "--dataset", str(data), "--seeds", seeds, "--out", str(tmp_path / "runs")],
                f"seed {repeated} is listed twice", tmp_path)
    assert not (tmp_path / "runs").exists()


@pytest.mark.parametrize("text", ["", ",,,", " , "])
def test_a_name_list_that_names_nothing_is_refused_whether_empty_or_commas(capsys, text):
    parser = OneLineParser(prog="probe umap")
    parser.add_argument("--methods", type=name_list("method"))
    with pytest.raises(SystemExit) as exit_:
        parser.parse_args(["--methods", text])
    err = [line for line in capsys.readouterr().err.splitlines() if line.strip()]
    assert exit_.value.code == 2 and len(err) == 1 and "expected comma-separated method names" in err[0], err
    assert parser.parse_args(["--methods", "carl,random"]).methods == "carl,random"


@pytest.mark.parametrize("command", [["train-ablations", "--steps", "2"], ["inputs", "umap", "--out", "x.npz"],
                                     ["umap"]])
@pytest.mark.parametrize("methods", ["", ",,,", " , "])
def test_methods_naming_nothing_is_refused_by_every_command(capsys, tmp_path, command, methods):
    """--methods "" is refused as ",,," is, by each command that takes a method list (not read as the default)."""
    from probe.cli.main import main

    capsys.readouterr()
    assert main([*command, "--methods", methods, "--dataset", str(tmp_path / "none.npz")]) == 2
    err = [line for line in capsys.readouterr().err.splitlines() if line.strip()]
    assert "expected comma-separated method names" in err[-1], err
    assert not any(tmp_path.iterdir())
