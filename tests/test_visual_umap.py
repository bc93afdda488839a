"""`probe umap` on a visual maze: 240 frames of OGBench's visual-antmaze-medium camera, rendered for a scripted ant
that walks from cell centre to cell centre of the medium maze (its root set along the path, its legs stepped by
random actions), a visual CARL (impala_small) trained for a few steps, the dataset probe of frame pairs labelled by
qpos[:, :2], with the random encoder and an ONNX image encoder beside it; metrics.json, the png and the .rrd read
back. The refusals (the fixed probe on frames, a visual family without positions) run on tiny synthetic files."""

from __future__ import annotations

import contextlib
import io
import json

import numpy as np
import pytest
from support.recordings import read_umap_recording
from test_image_encoders import StackedCNN, onnx_file

from probe.analysis.umap.probe_sets import DIRECTION_VECTORS, DIRECTIONS, direction_of
from probe.cli.main import main
from viz.rerun_umap import entity_path

NAME = "visual-antmaze-medium-navigate-v0"
TRAJECTORIES, LENGTH, STEPS_PER_CELL = 4, 60, 10  # 240 frames; the ant crosses a 4-unit cell in 10 steps
K = 5  # 2 units per pair along a corridor: cardinal except where the walk turns
PER_DIRECTION = 16
METHODS = ["carl", "random", "cnn"]
MOVES = ((1, 0), (0, 1), (-1, 0), (0, -1))  # (di, dj) of a cell: N (+y), E (+x), S, W


def cell_walk(maze, rng: np.random.Generator, moves: int) -> np.ndarray:
    """Centres (x, y) of a walk over free cells, from a random free cell, keeping its heading with chance 0.7."""
    free = np.argwhere(maze.maze_map == 0)
    cell, heading, cells = free[rng.integers(len(free))], None, []
    cells.append(cell)
    for _ in range(moves):
        options = [m for m in MOVES if maze.maze_map[cell[0] + m[0], cell[1] + m[1]] == 0]
        heading = heading if heading in options and rng.random() < 0.7 else options[rng.integers(len(options))]
        cell = cell + np.array(heading)
        cells.append(cell)
    return maze.centres(np.array(cells))


def render_walks(seed: int = 0) -> dict:
    """OGBench-format arrays of :data:`TRAJECTORIES` scripted walks: per step the env steps a random action, the root
    is set on the path (facing its heading, at the reset height) and OGBench's visual camera renders the state."""
    import gymnasium
    import ogbench.locomaze  # noqa: F401

    from probe.envs.maze import Maze

    maze = Maze.from_env("antmaze-medium-v0")
    env = gymnasium.make("visual-antmaze-medium-v0")
    env.action_space.seed(seed)
    u, rng = env.unwrapped, np.random.default_rng(seed)
    rows = {key: [] for key in ("observations", "actions", "qpos", "qvel")}
    for trajectory in range(TRAJECTORIES):
        env.reset(seed=seed + trajectory)
        centres = cell_walk(maze, rng, LENGTH // STEPS_PER_CELL)
        z = float(u.data.qpos[2])
        for t in range(LENGTH):
            action = env.action_space.sample()
            env.step(action)
            cell, frac = divmod(t, STEPS_PER_CELL)
            step = (centres[cell + 1] - centres[cell]) / STEPS_PER_CELL
            yaw = np.arctan2(step[1], step[0])
            qpos, qvel = u.data.qpos.copy(), u.data.qvel.copy()
            qpos[:7] = [*(centres[cell] + frac * step), z, np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)]
            qvel[:6] = [*(step / u.dt), 0.0, 0.0, 0.0, 0.0]
            u.set_state(qpos, qvel)
            for key, value in zip(rows, (u.get_ob(), action, qpos, qvel)):
                rows[key].append(value)
    env.close()
    out = {key: np.asarray(v, np.uint8 if key == "observations" else np.float32) for key, v in rows.items()}
    out["terminals"] = (np.arange(TRAJECTORIES * LENGTH) % LENGTH == LENGTH - 1).astype(np.float32)
    return out


def quiet_main(argv: list[str]) -> tuple[int, str]:
    """``probe`` with ``argv``, its stdout captured."""
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        rc = main(argv)
    return rc, buf.getvalue()


@pytest.fixture(scope="module")
def visual_umap(tmp_path_factory):
    """The rendered file, a visual CARL trained on it, an ONNX image encoder, and one `probe umap` run (the default
    probe) over them: (arrays, dest, stdout)."""
    import torch

    d = tmp_path_factory.mktemp("visual-umap")
    arrays = render_walks()
    path = d / f"{NAME}.npz"
    np.savez(path, **arrays)  # stored: the loader maps the frames, read-only
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        rc, _ = quiet_main(["train-ablations", "--dataset", str(path), "--methods", "carl", "--k", str(K), "--steps",
                            "5", "--batch-size", "16", "--out", str(d / "runs"), "--no-progress"])
        assert rc == 0
        cnn = onnx_file(d / "cnn.onnx", StackedCNN(), (64, 64, 3))
        rc, out = quiet_main(["umap", "--dataset", str(path), "--out", str(d / "runs"), "--per-direction",
                              str(PER_DIRECTION), "--encoder", f"cnn={cnn}", "--dest", str(d / "umap"),
                              "--no-progress"])
    finally:
        torch.set_num_threads(threads)
    assert rc == 0, out
    return arrays, d / "umap", out


@pytest.mark.slow
def test_visual_umap_probes_frame_pairs_labelled_by_qpos(visual_umap):
    arrays, dest, stdout = visual_umap
    m = json.loads((dest / "metrics.json").read_text())
    assert m["positions"] == "qpos[:, :2]" and m["rules"]["position"].startswith("qpos[:, :2]")
    assert m["rules"]["dataset_probe"]["max_angle_deg"] == 15.0  # the pre-registered rules, unchanged
    assert list(m["probes"]) == ["dataset"] and m["k"] == K
    probe = m["probes"]["dataset"]
    assert probe["positions"] == "qpos[:, :2]" and probe["per_direction"] == PER_DIRECTION
    assert probe["n"] == 4 * PER_DIRECTION and probe["median_length_all_windows"] == pytest.approx(2.0, abs=0.01)
    assert list(m["methods"]) == METHODS and m["methods"]["cnn"]["encoder"]["kind"] == "onnx"
    for method in METHODS:
        metrics = m["methods"][method]["probes"]["dataset"]
        assert 0.0 <= metrics["knn_accuracy"] <= 1.0 and -0.5 <= metrics["kmeans_ari"] <= 1.0
    for name in ("umap.png", "umap.rrd"):
        assert str(dest / name) in stdout

    # the recording: every method's points, directions balanced; each point's start is its row's qpos (x, y), and
    # the qpos displacement over k is within 15° of its direction
    rec = read_umap_recording(dest / "umap.rrd")
    xy = arrays["qpos"][:, :2].astype(np.float64)
    for method in METHODS:
        e = rec["/" + entity_path("dataset", method)]
        assert e["n_points"] == 4 * PER_DIRECTION
        assert np.bincount(e["class_ids"], minlength=4).tolist() == [PER_DIRECTION] * 4
        rows = np.asarray(e["segment"], np.int64)
        np.testing.assert_allclose(np.stack([e["start_x"], e["start_y"]], 1), xy[rows], atol=1e-5)
        assert direction_of(xy[rows + K] - xy[rows]).tolist() == list(e["class_ids"])
        assert [DIRECTIONS[c] for c in e["class_ids"]] == e["direction"]

    import matplotlib.image

    img = matplotlib.image.imread(dest / "umap.png")
    assert img.shape[1] == round(3.2 * len(METHODS) * 110)  # one row of panels: the dataset probe


@pytest.mark.slow
def test_visual_probe_pairs_are_the_frames_of_their_rows(visual_umap, tmp_path):
    """The probe's s and g are the dataset's frames (uint8, gathered per pair), its positions their qpos."""
    from probe.analysis.umap.study import build_probe_sets
    from probe.data.resolve import DatasetRef

    arrays, dest, _ = visual_umap
    path = dest.parent / f"{NAME}.npz"
    sets, _maze = build_probe_sets(DatasetRef(NAME, path, None, "user"), K, PER_DIRECTION, 0, ["dataset"])
    p = sets["dataset"]
    assert p.s.dtype == np.uint8 and p.s.shape == (4 * PER_DIRECTION, 64, 64, 3) and p.s.flags.writeable
    assert np.array_equal(p.s, arrays["observations"][p.start_index])
    assert np.array_equal(p.g, arrays["observations"][p.goal_index]) and (p.goal_index == p.start_index + K).all()
    np.testing.assert_allclose(p.start_xy, arrays["qpos"][p.start_index, :2], atol=1e-6)
    cos = (p.displacement / np.linalg.norm(p.displacement, axis=1, keepdims=True) * DIRECTION_VECTORS[p.labels]).sum(1)
    assert (cos >= np.cos(np.deg2rad(15.0))).all()


def synthetic(path, action_dim: int = 8, qpos: bool = True, n: int = 40) -> None:
    """A tiny visual file: random uint8 frames, two trajectories, a visual maze's widths (qpos 15, qvel 14)."""
    rng = np.random.default_rng(0)
    arrays = {"observations": rng.integers(0, 256, (n, 64, 64, 3), dtype=np.uint8),
              "actions": rng.uniform(-1, 1, (n, action_dim)).astype(np.float32),
              "terminals": (np.arange(n) % (n // 2) == n // 2 - 1).astype(np.float32)}
    if qpos:
        arrays.update(qpos=rng.normal(size=(n, 15)).astype(np.float32), qvel=np.zeros((n, 14), np.float32))
    np.savez(path, **arrays)


@pytest.mark.parametrize("probe", ["fixed", "both"])
def test_the_fixed_probe_on_frames_is_refused_in_one_line(tmp_path, capsys, probe):
    path = tmp_path / f"{NAME}.npz"
    synthetic(path)
    dest = tmp_path / "umap"
    rc = main(["umap", "--dataset", str(path), "--out", str(tmp_path / "runs"), "--probe", probe, "--dest", str(dest),
               "--no-progress"])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and len(err.splitlines()) == 1
    assert f"--probe {probe}" in err and "no visual-antmaze frame can be made" in err and "--probe dataset" in err
    assert not dest.exists()


def test_a_visual_family_without_positions_is_refused_in_one_line(tmp_path, capsys):
    path = tmp_path / "visual-cube-single-play-v0.npz"
    synthetic(path, action_dim=5, qpos=False)
    dest = tmp_path / "umap"
    rc = main(["umap", "--dataset", str(path), "--out", str(tmp_path / "runs"), "--dest", str(dest), "--no-progress"])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and len(err.splitlines()) == 1
    assert "visual-cube has no agent position" in err and "visual-antmaze" in err
    assert not dest.exists()


def test_a_visual_maze_without_qpos_is_refused_in_one_line(tmp_path):
    from probe.analysis.umap.study import build_probe_sets
    from probe.core.errors import ProbeError
    from probe.data.resolve import DatasetRef

    path = tmp_path / f"{NAME}.npz"
    synthetic(path, qpos=False)
    with pytest.raises(ProbeError, match=r"no qpos .*qpos\[:, :2\]") as err:
        build_probe_sets(DatasetRef(NAME, path, None, "user"), 3, 2, 0, ["dataset"])
    assert "\n" not in str(err.value)


def test_the_random_encoder_of_frames_without_runs_is_the_visual_config_impala(tmp_path):
    """Without a trained run the random encoder is the visual-antmaze config's (impala_small trunk, frames of
    64·64·3) and embeds uint8 frame pairs."""
    from probe.analysis.umap.models import external_only
    from probe.data.resolve import DatasetRef

    path = tmp_path / f"{NAME}.npz"
    synthetic(path)
    models, _chosen, notes = external_only(DatasetRef(NAME, path, None, "user"), tmp_path, None, 0, [])
    random = models["random"]
    assert random.config["encoder"] == "impala_small" and random.config["obs_dim"] == 64 * 64 * 3
    frames = np.random.default_rng(1).integers(0, 256, (3, 64, 64, 3), dtype=np.uint8)
    assert random.embed(frames, frames[::-1].copy()).shape == (3, random.config["rep_dim"])
    assert "visual-antmaze defaults" in notes[0]
