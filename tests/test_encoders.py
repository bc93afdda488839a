"""Encoders from other code: probe export round trips (ONNX, torch.export), a foreign φ, the embeddings route.

Everything is real: the tiny pointmaze and humanoid runs of conftest, torch's own exporters,
onnxruntime, and the CLI in-process. ONNX's kernels (onnxruntime's Gemm, Gelu, LayerNorm) differ
from torch's in the last bits (up to ~2e-6 here), and a UMAP fit amplifies any such difference,
and so do the iteratively fitted probes (a logistic regression's held-out log loss moved by 1.3e-4), so for
ONNX the metrics that are direct functions of the embedding (:data:`EMBEDDING_SPACE`) are compared within
1e-5 and the others are not; the pt2 program runs torch's own kernels and matches every metric.
"""

from __future__ import annotations

import contextlib
import hashlib
import io
import json
from pathlib import Path

import numpy as np
import pytest
import torch

from probe.analysis.umap.metrics import METRICS, SEPARATION_METRICS
from probe.cli.main import main

PER_DIRECTION = 50
ALL_METRICS = METRICS + SEPARATION_METRICS
# closed-form or exactly reproducible functions of the embedding; the UMAP plane's metrics and the iteratively
# fitted probes (disjoint_* logistic regression, spectral_*) move with the last bits of the input
EMBEDDING_SPACE = ["knn_accuracy", "far_agreement", "silhouette_embedding", "kmeans_ari", "kmeans_nmi", "far_map",
                   "position_r2"]
HUMANOID = "humanoidmaze-medium-navigate-v0"
POINTMAZE = "pointmaze-medium-navigate-v0"


def run_cli(argv: list[str]) -> str:
    """The CLI in-process; asserts exit 0 and returns stdout."""
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        rc = main(argv)
    assert rc == 0, buf.getvalue()[-2000:]
    return buf.getvalue()


class ForeignPhi(torch.nn.Module):
    """A φ(s, g) written with plain torch.nn, not probe's classes."""

    def __init__(self, obs_dim: int, d: int = 16):
        super().__init__()
        torch.manual_seed(1)
        self.net = torch.nn.Sequential(torch.nn.Linear(2 * obs_dim, 32), torch.nn.Tanh(), torch.nn.Linear(32, d))

    def forward(self, s, g):
        """Normalised MLP of [s; g - s]."""
        z = self.net(torch.cat([s, g - s], dim=-1))
        return z / z.norm(dim=-1, keepdim=True).clamp_min(1e-6)


def export_onnx(module: torch.nn.Module, obs_dim: int, path: Path) -> Path:
    """``module`` exported with torch.onnx.export (inputs s, g; dynamic batch)."""
    batch = torch.export.Dim("batch")
    example = (torch.zeros(4, obs_dim), torch.zeros(4, obs_dim))
    with contextlib.redirect_stdout(io.StringIO()):
        torch.onnx.export(module.eval(), example, str(path), input_names=["s", "g"], output_names=["z"],
                          dynamic_shapes=({0: batch}, {0: batch}), dynamo=True, external_data=False)
    return path


def embed_inputs(model_path: Path, inputs: Path, out: Path) -> Path:
    """What a user's code does: embed the inputs file with onnxruntime, save embeddings.npz with its sha256."""
    import onnxruntime as ort

    x = np.load(inputs, allow_pickle=False)
    sess = ort.InferenceSession(str(model_path), providers=["CPUExecutionProvider"])
    emb = sess.run(None, {"s": x["s"], "g": x["g"]})[0]
    np.savez(out, embeddings=emb.astype(np.float32), inputs_sha256=hashlib.sha256(inputs.read_bytes()).hexdigest())
    return out


@pytest.fixture(scope="module")
def exported(tiny_runs, tmp_path_factory):
    """CARL of the tiny pointmaze runs exported by `probe export` to ONNX and pt2."""
    d = tmp_path_factory.mktemp("exported")
    run = tiny_runs / POINTMAZE / "carl" / "seed0"
    out = {}
    for fmt in ("onnx", "pt2"):
        printed = run_cli(["export", str(run), "--format", fmt, "--out", str(d / f"carl.{fmt}")])
        assert "max |difference|" in printed and (d / f"carl.{fmt}").stat().st_size > 0
        out[fmt] = d / f"carl.{fmt}"
    return out


def umap_metrics(tiny_pointmaze, tiny_runs, dest: Path, *extra: str) -> dict:
    """metrics.json of a `probe umap` run with CARL and ``extra`` options."""
    run_cli(["umap", "--dataset", str(tiny_pointmaze), "--out", str(tiny_runs), "--per-direction", str(PER_DIRECTION),
             "--methods", "carl", "--dest", str(dest), "--no-progress", *extra])
    return json.loads((dest / "metrics.json").read_text())


@pytest.mark.slow
def test_umap_round_trip_and_embeddings_route(tiny_pointmaze, tiny_runs, exported, tmp_path):
    """Exported CARL through --encoder gives the native run's metrics (pt2: all; ONNX: those in embedding space)
    within 1e-5; the embeddings route (probe inputs -> embedded here -> embeddings.npz) gives the ONNX route's."""
    inputs = tmp_path / "inputs.npz"
    printed = run_cli(["inputs", "umap", "--dataset", str(tiny_pointmaze), "--runs", str(tiny_runs),
                       "--per-direction", str(PER_DIRECTION), "--out", str(inputs)])
    assert hashlib.sha256(inputs.read_bytes()).hexdigest() in printed
    x = np.load(inputs, allow_pickle=False)
    assert x["s"].dtype == x["g"].dtype == np.float32 and x["s"].shape == x["g"].shape == (8 * PER_DIRECTION, 2)
    assert list(x["probe_names"]) == ["dataset", "fixed"] and set(x["label"]) == {0, 1, 2, 3}
    emb = embed_inputs(exported["onnx"], inputs, tmp_path / "embeddings.npz")
    m = umap_metrics(tiny_pointmaze, tiny_runs, tmp_path / "umap", "--encoder", f"onnx={exported['onnx']}",
                     "--encoder", f"pt2={exported['pt2']}", "--trust-code", str(exported["pt2"]),
                     "--encoder", f"file={emb}")
    methods = m["methods"]
    assert list(methods) == ["carl", "onnx", "pt2", "file"]
    assert methods["onnx"]["encoder"]["kind"] == "onnx" and methods["file"]["encoder"]["kind"] == "embeddings"
    for probe in ("dataset", "fixed"):
        native = methods["carl"]["probes"][probe]
        for key in ALL_METRICS:
            assert methods["pt2"]["probes"][probe][key] == pytest.approx(native[key], abs=1e-5), (probe, key)
        for key in EMBEDDING_SPACE:
            assert methods["onnx"]["probes"][probe][key] == pytest.approx(native[key], abs=1e-5), (probe, key)
        assert methods["file"]["probes"][probe] == methods["onnx"]["probes"][probe]
        assert set(m["paired"][probe]) == {"onnx", "pt2", "file"}  # the paired intervals against --reference carl
    # another --per-direction: other inputs, refused in one line before anything is written
    buf = io.StringIO()
    with contextlib.redirect_stderr(buf):
        assert main(["umap", "--dataset", str(tiny_pointmaze), "--out", str(tiny_runs), "--per-direction", "40",
                     "--methods", "carl", "--dest", str(tmp_path / "other"), "--no-progress",
                     "--encoder", f"file={emb}"]) == 2
    assert "made for other inputs" in buf.getvalue() and len(buf.getvalue().strip().splitlines()) == 1
    assert not (tmp_path / "other").exists()


@pytest.mark.slow
def test_foreign_encoder_through_umap_and_neighbours(tiny_pointmaze, tiny_runs, humanoid_file, humanoid_runs,
                                                     tmp_path):
    """A φ written here in plain torch, exported to ONNX, is a method of probe umap and probe neighbours."""
    phi2 = export_onnx(ForeignPhi(2), 2, tmp_path / "foreign2.onnx")
    m = umap_metrics(tiny_pointmaze, tiny_runs, tmp_path / "umap", "--encoder", f"mine={phi2}", "--projector",
                     str(tmp_path / "projector"))
    meta = (tmp_path / "projector" / "metadata.tsv").read_text().splitlines()
    assert meta[0].split("\t") == ["row", "probe", "direction", "segment"] and len(meta) == 1 + 8 * PER_DIRECTION
    mine = np.loadtxt(tmp_path / "projector" / "tensor-mine.tsv", dtype=np.float32, delimiter="\t")
    assert mine.shape == (8 * PER_DIRECTION, 16) and (tmp_path / "projector" / "tensor-carl.tsv").exists()
    assert m["methods"]["mine"]["encoder"]["out_dim"] == 16
    assert all(-1 <= m["methods"]["mine"]["probes"][p]["silhouette_embedding"] <= 1 for p in ("dataset", "fixed"))
    assert "mine" in m["paired"]["fixed"]
    phi69 = export_onnx(ForeignPhi(69), 69, tmp_path / "foreign69.onnx")
    run_cli(["neighbours", "--dataset", str(humanoid_file), "--out", str(humanoid_runs), "--reference", "fall",
             "--methods", "carl,random", "--top", "5", "--references", "3", "--no-video", "--no-progress",
             "--dest", str(tmp_path / "nb"), "--encoder", f"mine={phi69}", "--projector", str(tmp_path / "proj")])
    report = json.loads((tmp_path / "nb" / "neighbours.json").read_text())
    assert {p.name for p in (tmp_path / "proj").iterdir()} >= {"tensor-mine.tsv", "tensor-carl.tsv", "metadata.tsv"}
    assert report["outputs"]["projector"] == str(tmp_path / "proj")
    assert len(report["methods"]["mine"]["neighbours"]) == 5
    assert report["methods"]["mine"]["run"]["encoder"]["kind"] == "onnx"
    assert {c["a"] + "-" + c["b"] for c in report["comparisons"]["fall"]} >= {"mine-random", "carl-mine"}


@pytest.mark.slow
def test_neighbours_round_trip_and_embeddings_route(humanoid_file, humanoid_runs, tmp_path):
    """Exported humanoid CARL (ONNX, pt2) and the embeddings route find CARL's own top 30."""
    run = humanoid_runs / HUMANOID / "carl" / "seed0"
    files = {fmt: tmp_path / f"carl.{fmt}" for fmt in ("onnx", "pt2")}
    for fmt, path in files.items():
        run_cli(["export", str(run), "--format", fmt, "--out", str(path)])
    inputs = tmp_path / "inputs.npz"
    run_cli(["inputs", "neighbours", "--dataset", str(humanoid_file), "--runs", str(humanoid_runs),
             "--methods", "carl", "--out", str(inputs)])
    x = np.load(inputs, allow_pickle=False)
    assert x["s"].shape[1] == 69 and np.array_equal(x["segment"], np.arange(len(x["s"])))
    emb = embed_inputs(files["onnx"], inputs, tmp_path / "embeddings.npz")
    run_cli(["neighbours", "--dataset", str(humanoid_file), "--out", str(humanoid_runs), "--reference", "fall",
             "--methods", "carl", "--top", "30", "--bin", "8", "--references", "3", "--no-video", "--no-progress",
             "--dest", str(tmp_path / "nb"), "--encoder", f"onnx={files['onnx']}", "--encoder",
             f"pt2={files['pt2']}", "--trust-code", str(files["pt2"]), "--encoder", f"file={emb}"])
    report = json.loads((tmp_path / "nb" / "neighbours.json").read_text())
    rows = {m: [n["row"] for n in r["neighbours"]] for m, r in report["methods"].items()}
    assert len(rows["carl"]) == 30
    assert rows["onnx"] == rows["pt2"] == rows["file"] == rows["carl"]


def test_inputs_file_is_the_same_bytes_for_the_same_inputs(tiny_pointmaze, tmp_path):
    """An inputs file's sha256 names its inputs: written twice, the same bytes; np.load reads it without pickle."""
    from probe.analysis.encoders.inputs import members_sha256, umap_members, write_inputs
    from probe.analysis.umap.study import build_probe_sets
    from probe.data import datasets

    sets, _ = build_probe_sets(datasets.resolve_dataset(None, tiny_pointmaze), 10, 20, 0, ["fixed"])
    members = umap_members(sets)
    a, b = write_inputs(tmp_path / "a.npz", members), write_inputs(tmp_path / "b.npz", members)
    assert a == b == members_sha256(members) == hashlib.sha256((tmp_path / "a.npz").read_bytes()).hexdigest()
    x = np.load(tmp_path / "a.npz", allow_pickle=False)
    np.testing.assert_array_equal(x["s"], sets["fixed"].s.astype(np.float32))
    np.testing.assert_array_equal(x["segment"], sets["fixed"].start_index)


def test_kind_is_decided_by_content_not_suffix(tmp_path):
    """An ONNX file named .npz is read as ONNX, an npz named .onnx as embeddings; the suffix is not trusted."""
    from probe.analysis.encoders.load import detect

    onnx_bytes = export_onnx(ForeignPhi(2), 2, tmp_path / "phi.onnx").read_bytes()
    buf = io.BytesIO()
    np.savez(buf, embeddings=np.zeros((2, 3), np.float32), inputs_sha256="0" * 64)
    assert detect(Path("x.npz"), onnx_bytes) == "onnx"
    assert detect(Path("x.onnx"), buf.getvalue()) == "embeddings"
    module = ForeignPhi(2)
    program = torch.export.export(module, (torch.zeros(3, 2), torch.zeros(3, 2)))
    pt2 = tmp_path / "phi.pt2"
    torch.export.save(program, pt2)
    assert detect(Path("x.onnx"), pt2.read_bytes()) == "pt2"


def test_an_external_encoder_is_probed_without_any_trained_run(tiny_pointmaze, tmp_path):
    """A user with only their own φ (no probe runs): `probe inputs umap` and `probe umap --encoder` take the env
    family's k, beside the random encoder; the embeddings route gives the ONNX route's embedding-space metrics."""
    empty = tmp_path / "no-runs"
    empty.mkdir()
    onnx = export_onnx(ForeignPhi(2), 2, tmp_path / "foreign.onnx")
    common = ["--dataset", str(tiny_pointmaze), "--probe", "fixed", "--per-direction", "20"]
    run_cli(["inputs", "umap", *common, "--runs", str(empty), "--out", str(tmp_path / "inputs.npz")])
    emb = embed_inputs(onnx, tmp_path / "inputs.npz", tmp_path / "embeddings.npz")
    metrics = {}
    for name, path in [("viaonnx", onnx), ("viafile", emb)]:
        run_cli(["umap", *common, "--out", str(empty), "--encoder", f"{name}={path}", "--dest", str(tmp_path / name),
                 "--no-progress"])
        metrics[name] = json.loads((tmp_path / name / "metrics.json").read_text())
        assert set(metrics[name]["summary"]["fixed"]) == {"random", name}
        assert int(metrics[name]["k"]) == 25  # pointmaze's default k: there is no run to take it from
    for key in EMBEDDING_SPACE:
        a = metrics["viaonnx"]["summary"]["fixed"]["viaonnx"][key]["mean"]
        b = metrics["viafile"]["summary"]["fixed"]["viafile"][key]["mean"]
        assert a == pytest.approx(b, abs=1e-5), key
