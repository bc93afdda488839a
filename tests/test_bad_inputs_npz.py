"""Bad input, npz dataset files: entry names, declared sizes, shadow members, dtypes, terminals, and
``probe data filter`` / ``probe data info`` running the checks training runs.

Each row asserts README's promise like tests/test_bad_inputs.py (whose helpers it uses): exit 2,
one stderr line naming the problem, no traceback, every file already there byte-identical. The
rows whose old behaviour allocated terabytes or blocked (a header claiming more than the file
holds, a FIFO) run the CLI in a child process under a 4 GiB address-space limit and a timeout.
"""

from __future__ import annotations

import io
import os
import resource
import subprocess
import sys
import warnings
import zipfile
from pathlib import Path

import numpy as np
import pytest
from test_bad_inputs import NAME, TRAIN_A, N, arrays, refused, snapshot

from probe.cli.main import main
from probe.data import npz_files

ROOT = Path(__file__).resolve().parent.parent


def npy_bytes(value: np.ndarray, header: dict | None = None) -> bytes:
    """``value`` as .npy bytes, or ``header`` (descr, fortran_order, shape) followed by ``value``'s bytes."""
    buf = io.BytesIO()
    if header is None:
        np.save(buf, value)
    else:
        np.lib.format.write_array_header_1_0(buf, header)
        buf.write(np.ascontiguousarray(value).tobytes())
    return buf.getvalue()


def write_zip(path: Path, entries: list[tuple[str, bytes]], compression=zipfile.ZIP_STORED) -> Path:
    """A zip of ``entries`` (name, bytes), duplicates allowed."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # zipfile warns on a duplicate name: the point of some rows
        with zipfile.ZipFile(path, "w", compression) as z:
            for name, payload in entries:
                z.writestr(name, payload)
    return path


def good_entries(**replace) -> list[tuple[str, bytes]]:
    """The valid dataset's entries as (``<key>.npy``, bytes); ``replace`` swaps a key's for (name, bytes), or None."""
    out = []
    for key, value in arrays().items():
        if key in replace:
            if replace[key] is not None:
                out.append(replace[key])
        else:
            out.append((f"{key}.npy", npy_bytes(value)))
    return out


def claims(key: str, descr: str, shape: tuple):
    """A (name, bytes) entry for ``key`` whose header claims ``shape`` of ``descr`` over the valid (tiny) data."""
    return f"{key}.npy", npy_bytes(arrays()[key], {"descr": descr, "fortran_order": False, "shape": shape})


def wide(cols: int) -> bytes:
    """A valid observations array, ``cols`` wide, as .npy bytes."""
    return npy_bytes(np.zeros((N, cols), np.float32))


def edited(key: str, value):
    """Entries with array ``key`` replaced by ``value(arrays())``."""
    return lambda: good_entries(**{key: (f"{key}.npy", npy_bytes(value(arrays())))})


def set_item(key: str, index, v):
    """Entries with ``v`` written at ``index`` of array ``key``."""
    def value(a):
        arr = a[key].copy()
        arr[index] = v
        return arr

    return edited(key, value)


# case -> (entries of the train file, the one stderr line's expected text). Every case is an npz named like
# the OGBench dataset (so every command knows its family: pointmaze), with a valid -val file beside it.
CASES = {
    # entry names (issue 30 §2)
    "observations_as_raw_bytes": (lambda: good_entries(observations=("observations", b"not an array")),
                                  "entry observations is not a .npy array"),
    "observations_without_suffix_5_wide": (lambda: good_entries(observations=("observations", wide(5))),
                                           "observations has shape (40, 5), but pointmaze expects (steps, 2)"),
    "observations_shadowed_by_unsuffixed_entry": (lambda: good_entries() + [("observations", wide(5))],
                                                  "2 entries for observations (observations.npy, observations)"),
    "duplicate_actions_entry": (lambda: good_entries() + [("actions.npy", npy_bytes(np.zeros((N, 5), np.float32)))],
                                "two members named 'actions.npy'"),
    # declared sizes (issue 27 §1)
    "header_claims_300M_rows": (lambda: good_entries(observations=claims("observations", "<f4", (300_000_000, 2))),
                                "observations's header declares shape (300000000, 2)"),
    "header_claims_1e13_elements": (lambda: good_entries(observations=claims("observations", "<f8",
                                                                               (500_000_000, 20_000))),
                                    "declares shape (500000000, 20000) (80000000000000 bytes"),
    "header_claims_4e13_columns": (lambda: good_entries(qpos=claims("qpos", "<f4", (N, 4 * 10**13))),
                                   "qpos's header declares shape (40, 40000000000000)"),
    "negative_dimension": (lambda: good_entries(actions=claims("actions", "<f4", (N, -2))), "negative size"),
    "bzip2_member": (lambda: "bzip2", "compressed with zip method 12"),
    # dtypes (issue 27 §4): refused, not converted (npz_files' module docstring)
    "bool_observations": (edited("observations", lambda a: a["observations"] > 0.5),
                          "observations has dtype bool; probe reads float32 or float64"),
    "uint8_observations": (edited("observations", lambda a: (a["observations"] * 255).astype(np.uint8)),
                           "observations has dtype uint8"),
    "int32_observations": (edited("observations", lambda a: a["observations"].astype(np.int32)),
                           "observations has dtype int32"),
    "float16_observations": (edited("observations", lambda a: a["observations"].astype(np.float16)),
                             "observations has dtype float16"),
    "big_endian_observations": (edited("observations", lambda a: a["observations"].astype(">f4")),
                                "observations has byte-swapped dtype >f4"),
    "big_endian_qvel": (edited("qvel", lambda a: a["qvel"].astype(">f8")), "qvel has byte-swapped dtype >f8"),
    # terminals are 0/1
    "terminals_nan": (edited("terminals", lambda a: np.where(np.arange(N) == 3, np.nan, a["terminals"])),
                      "terminals must be 0 or 1, found nan at step 3"),
    "terminals_2": (edited("terminals", lambda a: a["terminals"] * np.int8(2)), "terminals must be 0 or 1, found 2"),
    "terminals_minus_1": (edited("terminals", lambda a: np.where(a["terminals"], 1, 0).astype(np.int64) - (
        np.arange(N) == 0)), "terminals must be 0 or 1, found -1 at step 0"),
    "terminals_half": (edited("terminals", lambda a: np.where(np.arange(N) == 7, 0.5, a["terminals"])),
                       "terminals must be 0 or 1, found 0.5 at step 7"),
    # finite values, qpos and qvel included
    "nan_qpos": (set_item("qpos", (4, 1), np.nan), "qpos has non-finite values in 1 rows"),
    "minus_inf_qvel": (set_item("qvel", (6, 0), -np.inf), "qvel has non-finite values in 1 rows"),
    "nan_observations": (set_item("observations", (2, 0), np.nan), "observations has non-finite values"),
    "inf_actions": (set_item("actions", (9, 1), np.inf), "actions has non-finite values"),
    "wrong_obs_width": (edited("observations", lambda a: np.zeros((N, 3), np.float32)),
                        "observations has shape (40, 3), but pointmaze expects (steps, 2)"),
}
# Rows whose old behaviour allocated the header's claim: run in a child under a memory limit.
CHILD_CASES = ("header_claims_300M_rows", "header_claims_1e13_elements", "header_claims_4e13_columns")


def make(case: str, d: Path) -> Path:
    """The train file of ``case`` and a valid -val file in ``d``; returns the train path."""
    d.mkdir(parents=True, exist_ok=True)
    path = d / f"{NAME}.npz"
    entries = CASES[case][0]()
    if entries == "bzip2":
        write_zip(path, good_entries(), zipfile.ZIP_BZIP2)
    else:
        write_zip(path, entries)
    np.savez(d / f"{NAME}-val.npz", **arrays())
    return path


def argv_of(command: str, path: Path, out: Path) -> list[str]:
    """The argv of ``command`` reading ``path``, writing (if at all) under ``out``."""
    return {
        "data-info": ["data", "info", str(path)],
        "data-filter": ["data", "filter", "--dataset", str(path), "--trajectories", "1", "--out", str(out)],
        "train-ablations": ["train-ablations", "--dataset", str(path), "--out", str(out), *TRAIN_A],
    }[command]


COMMANDS = ("data-info", "data-filter", "train-ablations")


def _limit_memory():
    resource.setrlimit(resource.RLIMIT_AS, (4 << 30, 4 << 30))


def refused_in_child(argv: list[str], expect: str, *watch: Path, timeout: float = 120) -> None:
    """``refused`` in a child process under a 4 GiB address-space limit and ``timeout`` seconds."""
    before = snapshot(*watch)
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    code = "import sys; from probe.cli.main import main; sys.exit(main(sys.argv[1:]))"
    proc = subprocess.run([sys.executable, "-c", code, *argv], capture_output=True, text=True, timeout=timeout,
                          env=env, cwd=ROOT, preexec_fn=_limit_memory)
    err = [line for line in proc.stderr.splitlines() if line.strip()]
    assert proc.returncode == 2, (proc.returncode, proc.stderr[-2000:])
    assert len(err) == 1 and "Traceback" not in err[0] and expect in err[0], err
    after = snapshot(*watch)
    assert {k: v for k, v in after.items() if k in before} == before, "a file already there was changed"


@pytest.mark.parametrize("command", COMMANDS)
@pytest.mark.parametrize("case", sorted(set(CASES) - set(CHILD_CASES)))
def test_bad_npz(capsys, tmp_path, case, command):
    """Each bad npz, through data info, data filter and train-ablations: refused, nothing written."""
    path = make(case, tmp_path / "data")
    out = tmp_path / "out"
    out.mkdir()
    (out / "keep.txt").write_text("already here")
    refused(capsys, argv_of(command, path, out), CASES[case][1], tmp_path)
    assert [p.name for p in out.iterdir()] == ["keep.txt"], "something was written for a refused dataset"


@pytest.mark.parametrize("command", ("data-info", "train-ablations"))
@pytest.mark.parametrize("case", CHILD_CASES)
def test_header_claims_beyond_the_stored_bytes(tmp_path, case, command):
    """A header claiming more than the member stores is refused from the header, in a child under 4 GiB."""
    path = make(case, tmp_path / "data")
    out = tmp_path / "out"
    refused_in_child(argv_of(command, path, out), CASES[case][1], tmp_path)
    assert not out.exists()


@pytest.mark.parametrize("which", ("train", "val"))
def test_fifo_dataset_is_refused_without_blocking(tmp_path, which):
    """A FIFO as --dataset (or as its -val file) is refused from its stat, in a child with a timeout."""
    d = tmp_path / "data"
    d.mkdir()
    path = d / f"{NAME}.npz"
    if which == "train":
        os.mkfifo(path)
    else:
        np.savez(path, **arrays())
        os.mkfifo(d / f"{NAME}-val.npz")
    for command in ("data-info", "train-ablations"):
        refused_in_child(argv_of(command, path, tmp_path / "out"), "is not a regular file (a FIFO", timeout=60)
    assert not (tmp_path / "out").exists()


def test_members_probe_does_not_read_are_ignored_and_never_loaded(capsys, tmp_path):
    """A huge, a bytes and an object member beside the OGBench keys: one note line, never read, not copied."""
    d = tmp_path / "data"
    d.mkdir()
    path = write_zip(d / f"{NAME}.npz", good_entries() + [
        ("huge.npy", npy_bytes(np.zeros(4, np.float64), {"descr": "<f8", "fortran_order": False,
                                                         "shape": (10**12,)})),
        ("notes", b"raw bytes"),
        ("objects.npy", npy_bytes(np.array([object()], dtype=object))),
    ])
    capsys.readouterr()
    assert main(["data", "info", str(path)]) == 0
    io_ = capsys.readouterr()
    assert "ignored (not read): huge.npy, notes, objects.npy" in io_.out and not io_.err.strip()
    out = tmp_path / "out"
    assert main(argv_of("data-filter", path, out)) == 0
    io_ = capsys.readouterr()
    assert io_.out.count("note: ") == 1 and "ignoring members probe does not read" in io_.out, io_.out
    with np.load(out / f"{NAME}-first1.npz") as copy:
        assert sorted(copy.files) == sorted(arrays())


def test_declared_bytes_beyond_available_memory(capsys, tmp_path, monkeypatch):
    """Arrays whose declared size (twice: the raw arrays and OGBench's copies) exceeds the memory available."""
    path = make("wrong_obs_width", tmp_path / "data")
    np.savez(path, **arrays())
    monkeypatch.setattr(npz_files, "available_memory", lambda: 1000)
    refused(capsys, argv_of("data-info", path, tmp_path / "out"), "more than the 9.31e-07 GiB of memory available",
            tmp_path)


def test_deflated_member_claiming_beyond_deflate_ratio(capsys, tmp_path):
    """A deflated member whose central directory claims more than 1032x its compressed size."""
    path = tmp_path / f"{NAME}.npz"
    write_zip(path, good_entries(), zipfile.ZIP_DEFLATED)
    raw = bytearray(path.read_bytes())
    with zipfile.ZipFile(path) as z:
        info, start = z.getinfo("observations.npy"), z.start_dir  # observations' record comes first
    assert raw[start:start + 4] == b"PK\x01\x02" and raw[start + 46:start + 62] == b"observations.npy"
    raw[start + 24:start + 28] = (info.compress_size * 2000).to_bytes(4, "little")  # its uncompressed size
    path.write_bytes(bytes(raw))
    refused(capsys, ["data", "info", str(path)], "observations claims", tmp_path)


def test_data_info_checks_widths_of_a_file_with_a_name_of_its_own(capsys, tmp_path):
    """data info refuses what training with the same --env (default pointmaze) refuses; --env humanoidmaze too."""
    path = tmp_path / "mine.npz"
    np.savez(path, **arrays(obs_dim=5))
    refused(capsys, ["data", "info", str(path)], "pointmaze expects (steps, 2)", tmp_path)
    refused(capsys, ["data", "info", str(path), "--env", "humanoidmaze"], "humanoidmaze expects (steps, 69)", tmp_path)


def test_shipped_humanoid_sample_still_passes(capsys):
    """The MPC humanoid sample inside the package passes every check of data info."""
    assert main(["data", "info", "humanoidmaze", "--json"]) == 0
    assert '"trajectories": 30' in capsys.readouterr().out
