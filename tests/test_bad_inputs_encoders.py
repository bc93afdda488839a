"""Bad encoders (``--encoder NAME=PATH``): one line on stderr, exit 2, nothing written or overwritten.

Rows of README's promise for the encoder route, with the helpers of tests/test_bad_inputs.py:
an input width other than the env's, NaN or inf in the output, the wrong row count or rank, a
file that is not ONNX, pt2 or npz, a missing file, a name clash, and files crafted to carry a
pickle payload (.pt2 and .onnx) whose payload would create a marker file: the load is refused
and the marker never appears. The models are written here in plain torch and exported with
torch's own exporters.
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import pickle
import zipfile
from pathlib import Path

import numpy as np
import pytest
import torch
from test_bad_inputs import refused

POINTMAZE = "pointmaze-medium-navigate-v0"


class Payload:
    """A pickle that, if it were ever unpickled, would create ``marker``."""

    def __init__(self, marker: Path):
        self.marker = str(marker)

    def __reduce__(self):
        return (os.system, (f"touch {self.marker}",))


class Phi(torch.nn.Module):
    """φ(s, g) in plain torch; ``bad`` makes its output NaN, inf, one row, or rank 1."""

    def __init__(self, obs_dim: int = 2, bad: str | None = None):
        super().__init__()
        torch.manual_seed(0)
        self.net, self.bad = torch.nn.Linear(2 * obs_dim, 8), bad

    def forward(self, s, g):
        """The embedding, spoiled as asked."""
        z = self.net(torch.cat([s, g], dim=-1))
        if self.bad == "nan":
            return z * torch.log(-(z * z) - 1.0)
        if self.bad == "inf":
            return z / (z - z)
        if self.bad == "rows":
            return z[:1]
        if self.bad == "rank":
            return z.sum(dim=-1)
        return z


def pt2(path: Path, module: torch.nn.Module, obs_dim: int = 2) -> Path:
    """``module`` saved with torch.export.save (dynamic batch)."""
    batch = torch.export.Dim("batch")
    example = (torch.zeros(4, obs_dim), torch.zeros(4, obs_dim))
    torch.export.save(torch.export.export(module, example, dynamic_shapes=({0: batch}, {0: batch})), path)
    return path


def rewrite(src: Path, dest: Path, change) -> Path:
    """A copy of the zip ``src`` with ``change(name, bytes) -> bytes | None`` applied to each member (None: drop)."""
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dest, "w") as zout:
        for info in zin.infolist():
            data = change(info.filename, zin.read(info))
            if data is not None:
                zout.writestr(info, data)
    return dest


@pytest.fixture()
def umap_argv(tiny_pointmaze, tiny_runs, tmp_path):
    """`probe umap` of the tiny runs (CARL) into a fresh dest; append --encoder options."""
    return ["umap", "--dataset", str(tiny_pointmaze), "--out", str(tiny_runs), "--per-direction", "20",
            "--methods", "carl", "--dest", str(tmp_path / "dest"), "--no-progress"]


def check_refused(capsys, argv: list[str], expect: str, tiny_runs: Path, tmp_path: Path) -> str:
    """:func:`test_bad_inputs.refused` with the runs watched, and the output directory never made."""
    line = refused(capsys, argv, expect, tiny_runs / POINTMAZE)
    assert not (tmp_path / "dest").exists()
    return line


@pytest.mark.parametrize("bad,expect", [("nan", "NaN or inf"), ("inf", "NaN or inf"),
                                        ("rows", "returned 1 rows for"), ("rank", "rank 1")])
def test_bad_outputs_are_refused(capsys, umap_argv, tiny_runs, tmp_path, bad, expect):
    path = pt2(tmp_path / f"{bad}.pt2", Phi(2, bad))
    check_refused(capsys, umap_argv + ["--encoder", f"bad={path}", "--trust-code", str(path)], expect, tiny_runs,
                  tmp_path)


def test_input_width_other_than_the_envs(capsys, umap_argv, tiny_runs, tmp_path):
    path = pt2(tmp_path / "wide.pt2", Phi(3), obs_dim=3)
    check_refused(capsys, umap_argv + ["--encoder", f"wide={path}", "--trust-code", str(path)],
                  "takes s and g of width 3", tiny_runs, tmp_path)


def test_missing_file_name_clash_and_no_known_kind(capsys, umap_argv, tiny_runs, tmp_path):
    check_refused(capsys, umap_argv + ["--encoder", f"x={tmp_path / 'nope.onnx'}"], "no such file", tiny_runs,
                  tmp_path)
    text = tmp_path / "notes.onnx"
    text.write_text("hello, not a model\n")
    check_refused(capsys, umap_argv + ["--encoder", f"x={text}"], "not an ONNX model", tiny_runs, tmp_path)
    good = pt2(tmp_path / "good.pt2", Phi(2))
    check_refused(capsys, umap_argv + ["--encoder", f"carl={good}"], "'carl' is a method name", tiny_runs, tmp_path)
    check_refused(capsys, umap_argv + ["--encoder", f"a={good}", "--encoder", f"a={good}"], "given twice", tiny_runs,
                  tmp_path)
    npy = tmp_path / "emb.npz"
    with open(npy, "wb") as f:
        np.save(f, np.zeros((3, 2), np.float32))
    check_refused(capsys, umap_argv + ["--encoder", f"x={npy}"], "a single .npy array", tiny_runs, tmp_path)
    module = tmp_path / "module.pt2"
    torch.save(Phi(2), module)  # a pickled nn.Module: never accepted
    check_refused(capsys, umap_argv + ["--encoder", f"x={module}"], "a torch.save pickle", tiny_runs, tmp_path)


def test_embeddings_of_other_inputs_are_refused(capsys, umap_argv, tiny_runs, tmp_path):
    """Another row count, or the right count for other inputs (sha256), is refused in one line."""
    wrong = tmp_path / "rows.npz"
    np.savez(wrong, embeddings=np.ones((7, 4), np.float32), inputs_sha256="0" * 64)
    check_refused(capsys, umap_argv + ["--encoder", f"e={wrong}"], "holds 7 rows, but these inputs have 160",
                  tiny_runs, tmp_path)
    other = tmp_path / "sha.npz"
    np.savez(other, embeddings=np.ones((160, 4), np.float32), inputs_sha256="0" * 64)
    check_refused(capsys, umap_argv + ["--encoder", f"e={other}"], "was made for inputs with sha256 000000000000",
                  tiny_runs, tmp_path)
    nan = tmp_path / "nan.npz"
    np.savez(nan, embeddings=np.full((160, 4), np.nan, np.float32), inputs_sha256="0" * 64)
    check_refused(capsys, umap_argv + ["--encoder", f"e={nan}"], "NaN or inf", tiny_runs, tmp_path)


def _crafted_pt2(tmp_path: Path, how: str, marker: Path) -> Path:
    """A real torch.export archive with a pickle payload put where torch.export.load would unpickle it."""
    good = pt2(tmp_path / "good.pt2", Phi(2))
    payload = pickle.dumps(Payload(marker))

    def change(name: str, data: bytes):
        if how == "weight" and name.endswith("data/weights/model_weights_config.json"):
            config = json.loads(data)
            for meta in config["config"].values():
                meta["use_pickle"] = True
            return json.dumps(config).encode()
        if how == "weight" and name.endswith("data/weights/weight_0"):
            return payload
        if how == "sample_inputs" and name.endswith("data/sample_inputs/model.pt"):
            return payload
        if how == "expression" and name.endswith("models/model.json"):
            evil = b"__import__('os').system('touch " + str(marker).encode() + b"') or Symbol("
            return data.replace(b"Symbol(", evil)
        return data

    return rewrite(good, tmp_path / f"crafted-{how}.pt2", change)


@pytest.mark.parametrize("how,expect", [("weight", "stored as a pickle"), ("sample_inputs", "not plain tensors"),
                                        ("expression", "not an expression of sizes")])
def test_crafted_pt2_never_runs_its_payload(capsys, umap_argv, tiny_runs, tmp_path, how, expect):
    """Without --trust-code every .pt2 is refused unread; with it, the layout check still stops these three."""
    marker = tmp_path / "pwned"
    path = _crafted_pt2(tmp_path, how, marker)
    check_refused(capsys, umap_argv + ["--encoder", f"x={path}"], "pass --trust-code", tiny_runs, tmp_path)
    check_refused(capsys, umap_argv + ["--encoder", f"x={path}", "--trust-code", str(path)], expect, tiny_runs,
                  tmp_path)
    assert not marker.exists()


def test_crafted_onnx_never_runs_its_payload(capsys, umap_argv, tiny_runs, tmp_path):
    """A pickle under an .onnx name (and one in a zip under an .onnx name) is refused unread."""
    marker = tmp_path / "pwned"
    raw = tmp_path / "evil.onnx"
    raw.write_bytes(pickle.dumps(Payload(marker)))
    check_refused(capsys, umap_argv + ["--encoder", f"x={raw}"], "a Python pickle", tiny_runs, tmp_path)
    zipped = tmp_path / "evil2.onnx"
    with contextlib.redirect_stderr(io.StringIO()):
        torch.save({"x": Payload(marker)}, zipped)
    check_refused(capsys, umap_argv + ["--encoder", f"x={zipped}"], "a torch.save pickle", tiny_runs, tmp_path)
    assert not marker.exists()



def test_an_embeddings_file_is_read_once_and_its_arrays_are_the_bytes_hashed(tmp_path, monkeypatch):
    """load_encoder hashes the file's bytes and parses those same bytes: a file replaced after the read cannot give
    arrays other than the hashed ones, and the npz is not opened a second time."""
    import hashlib

    from probe.analysis.encoders import load as encoders_load
    from probe.data import datasets

    path = tmp_path / "e.npz"
    np.savez(path, embeddings=np.arange(12, dtype=np.float32).reshape(3, 4), inputs_sha256="a" * 64)
    payload = path.read_bytes()
    opened = []
    real_load = np.load
    monkeypatch.setattr(datasets.np, "load", lambda f, **kw: opened.append(f) or real_load(f, **kw))
    enc = encoders_load.load_encoder("e", path)
    assert opened and not any(isinstance(f, (str, Path)) for f in opened)  # parsed from memory, not the path
    assert enc.provenance["sha256"] == hashlib.sha256(payload).hexdigest()
    path.unlink()  # nothing left on disk: the payload alone gives the arrays
    from probe.analysis.encoders.embeddings_file import EmbeddingsEncoder
    again = EmbeddingsEncoder("e", path, hashlib.sha256(payload).hexdigest(), payload)
    assert again.embeddings.tolist() == np.arange(12, dtype=np.float32).reshape(3, 4).tolist()
    assert again.inputs_sha256 == "a" * 64
