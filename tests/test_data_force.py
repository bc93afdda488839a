"""probe data generate: a non-default generation under the default name in a default data
directory is refused (one line, exit 2, nothing written or replaced) unless --force."""

import json
import shutil

import numpy as np
import pytest

from probe.cli.main import main
from probe.core import io as pio
from probe.data import datasets
from probe.data.generate import humanoid, pointmaze

NAME = "pointmaze-medium-navigate-v0"
SMALL = ["--episodes", "2", "--episode-steps", "50", "--no-progress"]


def refused(capsys, argv) -> str:
    """Run the CLI; assert exit 2 with a one-line error and return it."""
    rc = main(argv)
    err = [line for line in capsys.readouterr().err.splitlines() if line.strip()]
    assert rc == 2 and len(err) == 1, err
    return err[0]


def snapshot(directory):
    """{relative path: (sha256, mtime_ns)} of every file under a directory."""
    return {str(p.relative_to(directory)): (pio.sha256_file(p), p.stat().st_mtime_ns)
            for p in sorted(directory.rglob("*")) if p.is_file()}


@pytest.fixture
def data_dir(tmp_path, monkeypatch, tiny_pointmaze):
    """A default data directory ($PROBE_DATA) holding a dataset under the default name."""
    d = tmp_path / "probe-data"
    d.mkdir()
    for src in (tiny_pointmaze, datasets.val_path_for(tiny_pointmaze), datasets.metadata_path(tiny_pointmaze)):
        shutil.copy2(src, d / src.name.replace(tiny_pointmaze.name.removesuffix(".npz"), NAME))
    monkeypatch.setenv("PROBE_DATA", str(d))
    return d


def test_non_default_generation_into_the_default_directory_is_refused_and_nothing_changes(capsys, data_dir):
    before = snapshot(data_dir)
    msg = refused(capsys, ["data", "generate", "pointmaze", "--episodes", "12", "--no-progress"])
    assert "--episodes 12, default 1000" in msg and str(data_dir) in msg and "--force" in msg and "--out" in msg
    assert snapshot(data_dir) == before
    # the same directory named with --out, or a seed of its own, is the same case
    msg = refused(capsys, ["data", "generate", "pointmaze", "--out", str(data_dir), "--seed", "3", "--no-progress"])
    assert "--seed 3, default 0" in msg
    assert snapshot(data_dir) == before


def test_refused_into_an_empty_default_directory_and_ogbenchs(capsys, tmp_path, monkeypatch):
    empty = tmp_path / "empty"
    empty.mkdir()
    monkeypatch.setenv("PROBE_DATA", str(empty))
    refused(capsys, ["data", "generate", "pointmaze", *SMALL])
    # the humanoid generator would make its resumable .work directory first: refused before that
    msg = refused(capsys, ["data", "generate", "humanoidmaze", "--episodes", "2", "--no-progress"])
    assert "2 train episodes, default 30" in msg
    assert not any(empty.iterdir())
    ogbench = tmp_path / "home" / ".ogbench" / "data"
    ogbench.mkdir(parents=True)
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    refused(capsys, ["data", "generate", "pointmaze", "--out", str(ogbench), *SMALL])
    assert not any(ogbench.iterdir())


def test_force_replaces_the_default_and_commands_then_see_it(capsys, data_dir):
    assert main(["data", "generate", "pointmaze", *SMALL, "--force"]) == 0
    capsys.readouterr()
    meta = json.loads((data_dir / f"{NAME}.meta.json").read_text())
    assert meta["params"]["episodes"] == 2 and meta["params"]["episode_steps"] == 50
    ref = datasets.find_dataset("pointmaze")
    assert ref.train_path == data_dir / f"{NAME}.npz"
    with np.load(ref.train_path) as raw:
        assert len(raw["terminals"]) == 100 and int(raw["terminals"].sum()) == 2
    assert main(["data", "info", "pointmaze"]) == 0
    assert "100 steps, 2 trajectories" in capsys.readouterr().out


def test_another_directory_needs_no_force(capsys, tmp_path, data_dir):
    before = snapshot(data_dir)
    out = tmp_path / "small"
    out.mkdir()
    assert main(["data", "generate", "pointmaze", "--out", str(out), *SMALL]) == 0
    assert (out / f"{NAME}.npz").exists() and snapshot(data_dir) == before


def test_default_options_are_not_changes():
    assert pointmaze.changed_options(seed=0) == []
    assert pointmaze.changed_options(seed=0, episodes=1000, episode_steps=1001) == []
    assert pointmaze.changed_options(seed=0, episodes=12) == ["--episodes 12, default 1000"]
    # the humanoid default is the shipped sample's: 30 train episodes of 1001 steps, seed 0
    assert humanoid.changed_options(seed=0) == []
    assert humanoid.changed_options(seed=0, episodes=30) == humanoid.changed_options(seed=0, transitions=30_000) == []
    assert humanoid.changed_options(seed=0, transitions=3000) == ["--transitions 3000: 3 train episodes, default 30"]
    assert humanoid.changed_options(seed=1) == ["--seed 1, default 0"]
