"""TensorBoard projector files (probe.analysis.projector), read back by format.

The config is parsed by protobuf's own text-format parser against TensorBoard's ``ProjectorConfig`` schema
(tensorboard/plugins/projector/projector_config.proto, rebuilt here field by field, so that tensorboard is not
needed); the tensors are read back as TensorBoard reads them (``float`` per cell, then float32) and with
``np.loadtxt``; the metadata by its header and rows.
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

import numpy as np
import pytest

from probe.analysis import projector
from probe.core.errors import ProbeError


def _projector_config_class():
    """TensorBoard's ProjectorConfig message class, from its .proto's fields (sprite left out)."""
    pb = pytest.importorskip("google.protobuf")
    from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

    assert pb
    field = descriptor_pb2.FieldDescriptorProto
    proto = descriptor_pb2.FileDescriptorProto(name="probe_test_projector_config.proto",
                                               package="tensorboard.projector", syntax="proto3")
    info = proto.message_type.add(name="EmbeddingInfo")
    for name, number in (("tensor_name", 1), ("metadata_path", 2), ("bookmarks_path", 3), ("tensor_path", 6)):
        info.field.add(name=name, number=number, type=field.TYPE_STRING, label=field.LABEL_OPTIONAL)
    info.field.add(name="tensor_shape", number=4, type=field.TYPE_UINT32, label=field.LABEL_REPEATED)
    config = proto.message_type.add(name="ProjectorConfig")
    config.field.add(name="model_checkpoint_path", number=1, type=field.TYPE_STRING, label=field.LABEL_OPTIONAL)
    config.field.add(name="embeddings", number=2, type=field.TYPE_MESSAGE, label=field.LABEL_REPEATED,
                     type_name=".tensorboard.projector.EmbeddingInfo")
    config.field.add(name="model_checkpoint_dir", number=3, type=field.TYPE_STRING, label=field.LABEL_OPTIONAL)
    pool = descriptor_pool.DescriptorPool()
    pool.Add(proto)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName("tensorboard.projector.ProjectorConfig"))


def read_config(dest: Path):
    """The ProjectorConfig in ``dest``, parsed strictly (an unknown field or a bad literal fails)."""
    from google.protobuf import text_format

    return text_format.Parse((dest / projector.CONFIG_NAME).read_text(), _projector_config_class()())


def read_tensor_as_tensorboard(path: Path) -> np.ndarray:
    """A tensor TSV read as tensorboard's projector_plugin._read_tensor_tsv_file reads it."""
    with open(path) as f:
        return np.array([list(map(float, line.rstrip("\n").split("\t"))) for line in f if line.rstrip("\n")],
                        dtype="float32")


def read_metadata(dest: Path) -> tuple[list[str], list[list[str]]]:
    """metadata.tsv's header and rows, split on tabs and newlines only (as TensorBoard's frontend does)."""
    lines = (dest / projector.METADATA_NAME).read_text(encoding="utf-8").split("\n")
    assert lines[-1] == ""  # every row ends with a newline
    return lines[0].split("\t"), [line.split("\t") for line in lines[1:-1]]


def tree(root: Path) -> dict[str, str]:
    """Every path under ``root`` (its parent's view: names beside it too) -> sha256 of its bytes ('dir', 'link')."""
    out = {}
    for path in sorted(root.parent.rglob("*")):
        key = str(path.relative_to(root.parent))
        if path.is_symlink():
            out[key] = "link:" + os.readlink(path)
        elif path.is_dir():
            out[key] = "dir"
        else:
            out[key] = hashlib.sha256(path.read_bytes()).hexdigest()
    return out


def awkward_floats(rows: int, dims: int, seed: int) -> np.ndarray:
    """float32 values across the range, with the cases that break short formats: tiny, huge, subnormal, -0."""
    rng = np.random.default_rng(seed)
    z = (rng.standard_normal((rows, dims)) * 10.0 ** rng.integers(-30, 30, (rows, dims))).astype(np.float32)
    special = np.array([0.1, -0.0, 1e-45, 1.1754942e-38, 3.4028235e38, -3.4028235e38, 16777217.0, 1 / 3],
                       dtype=np.float32)
    z.flat[:special.size] = special
    return z


def metadata_for(rows: int) -> dict[str, list]:
    """Labels with a tab, a newline, a backslash and non-ASCII text, and integer columns."""
    labels = ["up", "down\tleft", "walk\nback", "a\\b", "ü ñ"] * (rows // 5) + ["up"] * (rows % 5)
    return {"direction": labels, "segment": list(range(100, 100 + rows)), "trajectory": [i // 4 for i in range(rows)]}


def test_round_trip_by_format(tmp_path):
    dest = tmp_path / "proj"
    tensors = {"carl": awkward_floats(23, 5, 0), "random": awkward_floats(23, 3, 1).astype(np.float64)}
    summary = projector.write_projector(dest, tensors, metadata_for(23))
    assert summary["rows"] == summary["total_rows"] == 23 and summary["methods"] == {"carl": 5, "random": 3}
    assert sorted(p.name for p in dest.iterdir()) == ["metadata.tsv", "projector_config.pbtxt", "tensor-carl.tsv",
                                                      "tensor-random.tsv"]
    config = read_config(dest)
    assert [e.tensor_name for e in config.embeddings] == ["carl", "random"]
    for embedding, z in zip(config.embeddings, tensors.values()):
        assert embedding.metadata_path == "metadata.tsv"
        assert list(embedding.tensor_shape) == [23, z.shape[1]]
        path = dest / embedding.tensor_path
        assert path.parent == dest
        want = z.astype(np.float32)
        for got in (read_tensor_as_tensorboard(path), np.loadtxt(path, dtype=np.float32, delimiter="\t", ndmin=2)):
            assert got.dtype == np.float32 and got.shape == want.shape
            np.testing.assert_array_equal(got.view(np.uint32), want.view(np.uint32))  # bit for bit, -0 included
        assert "#" not in path.read_text() and len(path.read_text().splitlines()) == 23  # no header
    header, rows = read_metadata(dest)
    assert header == ["row", "direction", "segment", "trajectory"]
    assert len(rows) == 23 and all(len(r) == 4 for r in rows)
    assert [int(r[0]) for r in rows] == list(range(23))
    assert [r[1] for r in rows[:5]] == ["up", "down\\tleft", "walk\\nback", "a\\\\b", "ü ñ"]
    assert [int(r[2]) for r in rows] == list(range(100, 123))
    assert [int(r[3]) for r in rows] == [i // 4 for i in range(23)]


def test_subsample_is_seeded_aligned_and_recorded(tmp_path):
    z = np.arange(60 * 4, dtype=np.float32).reshape(60, 4)
    meta = {"segment": [f"s{i}" for i in range(60)]}
    first = projector.write_projector(tmp_path / "a", {"carl": z, "twice": 2 * z[:, :2]}, meta, max_rows=17, seed=5)
    projector.write_projector(tmp_path / "b", {"carl": z, "twice": 2 * z[:, :2]}, meta, max_rows=17, seed=5)
    projector.write_projector(tmp_path / "c", {"carl": z, "twice": 2 * z[:, :2]}, meta, max_rows=17, seed=6)
    assert first["rows"] == 17 and first["total_rows"] == 60
    _, rows = read_metadata(tmp_path / "a")
    kept = [int(r[0]) for r in rows]
    assert len(kept) == 17 and kept == sorted(set(kept)) and [r[1] for r in rows] == [f"s{i}" for i in kept]
    np.testing.assert_array_equal(read_tensor_as_tensorboard(tmp_path / "a" / "tensor-carl.tsv"), z[kept])
    np.testing.assert_array_equal(read_tensor_as_tensorboard(tmp_path / "a" / "tensor-twice.tsv"), 2 * z[kept, :2])
    assert all(list(e.tensor_shape)[0] == 17 for e in read_config(tmp_path / "a").embeddings)
    text = (tmp_path / "a" / projector.CONFIG_NAME).read_text()
    assert "17 of 60" in text and "default_rng(5)" in text
    assert (tmp_path / "a" / "metadata.tsv").read_bytes() == (tmp_path / "b" / "metadata.tsv").read_bytes()
    assert (tmp_path / "a" / "metadata.tsv").read_bytes() != (tmp_path / "c" / "metadata.tsv").read_bytes()
    assert projector.write_projector(tmp_path / "d", {"carl": z}, meta, max_rows=None)["rows"] == 60


def test_names_are_file_names_and_literals(tmp_path):
    dest = tmp_path / "proj"
    names = ['../up "quoted"', "../up 'quoted'", "métho\\d", "metadata"]
    z = np.ones((3, 2), np.float32)
    projector.write_projector(dest, {n: z for n in names}, {"label": ["a", "b", "c"]})
    config = read_config(dest)
    assert [e.tensor_name for e in config.embeddings] == names
    paths = [e.tensor_path for e in config.embeddings]
    assert len(set(paths)) == 4 and all("/" not in p and p.startswith("tensor-") for p in paths)
    assert sorted(p.name for p in dest.iterdir()) == sorted(paths + ["metadata.tsv", "projector_config.pbtxt"])


def test_rewrite_replaces_an_earlier_projector_and_leaves_no_temp(tmp_path):
    dest = tmp_path / "proj"
    projector.write_projector(dest, {"a": np.zeros((4, 2)), "b": np.zeros((4, 2))}, {"label": list("wxyz")})
    projector.write_projector(dest, {"c": np.ones((2, 3))}, {"label": ["p", "q"]})
    assert sorted(p.name for p in tmp_path.iterdir()) == ["proj"]
    assert sorted(p.name for p in dest.iterdir()) == ["metadata.tsv", "projector_config.pbtxt", "tensor-c.tsv"]
    assert [e.tensor_name for e in read_config(dest).embeddings] == ["c"]
    (tmp_path / "empty").mkdir()
    projector.write_projector(tmp_path / "empty", {"c": np.ones((2, 3))}, {"label": ["p", "q"]})
    assert [e.tensor_name for e in read_config(tmp_path / "empty").embeddings] == ["c"]


def test_interrupted_write_leaves_the_earlier_projector(tmp_path, monkeypatch):
    dest = tmp_path / "proj"
    projector.write_projector(dest, {"a": np.zeros((4, 2))}, {"label": list("wxyz")})
    before = tree(dest)
    real = projector._write_tensor

    def write_then_interrupt(path, z, rows):
        real(path, z, rows)
        if "tensor-b" in path:
            raise KeyboardInterrupt

    monkeypatch.setattr(projector, "_write_tensor", write_then_interrupt)
    with pytest.raises(KeyboardInterrupt):
        projector.write_projector(dest, {"a": np.ones((4, 2)), "b": np.ones((4, 2))}, {"label": list("wxyz")})
    assert tree(dest) == before


def _bad_cases():
    z = np.zeros((4, 2), np.float32)
    meta = {"label": list("abcd")}
    nan, inf = z.copy(), z.copy()
    nan[2, 1], inf[3, 0] = np.nan, -np.inf
    return {
        "nan": ({"a": z, "b": nan}, meta, "non-finite"),
        "inf": ({"a": inf}, meta, "non-finite"),
        "float32 overflow": ({"a": np.full((4, 2), 1e39)}, meta, "non-finite"),
        "row counts": ({"a": z, "b": np.zeros((3, 2))}, meta, "3 rows"),
        "metadata rows": ({"a": z}, {"label": list("abc")}, "3 values for 4"),
        "no methods": ({}, meta, "at least one method"),
        "no metadata": ({"a": z}, {}, "at least one metadata column"),
        "1-d": ({"a": np.zeros(4)}, meta, r"shape \(4,\)"),
        "no rows": ({"a": np.zeros((0, 2))}, {"label": []}, r"shape \(0, 2\)"),
        "strings": ({"a": np.array([["x", "y"]] * 4)}, meta, "not real numbers"),
    }


@pytest.mark.parametrize("case", list(_bad_cases()))
def test_bad_input_refused_in_one_line_before_writing(tmp_path, case):
    tensors, meta, words = _bad_cases()[case]
    dest = tmp_path / "out" / "proj"
    projector.write_projector(dest, {"old": np.ones((2, 2))}, {"label": ["p", "q"]})
    before = tree(dest)
    with pytest.raises(ProbeError, match=words) as info:
        projector.write_projector(dest, tensors, meta)
    assert "\n" not in str(info.value)
    assert tree(dest) == before


@pytest.mark.parametrize("kind", ["file", "symlink to a directory", "dangling symlink", "foreign directory"])
def test_destination_refused_and_left_as_it_is(tmp_path, kind):
    dest = tmp_path / "proj"
    (tmp_path / "elsewhere").mkdir()
    if kind == "file":
        dest.write_text("mine")
    elif kind == "symlink to a directory":
        dest.symlink_to(tmp_path / "elsewhere")
    elif kind == "dangling symlink":
        dest.symlink_to(tmp_path / "missing")
    else:
        dest.mkdir()
        (dest / "notes.txt").write_text("mine")
        (dest / "metadata.tsv").write_text("mine too")
    before = tree(dest)
    with pytest.raises(ProbeError, match="--projector") as info:
        projector.write_projector(dest, {"a": np.zeros((2, 2))}, {"label": ["p", "q"]})
    assert "\n" not in str(info.value)
    assert tree(dest) == before


def test_max_rows_is_checked_against_the_caps(tmp_path):
    with pytest.raises(ProbeError, match="max_rows"):
        projector.write_projector(tmp_path / "p", {"a": np.zeros((2, 2))}, {"label": ["p", "q"]}, max_rows=0)
    assert not (tmp_path / "p").exists()
