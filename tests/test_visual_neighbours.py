"""`probe neighbours` on a visual dataset: 320 steps of the shipped humanoid sample rendered frame by frame with
OGBench's visual-humanoidmaze camera (the same qpos, qvel, actions and terminals), searched with a CNN φ
(OGBench's impala_small on [s; g] stacked on the channels, at initialisation), labelled from qpos, paired with a
CARL trained on the state twin; the recording and the mp4 read back for the segments' frames."""

from __future__ import annotations

import subprocess

import numpy as np
import pytest
from support.recordings import record_batches

from probe.analysis.encoders.base import Encoder
from probe.core import io as pio
from probe.data import datasets
from probe.data.resolve import SAMPLES_DIR, DatasetRef

VISUAL_NAME = "visual-humanoidmaze-medium-navigate-v0"
# where the steps kept start in the sample (its trajectories are 1001 steps): stretches of five trajectories
# holding backward walks at k = 16, so that references of the label lie in several trajectories
TRAJECTORIES = (3 * 1001 + 40, 7 * 1001 + 30, 8 * 1001 + 60, 13 * 1001 + 50, 14 * 1001 + 30)
STEPS = 64  # steps kept of each: 320 frames
K = 16


def cut_sample() -> dict:
    """:data:`STEPS` steps of five trajectories of the shipped humanoid sample (OGBench format), each its own
    trajectory."""
    raw = np.load(SAMPLES_DIR / "humanoidmaze-medium-navigate-v0.npz")
    rows = np.concatenate([np.arange(s, s + STEPS) for s in TRAJECTORIES])
    out = {key: raw[key][rows] for key in ("observations", "actions", "qpos", "qvel")}
    out["terminals"] = (np.arange(len(rows)) % STEPS == STEPS - 1)
    return out


def render_frames(qpos: np.ndarray, qvel: np.ndarray) -> np.ndarray:
    """uint8 [N, 64, 64, 3]: OGBench's visual-humanoidmaze camera at each state (set_state, then get_ob)."""
    import gymnasium
    import ogbench.locomaze  # noqa: F401

    env = gymnasium.make("visual-humanoidmaze-medium-v0")
    env.reset(seed=0)
    u = env.unwrapped
    frames = np.empty((len(qpos), 64, 64, 3), np.uint8)
    for t in range(len(qpos)):
        u.set_state(np.asarray(qpos[t], np.float64), np.asarray(qvel[t], np.float64))
        frames[t] = u.get_ob()
    env.close()
    return frames


class ImpalaPhi(Encoder):
    """A stand-in visual φ: OGBench's impala_small on [s; g] stacked on the channel axis (C = 6), at its seeded
    initialisation; takes the frames of a batch as uint8 [B, 64, 64, 3] (lossless from any integer-valued dtype)."""

    def __init__(self, name: str = "cnn", seed: int = 0):
        import torch

        from models.impala import build_impala

        torch.manual_seed(seed)
        self.net = build_impala("impala_small", (64, 64, 6)).eval()
        self.batches: list[tuple] = []
        super().__init__(name, 64 * 64 * 3, None, {"kind": "test", "path": None, "sha256": None})

    def forward(self, s: np.ndarray, g: np.ndarray, device: str) -> np.ndarray:
        """[B, 512] of one batch of frames."""
        import torch

        self.batches.append((np.shape(s), np.asarray(s).dtype))
        assert np.shape(s)[1:] == (64, 64, 3) and np.shape(g) == np.shape(s)
        as_u8 = [torch.from_numpy(np.ascontiguousarray(np.asarray(x), np.uint8)) for x in (s, g)]
        with torch.no_grad():
            return self.net(torch.cat(as_u8, dim=-1)).numpy()


@pytest.fixture(scope="module")
def twins(tmp_path_factory):
    """The state file (loaded by probe's loader), a CARL trained on it, and the visual dataset (its frames a
    read-only memory map) as (ref, data, sha256)."""
    import torch

    from probe.cli.main import main

    d = tmp_path_factory.mktemp("visual-twins")
    arrays = cut_sample()
    state_path = d / "humanoidmaze-medium-navigate-v0.npz"
    np.savez(state_path, **arrays)
    frames = render_frames(arrays["qpos"], arrays["qvel"])
    np.save(d / "frames.npy", frames)
    visual_path = d / f"{VISUAL_NAME}.npz"
    np.savez(visual_path, **dict(arrays, observations=frames))  # OGBench's layout: uint8 [N, 64, 64, 3]
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        assert main(["train-ablations", "--dataset", str(state_path), "--k", str(K), "--methods", "carl", "--steps",
                     "30", "--batch-size", "32", "--out", str(d / "runs"), "--no-progress"]) == 0
    finally:
        torch.set_num_threads(threads)
    data = datasets.load_dataset(state_path)
    data["observations"] = np.load(d / "frames.npy", mmap_mode="r")  # read-only, never loaded whole
    ref = DatasetRef(VISUAL_NAME, visual_path, None, "user")
    return dict(state=state_path, run=d / "runs" / state_path.stem / "carl" / "seed0", frames=frames,
                loaded=(ref, data, pio.sha256_file(visual_path)), dir=d)


def _images(rrd) -> dict[str, dict]:
    """Per image entity of a recording: its format (width, height) and its per-frame pixel rows."""
    out: dict[str, dict] = {}
    for entity, names, batch in record_batches(rrd):
        if "Image:format" in names:
            fmt = [f for f in batch.column("Image:format").to_pylist() if f][-1][0]
            out.setdefault(entity, {})["format"] = (fmt["width"], fmt["height"])
        if "Image:buffer" in names:
            rows = [np.asarray(b[0], np.uint8) for b in batch.column("Image:buffer").to_pylist() if b]
            out.setdefault(entity, {}).setdefault("buffers", []).extend(rows)
    return out


def mp4_frame(path, n: int, out) -> np.ndarray:
    """Frame ``n`` of an mp4, extracted by ffmpeg (imageio-ffmpeg's binary) into a PNG and read back."""
    import imageio.v2 as imageio
    import imageio_ffmpeg

    subprocess.run([imageio_ffmpeg.get_ffmpeg_exe(), "-v", "error", "-y", "-i", str(path), "-vf",
                    f"select=eq(n\\,{n})", "-vframes", "1", str(out)], check=True)
    return np.asarray(imageio.imread(out))[..., :3]


@pytest.mark.slow
def test_visual_neighbours_search_labels_pairing_and_frames(twins, tmp_path):
    from probe.analysis.neighbours import labels as labelling
    from probe.analysis.neighbours.find import find_neighbours
    from probe.analysis.neighbours.options import NeighbourOptions
    from probe.data.segments import SegmentIndex
    from viz.render import FRAME_SCALE, TILE

    ref, data, _ = twins["loaded"]
    phi = ImpalaPhi()
    r = find_neighbours(NeighbourOptions("backward-walk", methods=["oracle"], encoders=[phi], top=5, references=12,
                                         out=tmp_path / "runs", dest=tmp_path / "out", state_runs={"cnn": twins["run"]},
                                         state_dataset=twins["state"]), loaded=twins["loaded"])
    rep = r["report"]
    # φ saw every segment's frames, gathered per batch, as images; the labels are qpos's, as on the state file
    assert all(shape[1:] == (64, 64, 3) for shape, _ in phi.batches)
    assert sum(shape[0] for shape, _ in phi.batches) == 320 - len(TRAJECTORIES)  # every segment, once
    state = datasets.load_dataset(twins["state"])
    assert rep["labels"]["counts"] == labelling.label_segments(state, SegmentIndex(state, K, 1)).counts()
    assert rep["labels"]["counts"]["backward-walk"] > 0 and "backward-walk" in rep["reference"]["labels"]
    assert list(rep["methods"]) == ["oracle", "cnn", "state-cnn"]
    assert rep["methods"]["state-cnn"]["run"]["state_of"] == "cnn"
    assert rep["methods"]["state-cnn"]["run"]["dataset"] == "humanoidmaze-medium-navigate-v0"
    # visual - state: the one paired difference, over the same references as both methods' agreement
    (pair,) = [c for c in rep["comparisons"]["backward-walk"] if (c["a"], c["b"]) == ("cnn", "state-cnn")]
    a = np.array(rep["methods"]["cnn"]["label_agreement"]["backward-walk"]["per_reference"], float)
    b = np.array(rep["methods"]["state-cnn"]["label_agreement"]["backward-walk"]["per_reference"], float)
    ok = np.isfinite(a) & np.isfinite(b)
    assert pair["references"] == int(ok.sum()) > 1
    assert pair["difference"] == pytest.approx(float((a - b)[ok].mean()), abs=1e-4)
    assert pair["ci95"][0] is not None and pair["ci95"][0] <= pair["difference"] <= pair["ci95"][1]
    assert "cnn − state-cnn" in r["summary"]

    # the recording: every segment's frames, the dataset's own, one image per replayed state
    images = _images(r["written"]["rrd"]["path"])
    t_ref = rep["reference"]["dataset_index"]
    for m in ("oracle", "cnn", "state-cnn"):
        slots = ["reference"] + [f"n{n['rank']:02d}" for n in rep["methods"][m]["neighbours"]]
        assert {f"/{m}/frames/{s}/image" for s in slots} <= set(images)
        ent = images[f"/{m}/frames/reference/image"]
        assert ent["format"] == (64, 64) and len(ent["buffers"]) == K + 1
        assert np.array_equal(np.stack(ent["buffers"]).reshape(-1, 64, 64, 3), twins["frames"][t_ref:t_ref + K + 1])
        first = rep["methods"][m]["neighbours"][0]["dataset_index"]
        shown = np.stack(images[f"/{m}/frames/n01/image"]["buffers"]).reshape(-1, 64, 64, 3)
        assert np.array_equal(shown[0], twins["frames"][first])

    # the mp4: each tile has the dataset frame of its state beside it (row 1 is cnn's; its reference is column 0)
    size, panel = r["written"]["mp4"]["size"], r["written"]["mp4"]["frame_panel"]
    assert panel == [64 * FRAME_SCALE] * 2 and size[0] == 4 * (TILE[0] + panel[0])
    top = size[1] - 3 * TILE[1]  # under the title strip
    for n in (0, K // 2, K):
        img = mp4_frame(r["written"]["mp4"]["path"], n, tmp_path / f"f{n}.png").astype(np.float64)
        y0, x0 = top + TILE[1] + (TILE[1] - panel[1]) // 2, TILE[0]
        cut = img[y0:y0 + panel[1], x0:x0 + panel[0]]
        want = np.repeat(np.repeat(twins["frames"][t_ref + n], FRAME_SCALE, 0), FRAME_SCALE, 1).astype(np.float64)
        other = np.repeat(np.repeat(twins["frames"][(t_ref + 40) % 320], FRAME_SCALE, 0), FRAME_SCALE, 1)
        err = np.abs(cut - want).mean()
        assert err < 6 and err < np.abs(cut - other).mean() / 2, (n, err)
