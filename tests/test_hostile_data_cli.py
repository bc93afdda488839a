"""Hostile datasets for ``probe data info`` and ``probe data filter``: a train or -val file without a single
transition (0 rows, 1 row, a terminal on every step) and a ``--chunk`` longer than every trajectory are one-line
errors (exit 2), and nothing is written."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from test_bad_inputs import NAME, arrays, refused, snapshot

from probe.cli.main import main
from probe.core.errors import ProbeError
from probe.data import filters


def _rows(n: int, every_terminal: bool = False) -> dict:
    """A pointmaze-shaped dataset of ``n`` rows: two trajectories, or ``n`` one-state ones."""
    a = arrays(n) if n else {k: v[:0] for k, v in arrays(2).items()}
    if every_terminal:
        a["terminals"] = np.ones(n, dtype=bool)
    return a


def _dataset(d: Path, train: dict, val: dict | None = None) -> Path:
    """``<d>/<NAME>.npz`` (a locomaze name, so the left-half filters take it) and its -val file."""
    d.mkdir(parents=True, exist_ok=True)
    np.savez(d / f"{NAME}.npz", **train)
    np.savez(d / f"{NAME}-val.npz", **(val if val is not None else train))
    return d / f"{NAME}.npz"


NO_TRANSITION = {
    "0 rows": (_rows(0), "has 0 trajectories (0 steps); need at least one trajectory of 2 or more steps"),
    "1 row": (_rows(1), "every trajectory has a single state (1 step, 1 trajectory): no transitions"),
    "every step terminal": (_rows(40, every_terminal=True),
                            "every trajectory has a single state (40 steps, 40 trajectories): no transitions"),
}
FILTERS = {"imbalance": ["--imbalance", "50"], "coverage": ["--coverage", "50"],
           "trajectories": ["--trajectories", "1"]}


def _refused_writing_nothing(capsys, tmp_path: Path, argv: list[str], expect: str) -> str:
    before = snapshot(tmp_path)
    line = refused(capsys, argv, expect, tmp_path)
    assert snapshot(tmp_path) == before, "a refused command wrote a file"
    assert not (tmp_path / "out").exists()
    return line


@pytest.mark.parametrize("case", list(NO_TRANSITION))
@pytest.mark.parametrize("split", ["train", "val"])
def test_data_info_refuses_a_file_without_a_transition(capsys, tmp_path, case, split):
    bad, expect = NO_TRANSITION[case]
    data = _dataset(tmp_path / "d", bad, arrays(40)) if split == "train" else _dataset(tmp_path / "d", arrays(40), bad)
    line = _refused_writing_nothing(capsys, tmp_path, ["data", "info", str(data)], expect)
    assert ("-val.npz" in line) == (split == "val")
    _refused_writing_nothing(capsys, tmp_path, ["data", "info", str(data), "--json"], expect)


@pytest.mark.parametrize("case", list(NO_TRANSITION))
@pytest.mark.parametrize("how", list(FILTERS))
def test_data_filter_refuses_a_file_without_a_transition(capsys, tmp_path, case, how):
    bad, expect = NO_TRANSITION[case]
    data = _dataset(tmp_path / "d", bad, arrays(40))
    _refused_writing_nothing(capsys, tmp_path, ["data", "filter", "--dataset", str(data), *FILTERS[how], "--out",
                                                str(tmp_path / "out")], expect)


def test_data_filter_refuses_a_val_file_without_a_transition(capsys, tmp_path):
    data = _dataset(tmp_path / "d", arrays(40), _rows(40, every_terminal=True))
    line = _refused_writing_nothing(capsys, tmp_path, ["data", "filter", "--dataset", str(data), "--trajectories",
                                                       "1", "--out", str(tmp_path / "out")],
                                    "every trajectory has a single state")
    assert "-val.npz" in line


@pytest.mark.parametrize("chunk", ["1000000000000", "21"])
def test_data_filter_refuses_a_chunk_longer_than_every_trajectory(capsys, tmp_path, chunk):
    """Trajectories of 20 steps: a chunk of 21 or 10^12 would make each trajectory one chunk."""
    data = _dataset(tmp_path / "d", arrays(40))
    _refused_writing_nothing(capsys, tmp_path, ["data", "filter", "--dataset", str(data), "--imbalance", "50",
                                                "--chunk", chunk, "--out", str(tmp_path / "out")],
                             f"--chunk {chunk} is longer than every trajectory of {NAME} (the longest has 20 steps); "
                             "give 1 to 20")


def test_a_chunk_of_the_longest_trajectory_still_filters(capsys, tmp_path):
    data = _dataset(tmp_path / "d", arrays(40))
    assert main(["data", "filter", "--dataset", str(data), "--coverage", "0", "--chunk", "20", "--out",
                 str(tmp_path / "out")]) == 0
    out = capsys.readouterr().out
    assert "candidate chunks removed" in out and (tmp_path / "out" / f"{NAME}-coverage0.npz").exists(), out


def test_a_dataset_with_a_transition_passes_info(capsys, tmp_path):
    """The smallest file that trains: one trajectory of two steps (its -val the same)."""
    two = {k: v[:2] for k, v in arrays(40).items()}
    two["terminals"] = np.array([False, True])
    data = _dataset(tmp_path / "d", two)
    assert main(["data", "info", str(data)]) == 0
    assert "2 steps, 1 trajectories" in capsys.readouterr().out


@pytest.mark.parametrize("chunk", [0, -3, True, 2.5])
def test_the_filter_function_refuses_a_chunk_that_is_not_a_positive_integer(tmp_path, chunk):
    """A chunk of 0 meant the family's k; from Python, as at the CLI, it is refused."""
    data = _dataset(tmp_path / "d", arrays(40))
    with pytest.raises(ProbeError, match="--chunk must be a whole number of steps"):
        filters.filter_dataset(dataset=data, kind="imbalance", percent=50, chunk=chunk, out=tmp_path / "out")
    assert not (tmp_path / "out").exists()
