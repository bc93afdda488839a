"""OGBench's visual dataset names, widths, dtype/shape policy and the memory-mapped compact loader (real files)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from test_bad_inputs import refused

from probe.cli.main import main
from probe.core import io as pio
from probe.core.errors import ProbeError
from probe.data import datasets, npz_files
from probe.data.frames.loader import load_compact
from probe.data.info import dataset_info


@pytest.mark.parametrize("given, name, family", [
    ("visual-humanoidmaze", "visual-humanoidmaze-medium-navigate-v0", "visual-humanoidmaze"),
    ("visual-antmaze", "visual-antmaze-medium-navigate-v0", "visual-antmaze"),
    ("visual-cube-single-play-v0", "visual-cube-single-play-v0", "visual-cube"),
    ("visual-scene-play-v0", "visual-scene-play-v0", "visual-scene"),
    ("visual-puzzle-3x3-play-v0", "visual-puzzle-3x3-play-v0", "visual-puzzle"),
])
def test_visual_names_and_families(given, name, family):
    assert datasets.canonical_name(given) == name
    assert datasets.env_family(name) == family
    assert datasets.env_name_for(name) == name.replace("-navigate", "").replace("-play", "")


def test_visual_mazes_keep_their_state_twins_widths_but_observations():
    for family in ("humanoidmaze", "antmaze"):
        state = datasets.expected_widths(family)
        visual = datasets.expected_widths("visual-" + family)
        assert visual == {k: v for k, v in state.items() if k != "observations"}


def test_a_visual_name_never_resolves_to_the_state_sample(tmp_path, monkeypatch):
    monkeypatch.setenv("PROBE_DATA", str(tmp_path))
    monkeypatch.setenv("HOME", str(tmp_path))  # no ~/.ogbench/data either
    ref = datasets.find_dataset("visual-humanoidmaze")
    assert ref is None or ref.source != "sample"


def test_unknown_visual_family_is_one_line():
    with pytest.raises(ProbeError, match="unknown env or dataset"):
        datasets.canonical_name("visual-pointmaze-medium-navigate-v0")


# --- the dtype and shape policy --------------------------------------------------------------------------------

VISUAL = "visual-humanoidmaze-medium-navigate-v0"
STATE = "humanoidmaze-medium-navigate-v0"
N = 40  # two trajectories of 20 frames


def visual_arrays(n: int = N, observations: np.ndarray | None = None) -> dict:
    """A valid visual-humanoidmaze file's arrays: uint8 frames and the humanoid's actions, qpos and qvel."""
    rng = np.random.default_rng(0)
    term = np.zeros(n, bool)
    term[[n // 2 - 1, n - 1]] = True
    frames = rng.integers(0, 256, (n, 64, 64, 3), dtype=np.uint8) if observations is None else observations
    return dict(observations=frames, actions=rng.random((n, 21), np.float32) * 2 - 1, terminals=term,
                qpos=rng.random((n, 28), np.float32), qvel=rng.random((n, 27), np.float32))


def write(d: Path, name: str, arrays: dict, compressed: bool = False) -> Path:
    """``d/name.npz`` and its ``-val.npz`` (the same arrays), stored or deflated."""
    d.mkdir(parents=True, exist_ok=True)
    save = np.savez_compressed if compressed else np.savez
    for suffix in ("", "-val"):
        save(d / f"{name}{suffix}.npz", **arrays)
    return d / f"{name}.npz"


FRAMES = np.zeros((N, 64, 64, 3), np.uint8)
POLICY = {  # (dataset name, observations, what the one line says)
    "uint8_frames_for_a_state_family": (STATE, FRAMES, "but humanoidmaze reads state vectors"),
    "float_images_for_a_state_family": (STATE, FRAMES.astype(np.float32), "observations are images"),
    "states_for_a_visual_family": (VISUAL, np.zeros((N, 69), np.float32), "are state vectors (40, 69) float32"),
    "nchw_frames": (VISUAL, np.zeros((N, 3, 64, 64), np.uint8), "channel-first (NCHW) (40, 3, 64, 64)"),
    "float_frames": (VISUAL, FRAMES.astype(np.float32), "float32 images; probe reads uint8 frames"),
    "wrong_frame_size": (VISUAL, np.zeros((N, 32, 32, 3), np.uint8), "observations have shape (40, 32, 32, 3)"),
    "rgba_frames": (VISUAL, np.zeros((N, 64, 64, 4), np.uint8), "observations have shape (40, 64, 64, 4)"),
    "int16_frames": (VISUAL, np.zeros((N, 64, 64, 3), np.int16), "observations has dtype int16"),
    "uint8_2d_for_a_visual_family": (VISUAL, np.zeros((N, 69), np.uint8), "observations has dtype uint8"),
}


@pytest.mark.parametrize("case", sorted(POLICY))
def test_observation_policy_is_one_line_and_writes_nothing(capsys, tmp_path, case):
    name, observations, expect = POLICY[case]
    path = write(tmp_path / "data", name, visual_arrays(observations=observations))  # humanoid widths otherwise
    refused(capsys, ["data", "info", str(path)], expect, tmp_path)


def test_a_visual_file_passes_the_checks_and_info_says_its_frames(capsys, tmp_path, monkeypatch):
    monkeypatch.setenv("PROBE_DATA", str(tmp_path / "cache"))
    path = write(tmp_path / "data", VISUAL, visual_arrays())
    assert main(["data", "info", str(path)]) == 0
    out = capsys.readouterr().out
    assert "frames (64, 64, 3) uint8, NHWC (channel-last)" in out
    info = dataset_info(str(path))
    assert info["family"] == "visual-humanoidmaze" and info["train"]["frames"]["dtype"] == "uint8"


def test_the_memory_check_does_not_count_frames_it_maps(tmp_path, monkeypatch):
    path = write(tmp_path / "data", VISUAL, visual_arrays())
    small = sum(a.nbytes for k, a in visual_arrays().items() if k != "observations")
    monkeypatch.setattr(npz_files, "available_memory", lambda: small * npz_files.MEMORY_FACTOR + 1)
    npz_files.npz_headers(path)  # the frames (491 kB) alone would exceed it
    monkeypatch.setattr(npz_files, "available_memory", lambda: small)
    with pytest.raises(ProbeError, match="of memory available"):
        npz_files.npz_headers(path)


# --- the compact loader --------------------------------------------------------------------------------------

@pytest.mark.parametrize("compressed", [False, True], ids=["stored", "deflated"])
def test_the_compact_loader_equals_ogbenchs(tmp_path, compressed):
    import ogbench

    arrays = visual_arrays()
    path = write(tmp_path / "data", VISUAL, arrays, compressed)
    cache = tmp_path / "cache"
    ours = load_compact(path, cache)
    theirs = ogbench.load_dataset(str(path), ob_dtype=np.uint8, compact_dataset=True, add_info=True)
    assert list(ours) == list(theirs)
    for key in theirs:
        assert ours[key].dtype == theirs[key].dtype and ours[key].shape == theirs[key].shape, key
        assert np.array_equal(ours[key], theirs[key]), key
    frames = ours["observations"]
    assert isinstance(frames, np.memmap) and not frames.flags.writeable
    assert Path(frames.filename) == (next(cache.iterdir()) if compressed else path)
    if compressed:
        assert next(cache.iterdir()).name == f"{pio.sha256_file(path)}.npy"
        assert isinstance(load_compact(path, cache)["observations"], np.memmap)  # the cache mapped again


def test_load_dataset_maps_the_frames_and_validates(tmp_path, monkeypatch):
    monkeypatch.setenv("PROBE_DATA", str(tmp_path / "cache"))
    path = write(tmp_path / "data", VISUAL, visual_arrays(), compressed=True)
    data = datasets.load_dataset(path, "visual-humanoidmaze")
    assert isinstance(data["observations"], np.memmap)
    assert (tmp_path / "cache" / "frames-cache").is_dir()


def test_only_small_arrays_are_resident(tmp_path, monkeypatch):
    """A 1,500-frame (18 MB) file loads with its frames mapped, not read: the memory allocated while loading (numpy's
    and zipfile's allocations, traced) stays far below the frames' size, for a stored and for a deflated member
    (inflated in chunks of CHUNK_BYTES, 1 MB here)."""
    import tracemalloc

    from probe.data.frames import mapped as mapped_frames

    monkeypatch.setattr(mapped_frames, "CHUNK_BYTES", 1 << 20)
    n = 1500
    frames = np.broadcast_to(np.arange(64, dtype=np.uint8)[None, :, None, None], (n, 64, 64, 3))
    for compressed in (False, True):
        path = write(tmp_path / f"d{compressed}", VISUAL, visual_arrays(n, np.ascontiguousarray(frames)), compressed)
        tracemalloc.start()
        try:
            data = load_compact(path, tmp_path / "cache")
            peak = tracemalloc.get_traced_memory()[1]
        finally:
            tracemalloc.stop()
        assert peak < frames.nbytes / 4, (compressed, peak, frames.nbytes)
        assert isinstance(data["observations"], np.memmap) and data["observations"][-1, 5, 0, 0] == 5


@pytest.mark.parametrize("edit, expect", [
    (lambda a: a["terminals"].__setitem__(-1, False), "the last terminal is 0"),
    (lambda a: a.__setitem__("actions", a["actions"].astype(">f4")), "actions has byte-swapped dtype >f4"),
    (lambda a: a.__setitem__("qpos", a["qpos"][:, :5]), "qpos has shape (40, 5), but visual-humanoidmaze expects"),
], ids=["terminals", "byte_order", "qpos_width"])
def test_visual_files_get_the_state_files_checks(capsys, tmp_path, edit, expect):
    arrays = visual_arrays()
    edit(arrays)
    refused(capsys, ["data", "info", str(write(tmp_path / "data", VISUAL, arrays))], expect, tmp_path)
