"""Image encoders (``--encoder`` files whose inputs s, g are uint8 [N, 64, 64, 3]): the contract read from the file,
uint8 batches, the refusals, the inputs files of image pairs and ``probe export`` of a CNN φ.

The models are small CNNs in plain torch, exported with torch's own exporters and run on onnxruntime;
the visual dataset is :func:`tiny_visual_data`: 300 steps of the shipped humanoid sample (its qpos and
trajectory ends) with synthetic 64 x 64 frames drawn from each step's (x, y), since rendering is the data
stage's and is slow here.
"""

from __future__ import annotations

import contextlib
import hashlib
import io
from pathlib import Path

import numpy as np
import pytest
import torch
from test_bad_inputs import refused

from probe.analysis.encoders import inputs as inputs_mod
from probe.analysis.encoders import layout
from probe.analysis.encoders.embeddings_file import EmbeddingsEncoder
from probe.analysis.encoders.export import export_module, input_shape
from probe.analysis.encoders.load import load_encoder
from probe.core.errors import ProbeError

ROOT = Path(__file__).resolve().parents[1]
SAMPLE = ROOT / "probe" / "data" / "samples" / "humanoidmaze-medium-navigate-v0.npz"
POINTMAZE = "pointmaze-medium-navigate-v0"
TRAJECTORIES, STEPS = 3, 100  # 300 frames


def tiny_visual_data(trajectories: int = TRAJECTORIES, steps: int = STEPS) -> dict:
    """A visual-humanoidmaze dataset as the loader gives one: ``steps`` steps of each of the first ``trajectories``
    trajectories of the shipped sample (qpos, qvel, actions), ``observations`` uint8 [N, 64, 64, 3] frames with a
    bright square where the humanoid's (x, y) falls on a 64 x 64 map, ``terminals`` and ``valids`` of OGBench."""
    with np.load(SAMPLE) as z:
        ends = np.flatnonzero(z["terminals"])[:trajectories]
        starts = np.concatenate([[0], ends[:-1] + 1])
        rows = np.concatenate([np.arange(a, a + steps) for a in starts])
        out = {k: z[k][rows] for k in ("actions", "qpos", "qvel")}
    n = len(rows)
    terminals = np.zeros(n, bool)
    terminals[steps - 1::steps] = True
    xy = out["qpos"][:, :2]
    pix = np.clip(((xy - xy.min(0)) / np.ptp(xy, 0).clip(1e-6) * 56).astype(int) + 4, 4, 60)
    frames = np.full((n, 64, 64, 3), 40, np.uint8)
    for i, (u, v) in enumerate(pix):
        frames[i, v - 3:v + 3, u - 3:u + 3] = (230, 120 + (i % 100), 30)
    out.update(observations=frames, terminals=terminals, valids=(~terminals).astype(np.float32))
    return out


class StackedCNN(torch.nn.Module):
    """A stand-in CNN φ of the visual run's interface: ``embed(s, g)`` on uint8 NHWC frames, [s; g] stacked on the
    channel axis (C = 6) as OGBench's visual goal encoder stacks them, converted to float inside."""

    obs_shape = (64, 64, 3)

    def __init__(self, d: int = 8):
        super().__init__()
        torch.manual_seed(0)
        self.net = torch.nn.Sequential(torch.nn.Conv2d(6, 8, 4, stride=4), torch.nn.ReLU(),
                                       torch.nn.Conv2d(8, 8, 4, stride=4), torch.nn.ReLU(), torch.nn.Flatten(),
                                       torch.nn.Linear(8 * 4 * 4, d))

    def embed(self, s, g):
        """φ(s, g) of uint8 frames [N, 64, 64, 3]."""
        x = torch.cat([s, g], dim=-1).permute(0, 3, 1, 2).float() / 255.0
        return self.net(x)

    def forward(self, s, g):
        """φ(s, g)."""
        return self.embed(s, g)


class Layout(torch.nn.Module):
    """A φ of any input layout that sums each input (exported with the layouts the contract refuses)."""

    def forward(self, s, g):
        """[N, 2]: the sums of s and g."""
        return torch.stack([s.flatten(1).float().sum(1), g.flatten(1).float().sum(1)], dim=1)


def onnx_file(path: Path, module: torch.nn.Module, rows: tuple[int, ...], dtype=torch.uint8) -> Path:
    """``module`` exported with torch.onnx.export: inputs s, g of ``rows`` and ``dtype``, the batch dynamic."""
    batch = torch.export.Dim("batch")
    example = tuple(torch.zeros(2, *rows, dtype=dtype) for _ in range(2))
    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
        torch.onnx.export(module.eval(), example, str(path), input_names=["s", "g"], output_names=["z"],
                          dynamic_shapes=({0: batch}, {0: batch}), dynamo=True, external_data=False)
    return path


def pt2_file(path: Path, module: torch.nn.Module, rows: tuple[int, ...], dtype=torch.uint8) -> Path:
    """``module`` saved with torch.export.save (inputs of ``rows`` and ``dtype``, the batch dynamic)."""
    batch = torch.export.Dim("batch")
    example = tuple(torch.zeros(2, *rows, dtype=dtype) for _ in range(2))
    torch.export.save(torch.export.export(module.eval(), example, dynamic_shapes=({0: batch}, {0: batch})), path)
    return path


@pytest.fixture(scope="module")
def cnn_onnx(tmp_path_factory) -> Path:
    """The stand-in CNN φ as an ONNX image encoder."""
    return onnx_file(tmp_path_factory.mktemp("cnn") / "cnn.onnx", StackedCNN(), (64, 64, 3))


@pytest.fixture(scope="module")
def visual():
    """The tiny visual dataset and its segment index at k = 10."""
    from probe.data.segments import SegmentIndex

    data = tiny_visual_data()
    return data, SegmentIndex(data, 10, 1)


def frames(n: int, seed: int = 0) -> np.ndarray:
    """``n`` random uint8 frames [n, 64, 64, 3]."""
    return np.random.default_rng(seed).integers(0, 256, size=(n, 64, 64, 3), dtype=np.uint8)


def test_an_onnx_image_encoder_is_read_from_the_file_and_embeds_uint8_batches(cnn_onnx, monkeypatch):
    enc = load_encoder("cnn", cnn_onnx)
    assert enc.image is True and enc.in_dim is None
    seen = []
    forward = enc.forward
    monkeypatch.setattr(enc, "forward", lambda s, g, device: seen.append((s.dtype, len(s))) or forward(s, g, device))
    s, g = frames(600, 1), frames(600, 2)
    z = enc.embed(s, g)
    with torch.no_grad():
        want = StackedCNN().embed(torch.from_numpy(s), torch.from_numpy(g)).numpy()
    assert np.abs(z - want).max() < 1e-5
    assert {d for d, _ in seen} == {np.dtype(np.uint8)}  # never float: each batch converted inside the model
    assert [n for _, n in seen] == [256, 256, 88]  # layout.IMAGE_BATCH pairs a batch


def test_a_pt2_image_encoder_is_read_from_its_placeholders(tmp_path):
    path = pt2_file(tmp_path / "cnn.pt2", StackedCNN(), (64, 64, 3))
    enc = load_encoder("cnn", path, trust_code=True)
    assert enc.image is True
    s, g = frames(5, 3), frames(5, 4)
    with torch.no_grad():
        want = StackedCNN().embed(torch.from_numpy(s), torch.from_numpy(g)).numpy()
    assert np.abs(enc.embed(s, g) - want).max() < 1e-6


@pytest.mark.parametrize("rows,dtype,expect", [
    ((3, 64, 64), torch.uint8, "channels first (NCHW)"),
    ((64, 64, 3), torch.float32, "float32 [N, 64, 64, 3]; probe feeds images as uint8"),
    ((32, 32, 3), torch.uint8, "uint8 [N, 32, 32, 3]; probe's image encoders take"),
    ((64, 64), torch.uint8, "has rank 3"),
    ((12288,), torch.uint8, "is uint8 [N, 12288]"),
])
@pytest.mark.parametrize("fmt", ["onnx", "pt2"])
def test_a_wrong_image_layout_is_refused_in_one_line(tmp_path, rows, dtype, expect, fmt):
    path = (onnx_file if fmt == "onnx" else pt2_file)(tmp_path / f"bad.{fmt}", Layout(), rows, dtype)
    with pytest.raises(ProbeError) as err:
        load_encoder("bad", path, trust_code=True)
    assert expect in str(err.value) and "\n" not in str(err.value)


def test_an_image_encoder_on_a_state_dataset_is_refused_by_the_cli(capsys, cnn_onnx, tiny_pointmaze, tiny_runs,
                                                                   tmp_path):
    argv = ["umap", "--dataset", str(tiny_pointmaze), "--out", str(tiny_runs), "--per-direction", "20",
            "--methods", "carl", "--dest", str(tmp_path / "dest"), "--no-progress", "--encoder", f"cnn={cnn_onnx}"]
    refused(capsys, argv, "is an image encoder (s, g uint8 [N, 64, 64, 3] (NHWC)), but", tiny_runs / POINTMAZE)
    assert not (tmp_path / "dest").exists()


def test_the_layouts_of_encoder_and_dataset_must_match(cnn_onnx, tmp_path, visual):
    data, _ = visual
    image = load_encoder("cnn", cnn_onnx)
    image.check_observations(data["observations"], "visual-humanoidmaze-medium-navigate-v0")
    with pytest.raises(ProbeError, match="is an image encoder .* but humanoidmaze-medium-navigate-v0 has state"):
        image.check_observations(np.zeros((10, 69), np.float32), "humanoidmaze-medium-navigate-v0")
    state = load_encoder("mlp", onnx_file(tmp_path / "mlp.onnx", Layout(), (69,), torch.float32))
    assert state.image is False
    with pytest.raises(ProbeError, match="is a state encoder .* but visual-humanoidmaze-medium-navigate-v0 is a "
                                         "visual dataset"):
        state.check_observations(data["observations"], "visual-humanoidmaze-medium-navigate-v0")
    state.check_observations(np.zeros((10, 69), np.float32), "humanoidmaze-medium-navigate-v0")
    state.check_observations(((10, 69), np.dtype(np.float32)), "humanoidmaze-medium-navigate-v0")  # an npz header
    with pytest.raises(ProbeError, match="is a state encoder"):
        state.check_observations(((300, 64, 64, 3), np.dtype(np.uint8)), "visual-humanoidmaze-medium-navigate-v0")
    with pytest.raises(ProbeError, match="takes images uint8"):  # float frames handed to it: refused, not cast
        image.embed(np.zeros((2, 64, 64, 3), np.float32), np.zeros((2, 64, 64, 3), np.float32))


def test_segments_of_a_visual_dataset_embed_as_uint8(cnn_onnx, visual):
    data, index = visual
    enc = load_encoder("cnn", cnn_onnx)
    emb, info, _ = enc.embed_segments(inputs_mod.segments_for(data, index, "0" * 64), progress=False)
    obs = torch.from_numpy(data["observations"])
    with torch.no_grad():
        want = StackedCNN().embed(obs[index.starts], obs[index.goal_indices(index.starts, index.k)]).numpy()
    assert emb.shape == (len(index), 8) and np.abs(emb - want).max() < 1e-5
    assert info["k"] == 10


def test_an_inputs_file_of_image_pairs_is_uint8_in_bounded_chunks_and_the_embeddings_route_works(
        cnn_onnx, visual, tmp_path, monkeypatch):
    data, index = visual
    monkeypatch.setattr(inputs_mod, "CHUNK_BYTES", 40 * 64 * 64 * 3)  # 40 frames a chunk: several chunks here
    members = inputs_mod.segment_members(data, index)
    shape, dtype, chunks = members["s"]
    sizes = [len(c) for c in chunks()]
    assert dtype == np.uint8 and shape == (len(index), 64, 64, 3)
    assert max(sizes) == 40 and sum(sizes) == len(index)
    path = tmp_path / "inputs.npz"
    sha = inputs_mod.write_inputs(path, members)
    assert sha == hashlib.sha256(path.read_bytes()).hexdigest()
    assert inputs_mod.stored_layout(path) == ("uint8", (len(index), 64, 64, 3))
    with np.load(path, allow_pickle=False) as x:
        assert np.array_equal(x["s"], data["observations"][index.starts])
        s, g = x["s"], x["g"]
    import onnxruntime as ort  # the user's own code: embed the file's rows, save them with its sha256

    z = ort.InferenceSession(str(cnn_onnx), providers=["CPUExecutionProvider"]).run(None, {"s": s, "g": g})[0]
    np.savez(tmp_path / "emb.npz", embeddings=z.astype(np.float32), inputs_sha256=sha)
    enc = load_encoder("mine", tmp_path / "emb.npz")
    assert isinstance(enc, EmbeddingsEncoder) and enc.image is None
    enc.check_observations(data["observations"], "visual")  # the inputs file decides, by its sha256
    emb, _, _ = enc.embed_segments(inputs_mod.segments_for(data, index, "0" * 64), progress=False)
    assert np.array_equal(emb, z)


@pytest.mark.parametrize("fmt", ["onnx", "pt2"])
def test_export_of_a_cnn_phi_round_trips(tmp_path, fmt):
    model = StackedCNN()
    shape = input_shape(model, {"obs_dim": 64 * 64 * 3, "obs_shape": [64, 64, 3]})
    assert shape == layout.IMAGE_SHAPE and input_shape(model, {"obs_dim": 12288}) == layout.IMAGE_SHAPE
    facts = export_module(model, fmt, tmp_path / f"phi.{fmt}", shape, "carl")
    assert facts["input_dtype"] == "uint8" and facts["input_shape"] == [64, 64, 3] and facts["rep_dim"] == 8
    assert facts["max_abs_diff"] <= 1e-5
    enc = load_encoder("carl", tmp_path / f"phi.{fmt}", trust_code=True)
    assert enc.image is True
    with pytest.raises(ProbeError, match="frames are \\[32, 32, 3\\]"):
        input_shape(model, {"obs_shape": [32, 32, 3]})


def image_graph(*nodes, initializers=()):
    """An ONNX image φ by hand: inputs s, g uint8 [N, 64, 64, 3], ``x`` = Flatten(Cast(s)) [N, 12288] float, then
    ``nodes`` ending in ``phi``."""
    from onnx import TensorProto, helper

    head = [helper.make_node("Cast", ["s"], ["f"], to=TensorProto.FLOAT), helper.make_node("Flatten", ["f"], ["x"])]
    graph = helper.make_graph(head + list(nodes), "phi",
                              [helper.make_tensor_value_info(n, TensorProto.UINT8, ["N", 64, 64, 3]) for n in "sg"],
                              [helper.make_tensor_value_info("phi", TensorProto.FLOAT, None)],
                              initializer=list(initializers))
    return helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)], ir_version=9)


def test_the_hardening_holds_for_image_encoders(tmp_path, monkeypatch):
    """One image pair is probed first, under the timer and the width cap; external data is refused."""
    from onnx import TensorProto, helper

    axes = helper.make_tensor("axes", TensorProto.INT64, [1], [1])
    wide = image_graph(helper.make_node("ReduceSum", ["x", "axes"], ["one"], keepdims=1),
                       helper.make_node("Constant", [], ["shape"],
                                        value=helper.make_tensor("w", TensorProto.INT64, [2], [1, 10**7])),
                       helper.make_node("Expand", ["one", "shape"], ["phi"]), initializers=[axes])
    (tmp_path / "wide.onnx").write_bytes(wide.SerializeToString())
    enc = load_encoder("wide", tmp_path / "wide.onnx")
    assert enc.image is True
    rows = []
    run = enc._run
    monkeypatch.setattr(enc, "_run", lambda s, g, options=None: rows.append(len(s)) or run(s, g, options))
    with pytest.raises(ProbeError, match="width 10000000, more than the 65536"):
        enc.embed(frames(300), frames(300, 1))
    assert rows == [1]  # one image pair, never a batch of 256
    weight = helper.make_tensor("w", TensorProto.FLOAT, [12288, 4], np.zeros(12288 * 4, np.float32))
    weight.ClearField("float_data")
    weight.data_location = TensorProto.EXTERNAL
    entry = weight.external_data.add()
    entry.key, entry.value = "location", "weights.bin"
    outside = image_graph(helper.make_node("MatMul", ["x", "w"], ["phi"]), initializers=[weight])
    (tmp_path / "outside.onnx").write_bytes(outside.SerializeToString())
    with pytest.raises(ProbeError, match="in an external data file, which probe never opens"):
        load_encoder("outside", tmp_path / "outside.onnx")
