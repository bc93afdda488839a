"""``probe neighbours`` and ``probe replay``: every unknown or bad option exits 2 with one line on
stderr, and nothing is written: no file is created in a fresh runs directory, and an earlier
run's outputs (replays, json, plot, embedding caches) are untouched, byte for byte and mtime."""

from __future__ import annotations

import hashlib

from probe.cli.main import main


def snapshot(root) -> dict:
    """{relative path: (sha256, mtime_ns)} of every file under ``root``."""
    return {str(p.relative_to(root)): (hashlib.sha256(p.read_bytes()).hexdigest(), p.stat().st_mtime_ns)
            for p in sorted(root.rglob("*")) if p.is_file()}


BAD_NEIGHBOURS = [
    (["--methods", "carl,foo"], "unknown method 'foo'"),
    (["--methods", "carl,carl"], "lists a method twice"),
    (["--methods", ","], "empty method list"),
    (["--top", "0"], "--top"),
    (["--top", "x"], "--top"),
    (["--references", "0"], "--references"),
    (["--references", "some"], "--references"),
    (["--bin", "0"], "--bin"),
    (["--bin", "many"], "--bin"),
    (["--fps", "0"], "--fps"),
    (["--fps", "nan"], "--fps"),
    (["--seed", "-1"], "--seed"),
    (["--serve", "0"], "--serve"),
    (["--serve", "70000"], "--serve"),
    (["--frobnicate"], "unrecognized arguments"),
    (["--reference", "moonwalk"], "unknown reference 'moonwalk'"),
    (["--reference", "index:x"], "needs an integer"),
    (["--reference", "index:99999"], "outside the dataset"),
    (["--reference", "index:119"], "last state"),
    (["--reference", "stand-up"], "no segment is labelled 'stand-up'"),  # data-dependent: refused before embedding
    (["--seed", "5"], "no trained 'carl' run (seed 5)"),
    (["--dataset", "/nonexistent/h.npz"], "h.npz"),
]


def _neighbours(humanoid_file, out, extra, methods="carl,random,oracle"):
    """The command line of a good run with ``extra`` appended (a later option wins over an earlier one)."""
    base = ["neighbours", "--dataset", str(humanoid_file), "--out", str(out), "--no-progress", "--no-video",
            "--methods", methods, "--top", "3", "--bin", "auto", "--references", "2"]
    if not any(a == "--reference" for a in extra):
        base += ["--reference", "fall"]
    if "--dataset" in extra:
        i = base.index("--dataset")
        del base[i:i + 2]
    return base + extra


def test_bad_options_exit_2_and_leave_earlier_outputs_untouched(humanoid_file, humanoid_runs, capsys):
    assert main(_neighbours(humanoid_file, humanoid_runs, [])) == 0
    capsys.readouterr()
    before = snapshot(humanoid_runs)
    assert any(p.endswith("neighbours.json") for p in before) and any(p.endswith("embeddings.npy") for p in before)
    for extra, message in BAD_NEIGHBOURS:
        assert main(_neighbours(humanoid_file, humanoid_runs, extra)) == 2, extra
        err = capsys.readouterr().err.strip()
        assert message in err and len(err.splitlines()) == 1, (extra, err)
        assert snapshot(humanoid_runs) == before, extra


def test_bad_options_write_nothing_in_a_fresh_directory(humanoid_file, tmp_path, capsys):
    """With only random and the oracle (no trained run needed), a refused reference or option
    creates nothing, not even the random encoder's embedding cache."""
    fresh = tmp_path / "fresh"
    fresh.mkdir()
    for extra, message in BAD_NEIGHBOURS:
        if extra == ["--seed", "5"]:
            continue  # random and the oracle need no trained run: a valid command here
        assert main(_neighbours(humanoid_file, fresh, extra, methods="random,oracle")) == 2, extra
        assert message in capsys.readouterr().err
        assert list(fresh.rglob("*")) == [], (extra, list(fresh.rglob("*")))
    # the carl run missing from a fresh directory: refused before random's cache is written
    assert main(_neighbours(humanoid_file, fresh, [])) == 2
    assert "no trained 'carl' run" in capsys.readouterr().err and list(fresh.rglob("*")) == []
    # a seed other than 0 writes beside seed 0's outputs, never over them
    assert main(_neighbours(humanoid_file, fresh, ["--seed", "5"], methods="random,oracle")) == 0
    found = sorted(p.relative_to(fresh).as_posix() for p in fresh.rglob("neighbours.json"))
    assert found == ["humanoidmaze-medium-navigate-v0/neighbours/fall-seed5/neighbours.json"], found


def test_replay_bad_options_write_nothing(humanoid_file, tmp_path, capsys):
    fresh = tmp_path / "fresh"
    fresh.mkdir()
    base = ["replay", "--dataset", str(humanoid_file), "--out", str(fresh), "--no-progress", "--no-video"]
    for extra in (["index:x"], ["fall"], ["index:99999"], ["index:3", "--k", "0"], ["index:3", "--fps", "-1"],
                  ["index:3", "--frobnicate"], ["index:119"]):
        assert main(base + extra) == 2, extra
        assert len(capsys.readouterr().err.strip().splitlines()) == 1
        assert list(fresh.rglob("*")) == [], extra
