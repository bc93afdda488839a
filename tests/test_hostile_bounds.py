"""Hostile inputs that would make probe allocate far more than the file holds: each is refused from what its
directory or headers say, before the allocation, in one line (exit 2), with every file already there kept.

The memory rows run the CLI (or the loader) in a child process that records its own peak RSS
(``getrusage(RUSAGE_SELF)``, written at exit), under the 4 GiB address-space limit the other child rows use: the
assertion is on memory, never on time.
"""

from __future__ import annotations

import io
import json
import os
import resource
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest
import torch
from test_bad_inputs import NAME, TRAIN_A, arrays, refused, small_carl_run, snapshot

from probe.analysis.neighbours import search as searching
from probe.cli.main import main
from probe.core.errors import ProbeError
from probe.training.runs import load_checkpoint

ROOT = Path(__file__).resolve().parent.parent
MiB = 1 << 20
# The child's code: run ``main`` (or ``load_checkpoint``) and write its peak RSS in KiB to argv[1] at exit. The peak is
# VmHWM, the high-water mark of the child's own address space: ru_maxrss would also count the pages the child shared
# with the (large) test process between fork and exec.
_PEAK = ("import atexit, sys; atexit.register(lambda: open(sys.argv[1], 'w').write(next(line.split()[1] for line in "
         "open('/proc/self/status') if line.startswith('VmHWM'))))\n")
_CLI = _PEAK + "from probe.cli.main import main; sys.exit(main(sys.argv[2:]))"
_LOAD = _PEAK + ("from probe.core.errors import ProbeError; from probe.training.runs import load_checkpoint\n"
                 "try:\n    load_checkpoint(sys.argv[2])\nexcept ProbeError as exc:\n"
                 "    print(exc, file=sys.stderr); sys.exit(2)")


def _limit_memory():
    resource.setrlimit(resource.RLIMIT_AS, (4 << 30, 4 << 30))


def in_child(code: str, args: list[str], tmp_path: Path) -> tuple[int, list[str], int]:
    """(exit code, non-empty stderr lines, peak RSS in bytes) of ``code`` run with ``args`` in a child process
    under a 4 GiB address-space limit."""
    peak_file = tmp_path / "peak.txt"
    proc = subprocess.run([sys.executable, "-c", code, str(peak_file), *args], capture_output=True, text=True,
                          timeout=300, env=dict(os.environ, PYTHONPATH=str(ROOT)), cwd=ROOT,
                          preexec_fn=_limit_memory)
    peak = int(peak_file.read_text()) * 1024 if peak_file.exists() else -1
    return proc.returncode, [line for line in proc.stderr.splitlines() if line.strip()], peak


def zip_bomb(path: Path, rows: int) -> Path:
    """A consistent pointmaze dataset of ``rows`` zero rows (one trajectory, its terminal set), each member deflated
    as it is written: 33 bytes a row uncompressed, a few hundred times fewer in the file."""
    members = (("observations", "<f4", (rows, 2)), ("actions", "<f4", (rows, 2)), ("terminals", "|b1", (rows,)),
               ("qpos", "<f4", (rows, 2)), ("qvel", "<f4", (rows, 2)))
    zeros = bytes(4 * MiB)
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED, compresslevel=1) as z:
        for key, descr, shape in members:
            header = io.BytesIO()
            np.lib.format.write_array_header_1_0(header, {"descr": descr, "fortran_order": False, "shape": shape})
            left = np.dtype(descr).itemsize * int(np.prod(shape)) - (key == "terminals")
            with z.open(f"{key}.npy", "w", force_zip64=True) as member:
                member.write(header.getvalue())
                while left > 0:
                    member.write(zeros[:min(left, len(zeros))])
                    left -= len(zeros)
                if key == "terminals":
                    member.write(b"\x01")
    return path


@pytest.mark.parametrize("command", ("data-info", "train-ablations"))
def test_zip_bomb_dataset_is_refused_from_its_headers_within_the_memory_limit(tmp_path, command):
    """2.2 GB of arrays in a file of a few MB, under a 4 GiB address-space limit: the headers' total (twice, for
    the loaded copies) is beyond what the process may still map, so it is refused before any member is read."""
    d = tmp_path / "data"
    d.mkdir()
    path = zip_bomb(d / f"{NAME}.npz", 67_000_000)
    assert path.stat().st_size < 16 * MiB
    out = tmp_path / "out"
    argv = (["data", "info", str(path)] if command == "data-info" else
            ["train-ablations", "--dataset", str(path), "--out", str(out), *TRAIN_A])
    before = snapshot(d)
    rc, err, peak = in_child(_CLI, argv, tmp_path)
    assert rc == 2 and len(err) == 1 and "Traceback" not in err[0], err
    assert "GiB to load, more than the" in err[0] and "memory available" in err[0], err
    assert peak < 1 << 30, f"peak RSS {peak / MiB:.0f} MiB"
    assert snapshot(d) == before and not out.exists()


def test_available_memory_is_bounded_by_the_address_space_limit(tmp_path):
    """Under RLIMIT_AS the memory a load may use is the limit less what the process maps, not the machine's."""
    code = _PEAK + "from probe.data.datasets import available_memory; print(available_memory())"
    proc = subprocess.run([sys.executable, "-c", code, str(tmp_path / "peak.txt")], capture_output=True, text=True,
                          timeout=120, env=dict(os.environ, PYTHONPATH=str(ROOT)), preexec_fn=_limit_memory)
    assert proc.returncode == 0, proc.stderr
    assert 0 < int(proc.stdout.strip()) < 4 << 30


@pytest.fixture(scope="module")
def trained(tmp_path_factory) -> dict:
    """A small dataset and one carl run trained on it for two steps."""
    return small_carl_run(tmp_path_factory.mktemp("bounds"))


def _copy_runs(trained: dict, tmp_path: Path) -> tuple[Path, Path]:
    import shutil

    out = tmp_path / "runs"
    shutil.copytree(trained["runs"], out)
    return out, out / NAME / "carl" / "seed0" / "checkpoint.pt"


def rezip(path: Path, replace: dict | None = None, compression=zipfile.ZIP_DEFLATED) -> None:
    """Rewrite the zip ``path`` with every member compressed with ``compression``; ``replace``: member name ->
    a function writing that member's new bytes into an open member stream."""
    with zipfile.ZipFile(path) as z:
        members = [(info.filename, z.read(info)) for info in z.infolist()]
    with zipfile.ZipFile(path, "w", compression, compresslevel=1) as z:
        for name, payload in members:
            with z.open(name, "w", force_zip64=True) as member:
                (replace or {}).get(name, lambda m, p=payload: m.write(p))(member)


def test_compressed_checkpoint_is_refused_through_the_cli(capsys, tmp_path, trained):
    """A checkpoint whose members are deflated (torch.save never compresses; torch would inflate them): refused
    from the zip directory when a run resumes, the run kept as it was."""
    out, ckpt = _copy_runs(trained, tmp_path)
    rezip(ckpt)
    refused(capsys, ["train-ablations", "--dataset", str(trained["data"]), "--out", str(out), *TRAIN_A],
            "is compressed (zip method 8)", out)


def test_checkpoint_bomb_is_refused_before_it_is_inflated(tmp_path, trained):
    """A checkpoint of a few MB whose weights record inflates to 2 GiB: refused from its zip directory, the
    child's peak RSS far below what loading it would take."""
    ckpt = tmp_path / "checkpoint.pt"
    ckpt.write_bytes((trained["run"] / "checkpoint.pt").read_bytes())
    with zipfile.ZipFile(ckpt) as z:
        record = next(i.filename for i in z.infolist() if "/data/" in i.filename)

    def zeros(member, size=2 << 30, chunk=bytes(4 * MiB)):
        for _ in range(size // len(chunk)):
            member.write(chunk)

    rezip(ckpt, {record: zeros})
    assert ckpt.stat().st_size < 32 * MiB
    rc, err, peak = in_child(_LOAD, [str(ckpt)], tmp_path)
    assert rc == 2 and len(err) == 1 and "is compressed" in err[0], err
    assert peak < 1 << 30, f"peak RSS {peak / MiB:.0f} MiB"


def test_stored_member_claiming_more_than_the_file_is_refused(tmp_path, trained):
    """A stored member whose directory entry claims more bytes than the whole file holds."""
    ckpt = tmp_path / "checkpoint.pt"
    raw = bytearray((trained["run"] / "checkpoint.pt").read_bytes())
    with zipfile.ZipFile(io.BytesIO(bytes(raw))) as z:
        start = z.start_dir
    assert raw[start:start + 4] == b"PK\x01\x02"
    raw[start + 24:start + 28] = (len(raw) * 10).to_bytes(4, "little")  # the first member's uncompressed size
    ckpt.write_bytes(bytes(raw))
    with pytest.raises(ProbeError, match="corrupt checkpoint .* claims"):
        load_checkpoint(ckpt)


def test_sparse_metadata_file_is_refused_unread(capsys, tmp_path):
    """A 5 GB sparse ``<dataset>.meta.json`` beside a good dataset: refused from its size, not read whole."""
    d = tmp_path / "data"
    d.mkdir()
    np.savez(d / f"{NAME}.npz", **arrays())
    meta = d / f"{NAME}.meta.json"
    with open(meta, "wb") as f:
        f.truncate(5 << 30)
    refused(capsys, ["data", "info", str(d / f"{NAME}.npz")], "more than the 67108864 probe reads", d)


def test_metadata_file_within_the_cap_still_reads(capsys, tmp_path):
    """A small metadata file is read as before: its source shows in data info."""
    d = tmp_path / "data"
    d.mkdir()
    np.savez(d / f"{NAME}.npz", **arrays())
    (d / f"{NAME}.meta.json").write_text(json.dumps({"source": "generated", "note": "hand-made"}))
    capsys.readouterr()
    assert main(["data", "info", str(d / f"{NAME}.npz")]) == 0
    assert "hand-made" in capsys.readouterr().out


@pytest.mark.parametrize("option", [10**9, 10**6, 41])
def test_bin_beyond_the_segments_is_one_bin_of_every_segment(option):
    """``--bin`` within its cap but beyond the dataset's segments is one bin of them all: the search pads to
    that size, not to 10^9 rows."""
    n = 40
    size = searching.resolve_bin(str(option), n, 3, 5)
    assert size == n and searching.n_bins(n, size) == 1
    sims = np.linspace(0, 1, n)
    rows, vals = searching.best_per_bin(sims, size)
    assert rows.tolist() == [n - 1] and vals.tolist() == [1.0]


def test_bin_within_the_segments_is_kept():
    """A bin smaller than the dataset is the one asked for, and auto is unchanged."""
    assert searching.resolve_bin("7", 40, 3, 5) == 7
    assert searching.resolve_bin("auto", 10_000, 3, 5) == searching.auto_bin(10_000, 3, 5)


def test_checkpoint_saved_by_torch_still_loads(trained):
    """The zip-directory check accepts what torch.save writes (every member stored)."""
    ckpt = load_checkpoint(trained["run"] / "checkpoint.pt")
    assert isinstance(ckpt["model"], dict) and all(isinstance(t, torch.Tensor) for t in ckpt["model"].values())
