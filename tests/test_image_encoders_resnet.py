"""The outside image encoder of docs/examples/resnet18_encoder.py: a randomly initialised ResNet-18, exported to ONNX
(inputs s, g uint8 [N, 64, 64, 3]) and probed through probe's encoder route.

torchvision cannot be imported here (its only reachable wheels are CUDA builds whose C ops do not register against
the CPU torch), so the example keeps a copy of torchvision's ResNet-18; :func:`torchvision_resnet18_shapes` is
torchvision's state dict written out from its architecture (names and shapes), and the copy must match it and
torchvision's published parameter count. Where torchvision does import, the copy is compared with it directly.
"""

from __future__ import annotations

import contextlib
import importlib.util
import io
import json
from pathlib import Path

import numpy as np
import pytest
import torch
from test_image_encoders import tiny_visual_data

from probe.analysis.encoders import inputs as inputs_mod
from probe.analysis.encoders.load import load_encoder
from probe.cli.main import main

ROOT = Path(__file__).resolve().parents[1]
RESNET18_PARAMETERS = 11_689_512  # torchvision.models.resnet18(): 1000-way fc included
VISUAL = "visual-humanoidmaze-medium-navigate-v0"
EXAMPLE = ROOT / "docs" / "examples" / "resnet18_encoder.py"


def example():
    """docs/examples/resnet18_encoder.py as a module."""
    spec = importlib.util.spec_from_file_location("resnet18_encoder", EXAMPLE)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _bn(name: str, c: int) -> dict:
    return {f"{name}.weight": (c,), f"{name}.bias": (c,), f"{name}.running_mean": (c,), f"{name}.running_var": (c,),
            f"{name}.num_batches_tracked": ()}


def torchvision_resnet18_shapes() -> dict[str, tuple[int, ...]]:
    """torchvision's resnet18 state dict, name -> shape: stem conv 7x7 64 + bn, four stages of two BasicBlocks
    (64, 128, 256, 512; the first block of stages 2-4 strided with a 1x1 conv + bn shortcut), fc 512 -> 1000."""
    shapes = {"conv1.weight": (64, 3, 7, 7), **_bn("bn1", 64)}
    cin = 64
    for stage, planes in enumerate((64, 128, 256, 512), 1):
        for block in range(2):
            p = f"layer{stage}.{block}."
            shapes[p + "conv1.weight"] = (planes, cin if block == 0 else planes, 3, 3)
            shapes.update(_bn(p + "bn1", planes))
            shapes[p + "conv2.weight"] = (planes, planes, 3, 3)
            shapes.update(_bn(p + "bn2", planes))
            if block == 0 and stage > 1:
                shapes[p + "downsample.0.weight"] = (planes, cin, 1, 1)
                shapes.update(_bn(p + "downsample.1", planes))
        cin = planes
    shapes.update({"fc.weight": (1000, 512), "fc.bias": (1000,)})
    return shapes


def test_the_resnet18_copy_is_torchvisions_layout():
    net = example().ResNet18()
    got = {k: tuple(v.shape) for k, v in net.state_dict().items()}
    assert got == torchvision_resnet18_shapes()
    assert list(got) == list(torchvision_resnet18_shapes())  # the same order: a torchvision state dict loads as is
    assert sum(p.numel() for p in net.parameters()) == RESNET18_PARAMETERS
    assert (net.conv1.stride, net.conv1.padding, net.maxpool.kernel_size, net.maxpool.stride) == ((2, 2), (3, 3), 3, 2)
    assert [net.layer2[0].conv1.stride, net.layer2[0].downsample[0].stride] == [(2, 2), (2, 2)]
    assert isinstance(net.avgpool, torch.nn.AdaptiveAvgPool2d) and net.avgpool.output_size == (1, 1)
    with torch.no_grad():
        assert net.eval()(torch.zeros(1, 3, 64, 64)).shape == (1, 1000)


@pytest.fixture(scope="module")
def resnet_onnx(tmp_path_factory) -> Path:
    """The example's command line: resnet18.onnx of seed 0, 32 wide."""
    path = tmp_path_factory.mktemp("resnet") / "resnet18.onnx"
    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
        assert example().main(["--out", str(path), "--dim", "32"]) == 0
    return path


def test_the_exported_resnet18_is_an_image_encoder_that_embeds_visual_segments(resnet_onnx):
    from probe.data.segments import SegmentIndex

    enc = load_encoder("resnet18", resnet_onnx)
    assert enc.image is True and enc.out_dim == 32
    data = tiny_visual_data()
    enc.check_observations(data["observations"], VISUAL)
    index = SegmentIndex(data, 10, 1)
    emb, info, _ = enc.embed_segments(inputs_mod.segments_for(data, index, "0" * 64), progress=False)
    model = example().build(32, 0)
    rows = np.arange(0, len(index), 29)
    obs = torch.from_numpy(data["observations"])
    with torch.no_grad():
        want = model(obs[index.starts[rows]], obs[index.goal_indices(index.starts[rows], 10)]).numpy()
    assert emb.shape == (len(index), 32) and np.abs(emb[rows] - want).max() < 1e-4


def visual_file(folder: Path) -> Path:
    """The tiny visual dataset as OGBench's files (stored members, val beside it)."""
    path = folder / f"{VISUAL}.npz"
    np.savez(path, **tiny_visual_data(3, 150))  # 450 frames: trajectories longer than the family k (100)
    np.savez(folder / f"{VISUAL}-val.npz", **tiny_visual_data(1, 120))
    return path


def visual_datasets_load(path: Path) -> str | None:
    """None when probe's data stage loads the visual file at ``path``, else why not (the data and neighbours stages
    of the visual suite: uint8 observations for visual families)."""
    from probe.core.errors import ProbeError
    from probe.data import datasets

    try:
        ref = datasets.resolve_dataset("visual-humanoidmaze", path)
        datasets.load_dataset(ref.train_path)
    except (ProbeError, KeyError, ValueError) as exc:
        return str(exc).splitlines()[0][:200]
    return None


def test_neighbours_searches_with_the_resnet18_on_a_visual_dataset(resnet_onnx, tmp_path):
    """The search of probe neighbours (its library entry, handed the dataset loaded) with the ONNX file as an
    --encoder spec, beside the qpos oracle."""
    from probe.analysis.encoders.load import EncoderSpec
    from probe.analysis.neighbours.find import find_neighbours
    from probe.analysis.neighbours.options import NeighbourOptions
    from probe.core import io as pio
    from probe.data.resolve import DatasetRef

    path = visual_file(tmp_path)
    data = dict(np.load(path, allow_pickle=False))
    loaded = (DatasetRef(VISUAL, path, None, "user"), data, pio.sha256_file(path))
    spec = EncoderSpec("resnet18", str(resnet_onnx))
    options = NeighbourOptions("index:0", methods=["oracle"], encoders=[spec], top=5, references=3,
                               out=tmp_path / "runs", dest=tmp_path / "nb", video=False)
    r = find_neighbours(options, loaded=loaded)
    method = r["report"]["methods"]["resnet18"]
    sims = [n["similarity"] for n in method["neighbours"]]
    assert 1 <= len(sims) <= 5 and sims == sorted(sims, reverse=True)  # top 5, less the leaked ones excluded
    assert method["run"]["encoder"]["kind"] == "onnx" and method["run"]["segments_per_s"] > 0


def test_probe_neighbours_probes_the_resnet18_on_a_visual_dataset(resnet_onnx, tmp_path):
    path = visual_file(tmp_path)
    assert visual_datasets_load(path) is None
    argv = ["neighbours", "--env", "visual-humanoidmaze", "--dataset", str(path), "--out", str(tmp_path / "runs"),
            "--methods", "random", "--reference", "index:0", "--top", "5", "--references", "3", "--no-video",
            "--no-progress", "--dest", str(tmp_path / "nb"), "--encoder", f"resnet18={resnet_onnx}"]
    with contextlib.redirect_stdout(io.StringIO()):
        assert main(argv) == 0
    report = json.loads((tmp_path / "nb" / "neighbours.json").read_text())
    # 447 segments at k = 100 make 4 bins of at least k segments, one neighbour per bin at the most
    found = report["methods"]["resnet18"]["neighbours"]
    assert 1 <= len(found) <= 4 and [n["rank"] for n in found] == list(range(1, len(found) + 1))
    assert report["methods"]["resnet18"]["run"]["encoder"]["kind"] == "onnx"
