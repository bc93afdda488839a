"""Hostile inputs whose parsing used to raise a traceback: each is now one line (exit 2 through the CLI), with
every file already there kept byte-identical.

npy headers holding deep expressions, deeply nested JSON in each JSON file probe reads, out-of-range ``--fps``,
an arm name that matplotlib's mathtext would parse, and ``PROBE_DATA`` naming a file.
"""

from __future__ import annotations

import io
import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch
from test_bad_inputs import NAME, TRAIN_A, arrays, refused, small_carl_run, snapshot
from test_bad_inputs_npz import argv_of, good_entries, write_zip
from test_bad_inputs_sweep_report import _trial

from probe.analysis import embed
from probe.analysis.encoders.embeddings_file import EmbeddingsEncoder
from probe.cli.main import main
from probe.core import io as pio
from probe.core.errors import ProbeError
from probe.data.npy_header import parse_header
from probe.training.runs import load_checkpoint

DEEP_JSON = "[" * 100_000
# Header texts numpy's literal_eval recursed on (RecursionError) or ran out of memory for.
DEEP_HEADERS = {
    "plus": "{'descr': '<f4', 'fortran_order': False, 'shape': (40, 2), 'x': " + "1+" * 3000 + "1}",
    "minus": "{'descr': '<f4', 'fortran_order': False, 'shape': (" + "-" * 9000 + "1, 2)}",
}


def raw_npy(header: str, payload: bytes) -> bytes:
    """A version 1.0 .npy of ``header`` text (as written, unchecked) and ``payload``."""
    text = header.encode("latin-1") + b"\n"
    return b"\x93NUMPY\x01\x00" + len(text).to_bytes(2, "little") + text + payload


def deep_member(key: str, case: str) -> tuple[str, bytes]:
    """The entry ``key.npy`` of the valid dataset with its header replaced by the deep one of ``case``."""
    value = np.ascontiguousarray(arrays()[key])
    return f"{key}.npy", raw_npy(DEEP_HEADERS[case].replace("(40, 2)", str(value.shape)), value.tobytes())


@pytest.mark.parametrize("command", ("data-info", "data-filter", "train-ablations"))
@pytest.mark.parametrize("case", sorted(DEEP_HEADERS))
def test_deep_npy_header_in_a_dataset(capsys, tmp_path, case, command):
    """A dataset member whose header is a deep expression: one line naming the malformed header."""
    d = tmp_path / "data"
    d.mkdir()
    path = write_zip(d / f"{NAME}.npz", good_entries(observations=deep_member("observations", case)))
    np.savez(d / f"{NAME}-val.npz", **arrays())
    out = tmp_path / "out"
    out.mkdir()
    (out / "keep.txt").write_text("already here")
    refused(capsys, argv_of(command, path, out), "malformed .npy header", tmp_path)
    assert [p.name for p in out.iterdir()] == ["keep.txt"]


@pytest.mark.parametrize("case", sorted(DEEP_HEADERS))
def test_deep_npy_header_in_an_embeddings_file(tmp_path, case):
    """An embeddings file (npz) whose embeddings header is a deep expression."""
    emb = np.zeros((4, 3), np.float32)
    header = DEEP_HEADERS[case].replace("(40, 2)", "(4, 3)")
    sha = io.BytesIO()
    np.save(sha, np.array("0" * 64))
    path = write_zip(tmp_path / "emb.npz", [("embeddings.npy", raw_npy(header, emb.tobytes())),
                                            ("inputs_sha256.npy", sha.getvalue())])
    with pytest.raises(ProbeError, match="malformed .npy header"):
        EmbeddingsEncoder("mine", path, pio.sha256_file(path))


@pytest.mark.parametrize("case", sorted(DEEP_HEADERS))
def test_deep_npy_header_in_a_runs_embeddings_cache(tmp_path, case):
    """A run's embeddings.npy whose header is a deep expression: refused in one line, the file kept."""
    npy = tmp_path / "embeddings.npy"
    npy.write_bytes(raw_npy(DEEP_HEADERS[case].replace("(40, 2)", "(4, 3)"), bytes(48)))
    before = snapshot(tmp_path)
    with pytest.raises(ProbeError, match="malformed .npy header"):
        embed.read_cache(npy)
    assert snapshot(tmp_path) == before


def test_npy_headers_numpy_writes_still_parse():
    """Every header np.save writes for probe's arrays parses to numpy's own reading of it."""
    for value in (np.zeros((40, 2), np.float32), np.zeros(3, bool), np.array("a" * 64), np.zeros((2, 3), order="F"),
                  np.zeros(())):
        buf = io.BytesIO()
        np.save(buf, value)
        buf.seek(8)
        text = buf.read(int.from_bytes(buf.read(2), "little")).decode("latin-1")
        fields = parse_header(text, "x")
        assert fields["shape"] == value.shape and np.dtype(fields["descr"]) == value.dtype
        assert fields["fortran_order"] == (value.ndim > 1 and value.flags.f_contiguous and not value.flags.c_contiguous)


def test_cache_written_by_np_save_is_read(tmp_path):
    """A well-formed embeddings cache reads back as the array saved."""
    npy = tmp_path / "embeddings.npy"
    np.save(npy, np.arange(12, dtype=np.float32).reshape(4, 3))
    assert embed.read_cache(npy).tolist() == np.arange(12, dtype=np.float32).reshape(4, 3).tolist()


# ---------------------------------------------------------------- deeply nested JSON

@pytest.fixture(scope="module")
def trained(tmp_path_factory) -> dict:
    """A small dataset and one carl run trained on it for two steps."""
    return small_carl_run(tmp_path_factory.mktemp("tracebacks"))


def _resume(trained: dict, tmp_path: Path, plant) -> tuple[list[str], Path]:
    """The resume argv over a copy of the runs, after ``plant(run directory)``."""
    out = tmp_path / "runs"
    shutil.copytree(trained["runs"], out)
    plant(out / NAME / "carl" / "seed0")
    return ["train-ablations", "--dataset", str(trained["data"]), "--out", str(out), *TRAIN_A], out


def _deep_meta(run: Path) -> None:
    torch.save({"format": 2, "model": {}, "optimizer": {}, "meta": DEEP_JSON}, run / "checkpoint.pt")


PLANTS = {
    "checkpoint meta": _deep_meta,
    "config.json": lambda run: (run / "config.json").write_text(DEEP_JSON),
    "metrics.jsonl": lambda run: (run / "metrics.jsonl").write_text('{"step": 0}\n' + DEEP_JSON + "\n"),
}


@pytest.mark.parametrize("where", sorted(PLANTS))
def test_deep_json_in_a_run_file(capsys, tmp_path, trained, where):
    """``[`` x 100,000 in a run's checkpoint meta, config.json or metrics.jsonl, read when the run resumes."""
    argv, out = _resume(trained, tmp_path, PLANTS[where])
    refused(capsys, argv, "nests deeper than 64 levels", out)


def test_deep_json_checkpoint_meta_through_the_loader(tmp_path):
    """The loader itself refuses the deep meta record in one line."""
    _deep_meta(tmp_path)
    with pytest.raises(ProbeError, match="its meta record: its JSON nests deeper"):
        load_checkpoint(tmp_path / "checkpoint.pt")


def test_deep_json_dataset_metadata(capsys, tmp_path):
    """``[`` x 100,000 in ``<dataset>.meta.json``: data info and training refuse it in one line."""
    d = tmp_path / "data"
    d.mkdir()
    np.savez(d / f"{NAME}.npz", **arrays())
    (d / f"{NAME}.meta.json").write_text(DEEP_JSON)
    for command in ("data-info", "train-ablations"):
        refused(capsys, argv_of(command, d / f"{NAME}.npz", tmp_path / "out"), "nests deeper than 64 levels", d)
    assert not (tmp_path / "out").exists()


def test_deep_json_embeddings_key(tmp_path):
    """``[`` x 100,000 in a cache's embeddings.json: refused in one line, the key kept."""
    key = tmp_path / "embeddings.json"
    key.write_text(DEEP_JSON)
    with pytest.raises(ProbeError, match="nests deeper than 64 levels"):
        embed._read_key(key)
    assert key.read_text() == DEEP_JSON


def test_json_loader_keeps_brackets_inside_strings_and_shallow_nesting():
    """Brackets inside strings do not count, and 64 levels still load."""
    assert pio.loads_json_bounded(json.dumps({"a": "[" * 1000}), "x") == {"a": "[" * 1000}
    assert pio.loads_json_bounded("[" * 64 + "]" * 64, "x") is not None
    with pytest.raises(ProbeError, match="nests deeper than 64"):
        pio.loads_json_bounded("[" * 65 + "]" * 65, "x")


# ---------------------------------------------------------------- --fps, mathtext, PROBE_DATA

@pytest.mark.parametrize("fps", ["1e-300", "1e300"])
def test_fps_out_of_range_is_refused_before_any_work(capsys, tmp_path, fps):
    """``--fps`` far outside what ffmpeg plays: one line, before the dataset is read or anything written."""
    for argv in (["replay", "index:0", "--dataset", str(tmp_path / "none.npz"), "--fps", fps, "--out",
                  str(tmp_path / "out")],
                 ["neighbours", "--reference", "index:0", "--dataset", str(tmp_path / "none.npz"), "--fps", fps,
                  "--out", str(tmp_path / "out")]):
        refused(capsys, argv, "--fps must be a number in [0.1, 1000]", tmp_path)
    assert not (tmp_path / "out").exists()


def test_arm_name_with_mathtext_renders_as_text(capsys, tmp_path):
    """An arm named ``a$\\undefinedcmd{$``: the report and its curves.png are written, the name drawn as text."""
    arm = "a$\\undefinedcmd{$"
    for seed in (0, 1):
        _trial(tmp_path / "t", arm, seed)
        _trial(tmp_path / "t", "plain", seed, success=0.25)
    assert main(["report", str(tmp_path / "t"), "--dest", str(tmp_path / "out")]) == 0
    assert (tmp_path / "out" / "curves.png").stat().st_size > 0


def test_probe_data_naming_a_file_is_one_line(capsys, tmp_path, monkeypatch):
    """``PROBE_DATA`` pointing at a file: one line naming it, the file kept."""
    planted = tmp_path / "data-file"
    planted.write_text("not a directory")
    monkeypatch.setenv("PROBE_DATA", str(planted))
    refused(capsys, ["data", "info", "pointmaze"], f"PROBE_DATA={planted} is not a directory", tmp_path)
    refused(capsys, ["train-ablations", "--out", str(tmp_path / "out"), *TRAIN_A], "is not a directory", tmp_path)
    assert planted.read_text() == "not a directory"
