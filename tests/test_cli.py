"""The CLI end to end on tiny data, and one test per kind of bad input (exit 2, one line, nothing lost)."""

import shutil
import subprocess
import sys

import numpy as np
import pytest

from probe.cli.main import main
from probe.core import io as pio
from probe.training.runs import load_checkpoint, read_metrics

TINY = ["--steps", "20", "--batch-size", "32", "--k", "10", "--no-progress"]


def run_err(capsys, argv):
    """Run the CLI in-process; return (exit code, stderr lines)."""
    rc = main(argv)
    err = [line for line in capsys.readouterr().err.splitlines() if line.strip()]
    return rc, err


def test_help_lists_every_subcommand():
    out = subprocess.run([sys.executable, "-m", "probe", "--help"], capture_output=True, text=True, check=True).stdout
    for command in ("data", "train-ablations"):
        assert command in out


def test_train_ablations_end_to_end_and_resume(tiny_runs, tiny_pointmaze, capsys, tmp_path):
    root = tiny_runs / tiny_pointmaze.name.removesuffix(".npz")
    for method in ("carl", "single-action-carl", "multi-action-idm", "single-action-idm"):
        run = root / method / "seed0"
        assert {p.name for p in run.iterdir()} >= {"config.json", "checkpoint.pt", "metrics.jsonl"}
    # a longer request resumes one method from its checkpoint (in a copy: the fixture is shared)
    runs = tmp_path / "runs"
    shutil.copytree(tiny_runs, runs)
    rc = main(["train-ablations", "--dataset", str(tiny_pointmaze), "--methods", "carl", "--out", str(runs),
               "--steps", "70", "--batch-size", "64", "--k", "10", "--no-progress"])
    out = capsys.readouterr().out
    run = runs / root.name / "carl" / "seed0"
    assert rc == 0 and "carl" in out and load_checkpoint(run / "checkpoint.pt")["step"] == 70
    steps = [r["step"] for r in read_metrics(run / "metrics.jsonl", 1 << 62)]
    assert steps[0] == 0 and steps[-1] == 70 and 60 in steps  # resumed at the fixture's 60 steps
    assert load_checkpoint(runs / root.name / "single-action-idm" / "seed0" / "checkpoint.pt")["step"] == 60


def test_data_info_prints_facts(tiny_pointmaze, capsys):
    assert main(["data", "info", str(tiny_pointmaze)]) == 0
    out = capsys.readouterr().out
    assert "1800 steps, 6 trajectories" in out and "generated" in out and pio.sha256_file(tiny_pointmaze) in out


def test_console_script_exit_code_and_one_line_error():
    exe = shutil.which("probe") or str(__import__("pathlib").Path(sys.executable).parent / "probe")
    res = subprocess.run([exe, "train-ablations", "--env", "nosuchmaze"], capture_output=True, text=True)
    assert res.returncode == 2
    assert res.stderr.strip().count("\n") == 0 and "unknown env" in res.stderr and "Traceback" not in res.stderr


def test_unknown_method(capsys, tiny_pointmaze):
    rc, err = run_err(capsys, ["train-ablations", "--dataset", str(tiny_pointmaze), "--methods", "carl,byol"] + TINY)
    assert rc == 2 and len(err) == 1 and "unknown method 'byol'" in err[0]


def test_missing_dataset_that_cannot_be_generated(capsys):
    rc, err = run_err(capsys, ["train-ablations", "--env", "antmaze"] + TINY)
    assert (rc == 2 and len(err) == 1 and "no dataset 'antmaze-medium-navigate-v0'" in err[0]
            and "cannot generate" in err[0])


def test_missing_dataset_file(capsys, tmp_path):
    rc, err = run_err(capsys, ["train-ablations", "--dataset", str(tmp_path / "nope.npz")] + TINY)
    assert rc == 2 and "not found" in err[0]


def _write(path, **arrays):
    np.savez(path, **arrays)
    return path


def _arrays(n=40):
    term = np.zeros(n, bool)
    term[[19, 39]] = True
    return dict(observations=np.random.rand(n, 2).astype(np.float32), actions=np.random.rand(n, 2).astype(np.float32),
                terminals=term)


@pytest.mark.parametrize("case, message", [
    ("missing_key", "missing keys ['actions']"),
    ("wrong_shape", "actions has 39 rows"),
    ("nan", "non-finite"),
    ("truncated", "not a readable npz"),
])
def test_bad_npz(capsys, tmp_path, case, message):
    arrays = _arrays()
    path = tmp_path / "bad.npz"
    if case == "missing_key":
        del arrays["actions"]
    elif case == "wrong_shape":
        arrays["actions"] = arrays["actions"][:-1]
    elif case == "nan":
        arrays["observations"][5, 1] = np.nan
    _write(path, **arrays)
    if case == "truncated":
        path.write_bytes(path.read_bytes()[:-100])
    before = path.read_bytes()
    rc, err = run_err(capsys, ["train-ablations", "--dataset", str(path), "--out", str(tmp_path / "runs")] + TINY)
    assert rc == 2 and len(err) == 1 and message in err[0], err
    assert path.read_bytes() == before


def test_k_longer_than_every_trajectory(capsys, tmp_path):
    path = _write(tmp_path / "short.npz", **_arrays())
    rc, err = run_err(capsys, ["train-ablations", "--dataset", str(path), "--out", str(tmp_path / "r"),
                               "--steps", "5", "--batch-size", "4", "--k", "50", "--no-progress"])
    assert rc == 2 and len(err) == 1 and "longer than every trajectory" in err[0]


def test_corrupt_and_mismatched_checkpoint_are_refused_and_kept(capsys, tmp_path, tiny_pointmaze):
    out = tmp_path / "runs"
    argv = ["train-ablations", "--dataset", str(tiny_pointmaze), "--methods", "carl", "--out", str(out)]
    assert main(argv + TINY) == 0
    ckpt = out / tiny_pointmaze.name.removesuffix(".npz") / "carl" / "seed0" / "checkpoint.pt"
    good = ckpt.read_bytes()
    # mismatched: same run directory, another k
    rc, err = run_err(capsys, argv + ["--steps", "40", "--batch-size", "32", "--k", "5", "--no-progress"])
    assert rc == 2 and len(err) == 1 and "other settings" in err[0] and "k: 10" in err[0]
    assert ckpt.read_bytes() == good
    # corrupt: a truncated checkpoint file
    ckpt.write_bytes(good[: len(good) // 2])
    rc, err = run_err(capsys, argv + ["--steps", "40", "--batch-size", "32", "--k", "10", "--no-progress"])
    assert rc == 2 and len(err) == 1 and "corrupt checkpoint" in err[0]
    assert ckpt.read_bytes() == good[: len(good) // 2]
