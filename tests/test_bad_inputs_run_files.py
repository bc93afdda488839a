"""Bad input, run-directory files: the row of cases x commands beside tests/test_bad_inputs.py.

A run directory is user data as much as a dataset is: every file probe reads or writes in one (``.lock``,
``checkpoint.pt``, ``config.json``, ``metrics.jsonl``, the embedding cache, eval and sweep records) may be a
symlink, a FIFO, ``/dev/zero``, a directory or garbage. Every case asserts README's promise: exit 2, one
stderr line naming the file and the problem, no traceback, and every file already there (a symlink's target
included) byte-identical afterwards. The cases that could hang or fill memory if a check were missing (a FIFO,
``/dev/zero``) run in a child process under a 4 GiB address-space limit and a timeout.
"""

from __future__ import annotations

import os
import resource
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
import test_bad_inputs
from test_bad_inputs import TRAIN, TRAIN_A, _cli, _env, refused, snapshot

from probe.core import io as pio
from probe.core.errors import ProbeError

ROOT = Path(__file__).resolve().parent.parent
fast, small = test_bad_inputs.fast, test_bad_inputs.small  # its fixtures: the FAST settings (autouse), the small runs
CHILD_MEMORY = 4 << 30  # bytes of address space a child may map: /dev/zero read to the end would pass it
CHILD_TIMEOUT = 120  # seconds: a FIFO opened for reading blocks forever


def _limit_memory() -> None:
    resource.setrlimit(resource.RLIMIT_AS, (CHILD_MEMORY, CHILD_MEMORY))


def _clear(path: Path) -> Path:
    """``path`` with whatever was there removed (the fixture's runs leave their ``.lock`` files)."""
    if path.is_symlink() or path.is_file():
        path.unlink()
    return path


def _victim(tmp: Path, path: Path) -> Path:
    """A file outside the run, holding the bytes of ``path`` (or a marker), that ``path`` becomes a symlink to."""
    victim = tmp / f"victim-{path.name}"
    victim.write_bytes(path.read_bytes() if path.is_file() else b"precious, not probe's\n")
    _clear(path).symlink_to(victim)
    return victim


def _fifo(tmp: Path, path: Path) -> None:
    os.mkfifo(_clear(path))


def _dev_zero(tmp: Path, path: Path) -> None:
    _clear(path).symlink_to("/dev/zero")


def _directory(tmp: Path, path: Path) -> None:
    _clear(path).mkdir()


def _text(payload: bytes):
    """A case that writes ``payload`` over the file."""
    def make(tmp: Path, path: Path) -> None:
        _clear(path).write_bytes(payload)

    return make


# What a case puts at the file's place: case -> (tmp, path) -> None; and the words of its one stderr line.
MAKERS = {"symlink": _victim, "fifo": _fifo, "dev_zero": _dev_zero, "directory": _directory,
          "binary": _text(b"\xff\xfe\x00\x80 garbage \x9c\n"), "json_list": _text(b"[1, 2]\n"),
          "string_step": _text(b'{"step": "2", "train_loss": 1.0}\n')}
SAYS = {"symlink": "is a symlink", "fifo": "is a FIFO", "dev_zero": "is a symlink", "directory": "is a directory",
        "binary": "is not UTF-8 text", "json_list": "line 1 is a JSON list, not an object",
        "string_step": "has step '2', not a non-negative integer"}
HANGS = {"fifo", "dev_zero"}  # without the check these block or read until MemoryError: a child process

# (file in the run directory, case) rows for train-ablations and train (both resume the run through resume_run).
TRAIN_ROWS = [(".lock", "symlink"), (".lock", "directory"), (".lock", "fifo"),
              ("checkpoint.pt", "symlink"), ("checkpoint.pt", "directory"), ("checkpoint.pt", "fifo"),
              ("checkpoint.pt", "dev_zero"),
              ("config.json", "symlink"), ("config.json", "directory"), ("config.json", "fifo"),
              ("config.json", "dev_zero"), ("config.json", "binary"),
              ("metrics.jsonl", "symlink"), ("metrics.jsonl", "directory"), ("metrics.jsonl", "fifo"),
              ("metrics.jsonl", "dev_zero"), ("metrics.jsonl", "binary"), ("metrics.jsonl", "json_list"),
              ("metrics.jsonl", "string_step")]
# The child-process rows of probe train are slow (a child imports torch, ~3 s): train-ablations' rows run the same
# resume_run in the fast suite.
TRAIN_PARAMS = [pytest.param(command, name, case, id=f"{name}-{case}-{command}",
                             marks=[pytest.mark.slow] if command == "train" and case in {"fifo", "dev_zero"} else [])
                for command in ("train-ablations", "train") for name, case in TRAIN_ROWS]


def _run_copy(small: dict, tmp: Path, command: str) -> tuple[Path, Path, list[str]]:
    """A copy of the fixture's runs for ``command``: (out, the run directory, argv resuming it to 4 steps)."""
    if command == "train-ablations":
        out = tmp / "runs"
        shutil.copytree(small["runs"], out)
        run = out / small["name"] / "carl" / "seed0"
        argv = ["train-ablations", "--dataset", str(small["data"]), "--out", str(out), *TRAIN_A[:2], "--steps", "4",
                *TRAIN_A[4:]]
    else:
        out = tmp / "agents"
        shutil.copytree(small["agents"], out)
        run = out / small["name"] / "hgcbc" / "seed0"
        argv = ["train", "--dataset", str(small["data"]), "--out", str(out), *TRAIN[:2], "--steps", "4", *TRAIN[4:]]
    return out, run, argv


def refused_in_child(argv: list[str], expect: str, *watch: Path) -> str:
    """:func:`test_bad_inputs.refused` in a child process under a memory limit and a timeout."""
    before = snapshot(*watch)
    proc = subprocess.run(_cli(*argv), capture_output=True, text=True, env=_env(), cwd=ROOT, timeout=CHILD_TIMEOUT,
                          preexec_fn=_limit_memory)
    err = [line for line in proc.stderr.splitlines() if line.strip()]
    assert proc.returncode == 2, (proc.returncode, err[-5:])
    assert len(err) == 1, err
    assert "Traceback" not in err[0] and expect in err[0], err
    assert {k: v for k, v in snapshot(*watch).items() if k in before} == before, "a file already there was changed"
    return err[0]


def _refuse(capsys, argv: list[str], case: str, path: Path, *watch: Path) -> str:
    """The row's CLI run, in a child process for the cases that could hang; its one stderr line names ``path``."""
    expect = f"{path} {SAYS[case]}" if case in ("symlink", "fifo", "dev_zero", "directory") else SAYS[case]
    if case in HANGS:
        return refused_in_child(argv, expect, *watch)
    return refused(capsys, argv, expect, *watch)


@pytest.mark.parametrize("command, name, case", TRAIN_PARAMS)
def test_bad_run_file(capsys, tmp_path, small, command, name, case):
    """Each bad file in a run directory that is resumed: refused in one line; nothing (no symlink target) changed."""
    out, run, argv = _run_copy(small, tmp_path, command)
    path = run / name
    victim = MAKERS[case](tmp_path, path)
    _refuse(capsys, argv, case, path, out, tmp_path)
    if victim is not None:
        assert path.is_symlink() and os.readlink(path) == str(victim)


def test_symlinked_lock_of_a_new_run_leaves_its_target(capsys, tmp_path, small):
    """Issue 30 §1: a .lock symlink in a run directory with nothing else in it (a first run) never writes its target."""
    out = tmp_path / "runs"
    run = out / small["name"] / "carl" / "seed0"
    run.mkdir(parents=True)
    victim = _victim(tmp_path, run / ".lock")
    refused(capsys, ["train-ablations", "--dataset", str(small["data"]), "--out", str(out), *TRAIN_A],
            f"{run / '.lock'} is a symlink", tmp_path)
    assert victim.read_bytes() == b"precious, not probe's\n"
    assert sorted(p.name for p in run.iterdir()) == [".lock"]


# (file, case) rows for probe eval: what it writes is checked before any episode runs.
EVAL_ROWS = [("eval.json", "symlink"), ("eval.json", "directory"), ("eval.json", "fifo")]


@pytest.mark.parametrize("name, case", EVAL_ROWS, ids=[f"{n}-{c}" for n, c in EVAL_ROWS])
def test_bad_eval_file(capsys, tmp_path, small, name, case):
    """An eval file that is a symlink or not a regular file: probe eval refuses it before evaluating."""
    out, run, _ = _run_copy(small, tmp_path, "train")
    path = run / name
    victim = MAKERS[case](tmp_path, path)
    _refuse(capsys, ["eval", str(run), "--episodes", "1", "--no-progress"], case, path, out, tmp_path)
    if victim is not None:
        assert os.readlink(path) == str(victim)


# The embedding cache and the sweep records, read at the library level (the commands that read them need a
# humanoid dataset or Ray): a child process reads each path given and prints one line per refusal.
_CHILD_READ = """import sys
from pathlib import Path
from probe.core.errors import ProbeError
from probe.experiments.sweep import _read_record
from test_bad_inputs_run_files import _embed
for arg in sys.argv[2:]:
    try:
        path = Path(arg)
        _embed(path.parent, Path(sys.argv[1])) if path.name.startswith('embeddings') else _read_record(path)
    except ProbeError as exc:
        print(exc, file=sys.stderr)
"""


def _embed(run: Path, data: Path) -> None:
    """Embed the run's segments through its cache (what probe neighbours does)."""
    from probe.analysis.embed import run_embeddings
    from probe.data import datasets

    run_embeddings(run, datasets.load_dataset(data), "0" * 64, progress=False)


CACHE_ROWS = [("embeddings.npy", "symlink"), ("embeddings.npy", "directory"), ("embeddings.json", "symlink"),
              ("embeddings.json", "directory")]


@pytest.mark.parametrize("name, case", CACHE_ROWS, ids=[f"{n}-{c}" for n, c in CACHE_ROWS])
def test_bad_embedding_cache(tmp_path, small, name, case):
    """An embedding cache file that is a symlink or a directory: refused before embedding; nothing changed."""
    out, run, _ = _run_copy(small, tmp_path, "train-ablations")
    path = run / name
    victim = MAKERS[case](tmp_path, path)
    before = snapshot(out, tmp_path)
    with pytest.raises(ProbeError) as refusal:
        _embed(run, small["data"])
    assert str(refusal.value).startswith(f"{path} {SAYS[case]}") and "\n" not in str(refusal.value)
    assert snapshot(out, tmp_path) == before
    assert sorted(p.name for p in run.iterdir()) == sorted([".lock", "checkpoint.pt", "config.json", "metrics.jsonl",
                                                            name]), "a cache file was written"
    if victim is not None:
        assert os.readlink(path) == str(victim)


def test_fifo_and_dev_zero_caches_and_sweep_records_are_refused_in_a_child(tmp_path, small):
    """A FIFO or /dev/zero as embeddings.npy / embeddings.json, trial.json or eval_step<N>.json: one refusal each,
    in a child process under the memory limit (without the checks the reads block or fill memory)."""
    paths = []
    for i, (name, maker) in enumerate([("embeddings.npy", _fifo), ("embeddings.json", _dev_zero),
                                       ("trial.json", _fifo), ("eval_step4.json", _fifo),
                                       ("trial.json", _dev_zero)]):
        out, run, _ = _run_copy(small, tmp_path / str(i), "train-ablations")
        maker(tmp_path, run / name)
        paths.append(run / name)
    proc = subprocess.run([os.sys.executable, "-c", _CHILD_READ, str(small["data"]), *map(str, paths)],
                          capture_output=True, text=True, env=dict(_env(), PYTHONPATH=f"{ROOT}:{ROOT / 'tests'}"),
                          cwd=ROOT, timeout=CHILD_TIMEOUT, preexec_fn=_limit_memory)
    said = ["is a FIFO", "is a symlink", "is a FIFO", "is a FIFO", "is a symlink"]
    assert proc.returncode == 0, proc.stderr[-2000:]
    lines = proc.stderr.splitlines()
    assert len(lines) == len(paths) and all(line.startswith(f"{p} {w}") for line, p, w in zip(lines, paths, said)), \
        lines


@pytest.mark.parametrize("payload", (b"[1, 2]", b"{\"status\": \"do", b"\xff\xfe garbage"),
                         ids=("list", "torn", "binary"))
def test_sweep_record_that_is_not_an_object(tmp_path, payload):
    """A torn or non-object record is no record (the trial redoes that part); one that is not text is refused."""
    from probe.experiments.sweep import _read_record

    path = tmp_path / "trial.json"
    path.write_bytes(payload)
    if payload.startswith(b"\xff"):
        with pytest.raises(ProbeError, match="is not UTF-8 text"):
            _read_record(path)
    else:
        assert _read_record(path) is None
    assert path.read_bytes() == payload


# ---------------------------------------------------------------- the opener itself

def test_atomic_write_refuses_a_symlinked_destination_and_keeps_its_target(tmp_path):
    """os.replace would put the new file in place of the symlink: refused, the link and its target as they were."""
    target = tmp_path / "target.json"
    target.write_text("{}")
    link = tmp_path / "config.json"
    link.symlink_to(target)
    with pytest.raises(ProbeError, match="config.json is a symlink"):
        pio.write_json_atomic(link, {"a": 1})
    assert link.is_symlink() and target.read_text() == "{}"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["config.json", "target.json"]  # no temp file left


def test_read_bytes_bounded_refuses_a_file_over_its_cap(tmp_path):
    """A regular file bigger than its cap is refused from its size, before it is read."""
    path = tmp_path / "metrics.jsonl"
    path.write_bytes(b"x" * 100)
    assert pio.read_bytes_bounded(path, 100) == b"x" * 100
    with pytest.raises(ProbeError, match="holds 100 bytes, more than the 99"):
        pio.read_bytes_bounded(path, 99)


def test_open_regular_creates_without_following(tmp_path):
    """O_CREAT on a missing name makes a regular file; a dangling symlink is refused, not created through."""
    fd = pio.open_regular(tmp_path / ".lock", os.O_RDWR | os.O_CREAT)
    os.close(fd)
    assert (tmp_path / ".lock").is_file()
    dangling = tmp_path / "dangling"
    dangling.symlink_to(tmp_path / "made-through-the-link")
    with pytest.raises(ProbeError, match="is a symlink"):
        pio.open_regular(dangling, os.O_RDWR | os.O_CREAT)
    assert not (tmp_path / "made-through-the-link").exists()


def test_recordings_never_write_through_a_symlink(tmp_path):
    """The .rrd, .mp4 and .png writers go through one atomic path: a symlinked destination is refused with its
    target unchanged, and a symlink planted at the temp name the writers once used is not written through."""
    from viz.render import write_mp4
    from viz.rrd_file import atomic_recording

    target = tmp_path / "precious.txt"
    target.write_bytes(b"precious, not probe's\n")
    for name in ("x.rrd", "x.mp4"):
        (tmp_path / name).symlink_to(target)
    with pytest.raises(ProbeError, match="x.rrd is a symlink"):
        with atomic_recording(tmp_path / "x.rrd", "test"):
            pass
    rows = [[{"qpos": np.zeros((2, 28)), "label": "a", "color": (255, 0, 0)}]]
    with pytest.raises(ProbeError, match="x.mp4 is a symlink"):
        write_mp4(tmp_path / "x.mp4", rows, fps=10, tile=(32, 32))
    (tmp_path / ".y.rrd.tmp").symlink_to(target)  # the fixed temp name of the writers before
    with atomic_recording(tmp_path / "y.rrd", "test") as rec:
        rec.log("p", __import__("rerun").Points3D([[0, 0, 0]]))
    assert target.read_bytes() == b"precious, not probe's\n" and (tmp_path / "y.rrd").stat().st_size > 0
    assert not [p for p in tmp_path.iterdir() if p.name.endswith((".tmp", ".tmp.mp4")) and not p.is_symlink()]
