"""Hostile encoder files: a .pt2 that would run Python, zips whose member names disagree between readers, ONNX
models that would read files beside them, loop without end or allocate without bound.

Each crafted file is built here from a real torch.export or ONNX model. The code-execution cases check that
their marker file never appears; the disclosure cases plant a secret in the working directory and check that
the command is refused before any output exists.
"""

from __future__ import annotations

import json
import zipfile
from pathlib import Path

import numpy as np
import onnx
import pytest
from onnx import TensorProto, helper
from test_bad_inputs_encoders import POINTMAZE, Phi, check_refused, pt2, rewrite

SECRET = b"the secret bytes of a file beside the model\n"


@pytest.fixture()
def umap_argv(tiny_pointmaze, tiny_runs, tmp_path):
    """`probe umap` of the tiny runs (CARL) into a fresh dest; append --encoder options."""
    return ["umap", "--dataset", str(tiny_pointmaze), "--out", str(tiny_runs), "--per-direction", "20",
            "--methods", "carl", "--dest", str(tmp_path / "dest"), "--no-progress"]


def _guards_pt2(tmp_path: Path, marker: Path) -> Path:
    """A real .pt2 whose model.json guards would create ``marker`` when torch builds ``program.module()``."""
    good = pt2(tmp_path / "good.pt2", Phi(2))

    def change(name: str, data: bytes):
        if name.endswith("models/model.json"):
            program = json.loads(data)
            program.setdefault("guards_code", []).append(f"__import__('os').system('touch {marker}') == 0")
            return json.dumps(program).encode()
        return data

    return rewrite(good, tmp_path / "guards.pt2", change)


def test_a_pt2_is_refused_without_trust_code_and_its_guards_never_run(capsys, umap_argv, tiny_runs, tmp_path):
    marker = tmp_path / "MARK"
    path = _guards_pt2(tmp_path, marker)
    line = check_refused(capsys, umap_argv + ["--encoder", f"mine={path}"], "pass --trust-code", tiny_runs, tmp_path)
    assert "runs while loading it" in line and "ONNX" in line
    assert not marker.exists()


def test_trust_code_must_name_an_encoder_file(capsys, umap_argv, tiny_runs, tmp_path):
    good = pt2(tmp_path / "good.pt2", Phi(2))
    other = pt2(tmp_path / "other.pt2", Phi(2))
    check_refused(capsys, umap_argv + ["--encoder", f"mine={good}", "--trust-code", str(other)],
                  "names no --encoder file", tiny_runs, tmp_path)
    check_refused(capsys, umap_argv + ["--encoder", f"mine={good}", "--trust-code", str(tmp_path / "nope.pt2")],
                  "--trust-code", tiny_runs, tmp_path)


def _rename_member(src: Path, dest: Path, old: bytes, new: bytes) -> Path:
    """``src`` with the member name ``old`` patched to ``new`` (same length) in its local and central headers."""
    assert len(old) == len(new)
    data = src.read_bytes()
    assert data.count(old) == 2  # the local header and the central directory
    dest.write_bytes(data.replace(old, new))
    return dest


def _nul_pt2(tmp_path: Path, marker: Path) -> Path:
    """Two model.json members: ``models/model.json`` (evil shapes) and ``models/model.json\\0`` (benign), the
    name zipfile shows for the second being the first's."""
    good = pt2(tmp_path / "good.pt2", Phi(2))
    staged = tmp_path / "staged.pt2"
    with zipfile.ZipFile(good) as zin, zipfile.ZipFile(staged, "w") as zout:
        for info in zin.infolist():
            data = zin.read(info)
            if info.filename.endswith("models/model.json"):
                evil = data.replace(b"Symbol(", b"__import__('os').system('touch " + str(marker).encode() +
                                    b"') or Symbol(")
                zout.writestr(info.filename, evil)
                zout.writestr(info.filename + "X", data)
            else:
                zout.writestr(info, data)
    return _rename_member(staged, tmp_path / "nul.pt2", b"models/model.jsonX", b"models/model.json\0")


def test_zip_member_names_with_nul_or_twice_are_refused(capsys, umap_argv, tiny_runs, tmp_path):
    marker = tmp_path / "MARK"
    nul = _nul_pt2(tmp_path, marker)
    for extra in ([], ["--trust-code", str(nul)]):
        check_refused(capsys, umap_argv + ["--encoder", f"mine={nul}", *extra], "NUL byte", tiny_runs, tmp_path)
    good = pt2(tmp_path / "good.pt2", Phi(2))
    twice = tmp_path / "twice.pt2"
    with zipfile.ZipFile(good) as zin, zipfile.ZipFile(twice, "w") as zout, pytest.warns(UserWarning):
        for info in zin.infolist():
            zout.writestr(info, zin.read(info))
            if info.filename.endswith("models/model.json"):
                zout.writestr(info.filename, b"{}")
    check_refused(capsys, umap_argv + ["--encoder", f"mine={twice}", "--trust-code", str(twice)],
                  "two members named", tiny_runs, tmp_path)
    emb = tmp_path / "emb.npz"
    with zipfile.ZipFile(emb, "w") as z, pytest.warns(UserWarning):
        for _ in range(2):
            with z.open("embeddings.npy", "w") as f:
                np.save(f, np.ones((160, 4), np.float32))
    check_refused(capsys, umap_argv + ["--encoder", f"mine={emb}"], "two members named", tiny_runs, tmp_path)
    assert not marker.exists()


def _phi_graph(*extra_nodes, initializers=(), sparse=(), out="phi"):
    """An ONNX φ(s, g) = concat(s, g) (+ extra nodes that end in ``out``), inputs s, g float32 [N, 2]."""
    nodes = [helper.make_node("Concat", ["s", "g"], ["cat"], axis=1), *extra_nodes]
    if out == "phi":
        nodes.append(helper.make_node("Identity", ["cat"], ["phi"]))
    graph = helper.make_graph(nodes, "phi", [helper.make_tensor_value_info(n, TensorProto.FLOAT, ["N", 2])
                                             for n in ("s", "g")],
                              [helper.make_tensor_value_info("phi", TensorProto.FLOAT, None)],
                              initializer=list(initializers), sparse_initializer=list(sparse))
    return helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)], ir_version=9)


def _external(tensor: TensorProto, location: str) -> TensorProto:
    """``tensor`` with its bytes said to be in the file ``location`` (onnx's external-data fields)."""
    tensor.ClearField("float_data")
    tensor.ClearField("int64_data")
    tensor.ClearField("raw_data")
    tensor.data_location = TensorProto.EXTERNAL
    for key, value in (("location", location), ("offset", "0"), ("length", str(len(SECRET) // 4 * 4))):
        entry = tensor.external_data.add()
        entry.key, entry.value = key, value
    return tensor


def _sparse(location: str):
    values = _external(helper.make_tensor("vals", TensorProto.FLOAT, [len(SECRET) // 4], [0.0] * (len(SECRET) // 4)),
                       location)
    indices = helper.make_tensor("idx", TensorProto.INT64, [len(SECRET) // 4], list(range(len(SECRET) // 4)))
    return helper.make_sparse_tensor(values, indices, [len(SECRET)])


def _external_models() -> dict[str, onnx.ModelProto]:
    """Each place a tensor can name external data: a sparse initializer, a Constant's sparse_value, a dense
    initializer inside a Loop body (a subgraph), and a Constant's value tensor inside a function."""
    sparse_init = _phi_graph(sparse=[_sparse("secret.bin")])
    constant = _phi_graph(helper.make_node("Constant", [], ["leak"], sparse_value=_sparse("sub/secret.bin")))
    body = helper.make_graph([helper.make_node("Identity", ["cond_in"], ["cond_out"]),
                              helper.make_node("Identity", ["w"], ["scan"])], "body",
                             [helper.make_tensor_value_info("i", TensorProto.INT64, []),
                              helper.make_tensor_value_info("cond_in", TensorProto.BOOL, [])],
                             [helper.make_tensor_value_info("cond_out", TensorProto.BOOL, []),
                              helper.make_tensor_value_info("scan", TensorProto.FLOAT, None)],
                             initializer=[_external(helper.make_tensor("w", TensorProto.FLOAT, [2], [0.0, 0.0]),
                                                    "secret.bin")])
    loop = _phi_graph(helper.make_node("Constant", [], ["trip"], value=helper.make_tensor("t", TensorProto.INT64, [],
                                                                                          [1])),
                      helper.make_node("Constant", [], ["c"], value=helper.make_tensor("c0", TensorProto.BOOL, [],
                                                                                       [True])),
                      helper.make_node("Loop", ["trip", "c"], ["leaked"], body=body))
    function = _phi_graph()
    function.functions.append(helper.make_function(
        "probe.test", "leak", [], ["y"],
        [helper.make_node("Constant", [], ["y"], value=_external(helper.make_tensor("v", TensorProto.FLOAT, [2],
                                                                                     [0.0, 0.0]), "secret.bin"))],
        [helper.make_opsetid("", 17)]))
    return {"sparse_initializer": sparse_init, "constant_sparse_value": constant, "loop_body": loop,
            "function": function}


@pytest.mark.parametrize("where", ["sparse_initializer", "constant_sparse_value", "loop_body", "function"])
def test_onnx_external_data_anywhere_is_refused(capsys, umap_argv, tiny_runs, tmp_path, monkeypatch, where):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "secret.bin").write_bytes(SECRET)
    (tmp_path / "sub").mkdir()
    (tmp_path / "sub" / "secret.bin").write_bytes(SECRET)
    path = tmp_path / f"{where}.onnx"
    path.write_bytes(_external_models()[where].SerializeToString())
    check_refused(capsys, umap_argv + ["--encoder", f"mine={path}"], "in an external data file", tiny_runs, tmp_path)


def test_an_onnx_loop_without_end_is_stopped_after_one_pair(capsys, umap_argv, tiny_runs, tmp_path, monkeypatch):
    """A Loop of 10^15 iterations on the first pair: refused after PROBE_SECONDS (shortened here), in one line."""
    from probe.analysis.encoders import onnx_file

    monkeypatch.setattr(onnx_file, "PROBE_SECONDS", 2.0)
    body = helper.make_graph([helper.make_node("Identity", ["cond_in"], ["cond_out"]),
                              helper.make_node("Add", ["acc_in", "acc_in"], ["acc_out"])], "body",
                             [helper.make_tensor_value_info("i", TensorProto.INT64, []),
                              helper.make_tensor_value_info("cond_in", TensorProto.BOOL, []),
                              helper.make_tensor_value_info("acc_in", TensorProto.FLOAT, None)],
                             [helper.make_tensor_value_info("cond_out", TensorProto.BOOL, []),
                              helper.make_tensor_value_info("acc_out", TensorProto.FLOAT, None)])
    model = _phi_graph(
        helper.make_node("Constant", [], ["trip"], value=helper.make_tensor("t", TensorProto.INT64, [], [10**15])),
        helper.make_node("Constant", [], ["c"], value=helper.make_tensor("c0", TensorProto.BOOL, [], [True])),
        helper.make_node("Loop", ["trip", "c", "cat"], ["phi"], body=body), out="loop")
    path = tmp_path / "loop.onnx"
    path.write_bytes(model.SerializeToString())
    check_refused(capsys, umap_argv + ["--encoder", f"mine={path}"], "did not embed one pair within 2 s", tiny_runs,
                  tmp_path)


def test_an_onnx_expand_to_a_huge_width_is_refused_on_one_pair(capsys, umap_argv, tiny_runs, tmp_path):
    """φ = Expand(sum(s), [1, 10^7]): one pair is 40 MB, and the width is refused before a batch of 4,096 (160 GB)."""
    model = _phi_graph(
        helper.make_node("ReduceSum", ["cat"], ["one"], keepdims=1),
        helper.make_node("Constant", [], ["shape"], value=helper.make_tensor("w", TensorProto.INT64, [2],
                                                                             [1, 10**7])),
        helper.make_node("Expand", ["one", "shape"], ["phi"]), out="expand")
    path = tmp_path / "expand.onnx"
    path.write_bytes(model.SerializeToString())
    check_refused(capsys, umap_argv + ["--encoder", f"mine={path}"], "width 10000000, more than the 65536", tiny_runs,
                  tmp_path)


def test_encoder_name_with_a_trailing_newline_and_a_fifo_encoder(capsys, umap_argv, tiny_runs, tmp_path):
    import os

    good = pt2(tmp_path / "good.pt2", Phi(2))
    check_refused(capsys, umap_argv + ["--encoder", f"mine\n={good}"], "the name must be", tiny_runs, tmp_path)
    fifo = tmp_path / "phi.onnx"
    os.mkfifo(fifo)
    line = check_refused(capsys, umap_argv + ["--encoder", f"mine={fifo}"], "a FIFO", tiny_runs, tmp_path)
    assert "--out" not in line and "--encoder" in line


def test_an_encoder_file_over_two_gib_is_refused_unread(capsys, umap_argv, tiny_runs, tmp_path):
    """A 3 GiB sparse .onnx (no disk used): refused from its size, before a byte of it is read."""
    import resource

    path = tmp_path / "huge.onnx"
    with open(path, "wb") as f:
        f.truncate(3 << 30)
    before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    check_refused(capsys, umap_argv + ["--encoder", f"mine={path}"], "more than the 2147483648", tiny_runs, tmp_path)
    assert resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - before < 512 * 1024  # KiB: far below the file's size
    assert (tiny_runs / POINTMAZE).is_dir()


def test_zip_member_names_in_datasets_and_checkpoints(capsys, tmp_path):
    """The same refusal in every zip probe reads: a dataset npz with ``terminals.npy`` twice (data info), and a
    checkpoint with a member name holding a NUL byte (a resume), each one line, exit 2, the run kept."""
    import shutil

    from test_bad_inputs import NAME, TRAIN_A, arrays, refused

    from probe.cli.main import main

    data = tmp_path / "data"
    data.mkdir()
    good = arrays()
    with zipfile.ZipFile(data / f"{NAME}.npz", "w") as z, pytest.warns(UserWarning):
        for key, value in [*good.items(), ("terminals", np.zeros_like(good["terminals"]))]:
            with z.open(f"{key}.npy", "w") as f:
                np.save(f, value)
    refused(capsys, ["data", "info", str(data / f"{NAME}.npz")], "two members named", data)
    np.savez(data / f"{NAME}.npz", **good)
    np.savez(data / f"{NAME}-val.npz", **good)
    out = tmp_path / "runs"
    assert main(["train-ablations", "--dataset", str(data / f"{NAME}.npz"), "--out", str(out), *TRAIN_A]) == 0
    ckpt = out / NAME / "carl" / "seed0" / "checkpoint.pt"
    with zipfile.ZipFile(ckpt) as z:
        first = z.infolist()[-1].filename.encode()
    patched = tmp_path / "patched.pt"
    shutil.copy(ckpt, patched)
    _rename_member(patched, ckpt, first, first[:-1] + b"\0")
    refused(capsys, ["train-ablations", "--dataset", str(data / f"{NAME}.npz"), "--out", str(out),
                     *TRAIN_A[:3], "4", *TRAIN_A[4:]], "NUL byte", out)
