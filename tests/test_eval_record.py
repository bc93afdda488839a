"""probe eval --record / --video: the rerun recording of evaluation episodes, decoded subgoals, the mp4."""

import json
import math
import shutil

import numpy as np
import pytest
import torch
from support.recordings import count_frames, frames_per_episode, read_eval_recording

from probe.cli.main import main
from probe.data.datasets import val_path_for
from probe.envs.maze import maze_geometry
from probe.evaluation.subgoal_decode import decode_subgoals, load_waypoints
from probe.training.runs import load_agent
from viz.rerun_eval import episode_entity

DECODE_EVERY = 25
VIDEO_EVERY = 5


def train_tiny_hiql(dataset, out) -> "Path":  # noqa: F821
    """A 4-step HIQL run on ``dataset`` (as tests/test_eval.py trains its tiny agent); returns its run dir."""
    rc = main(["train", "--agent", "hiql", "--dataset", str(dataset), "--env", "pointmaze", "--steps", "4",
               "--batch-size", "16", "--out", str(out), "--no-progress"])
    assert rc == 0
    return out / dataset.name.removesuffix(".npz") / "hiql" / "seed0"


@pytest.fixture(scope="module")
def hiql_run(tiny_pointmaze, tmp_path_factory):
    """A tiny HIQL run directory trained on the session's tiny pointmaze dataset."""
    return train_tiny_hiql(tiny_pointmaze, tmp_path_factory.mktemp("runs"))


@pytest.fixture(scope="module")
def recorded(hiql_run):
    """One task-3 episode evaluated with --record and --video 1; the CLI's stdout and the run dir."""
    import io
    from contextlib import redirect_stdout

    buf = io.StringIO()
    with redirect_stdout(buf):
        rc = main(["eval", str(hiql_run), "--episodes", "1", "--tasks", "3", "--record", "--decode-every",
                   str(DECODE_EVERY), "--video", "1", "--video-every", str(VIDEO_EVERY), "--no-progress"])
    assert rc == 0
    return hiql_run, buf.getvalue()


@pytest.mark.slow
def test_wrote_block_names_the_recording_and_the_video(recorded):
    run, out = recorded
    wrote = out.split("wrote:")[1].split("\n\n")[0]
    for name in ("eval.json", "eval_trajectories.npz", "eval.rrd", "eval_video.mp4"):
        assert f"  {run / name}" in wrote and (run / name).stat().st_size > 0
    assert not [p.name for p in run.iterdir() if p.name.startswith(".") and p.name != ".lock"]  # no temp file left


@pytest.mark.slow
def test_recording_holds_maze_path_and_decoded_subgoals(recorded):
    run, _ = recorded
    result = json.loads((run / "eval.json").read_text())
    with np.load(run / "eval_trajectories.npz") as traj:
        states, subgoals, goal = traj["states_0"], traj["subgoals_0"], traj["goal"][0]
        success = float(traj["success"][0])
    T = len(subgoals)
    assert len(states) == T + 1 and T == result["tasks"][0]["mean_length"]
    ents = read_eval_recording(run / "eval.rrd")

    from probe.evaluation.evaluate import make_env

    env = make_env("pointmaze-medium-v0")
    maze = maze_geometry(env)
    env.close()
    walls = ents["/maze/walls"]["box_centers"]
    assert len(walls) == int((maze["maze_map"] == 1).sum()) == 64 - 26  # medium maze: 8x8, 26 free cells
    assert len(ents["/maze/floor"]["box_centers"]) == 26
    np.testing.assert_allclose(np.sort(walls[:, :2], axis=0), np.sort(maze["walls"], axis=0), atol=1e-5)

    ep = "/" + episode_entity(3, 0, success)
    assert ep.endswith("_success" if success else "_failure")
    assert ents[ep]["values"]["task_id"] == [3] and ents[ep]["values"]["length"] == [T]
    (strip,) = ents[f"{ep}/path"]["strips"]
    assert strip.shape == (T + 1, 3)
    np.testing.assert_allclose(strip[:, :2], states[:, :2], atol=1e-5)
    agent = ents[f"{ep}/agent"]
    assert agent["steps"] == list(range(T + 1)) and agent["positions"].shape == (T + 1, 3)
    np.testing.assert_allclose(agent["positions"][:, :2], states[:, :2], atol=1e-5)
    np.testing.assert_allclose(ents[f"{ep}/start"]["positions"][0, :2], states[0, :2], atol=1e-5)
    np.testing.assert_allclose(ents[f"{ep}/goal"]["positions"][0, :2], goal[:2], atol=1e-5)

    sub = ents[f"{ep}/subgoal"]
    K = math.ceil(T / DECODE_EVERY)
    assert sub["steps"] == list(range(0, T, DECODE_EVERY)) and sub["positions"].shape == (K, 3)
    xy = sub["positions"][:, :2]
    x0, x1, y0, y1 = maze["bounds"]
    assert ((xy[:, 0] > x0) & (xy[:, 0] < x1) & (xy[:, 1] > y0) & (xy[:, 1] < y1)).all()
    assert maze["grid"].is_free(xy).all()  # every decoded subgoal in a free cell
    np.testing.assert_allclose(ents[f"{ep}/subgoals"]["positions"], sub["positions"], atol=1e-6)
    rays = ents[f"{ep}/subgoal_ray"]["strips"]
    assert len(rays) == K and all(r.shape == (2, 3) for r in rays)
    np.testing.assert_allclose([r[0, :2] for r in rays], states[::DECODE_EVERY][:K, :2], atol=1e-5)

    # The recording shows exactly what the decoder gives for this run's φ and dataset sample.
    agent_model, cfg = load_agent(run)
    w = load_waypoints(cfg["dataset_path"], 2000, seed=0, obs_dim=2)
    dec = decode_subgoals(agent_model.encoder, states, subgoals, w, DECODE_EVERY)
    np.testing.assert_allclose(dec["xy"], xy, atol=1e-5)
    rec = result["recording"]
    assert rec["decoded_steps"] == K and rec["candidates"] == len(w) and rec["decode_every"] == DECODE_EVERY


@pytest.mark.slow
def test_video_has_a_frame_every_k_steps_and_the_last(recorded):
    import imageio.v2 as imageio

    run, out = recorded
    result = json.loads((run / "eval.json").read_text())
    T = int(result["tasks"][0]["mean_length"])
    n = frames_per_episode(T, VIDEO_EVERY)
    assert count_frames(run / "eval_video.mp4") == n == result["video"]["frames"]
    assert result["video"]["episode_frames"] == [n] and f"video: {n} frames" in out
    reader = imageio.get_reader(str(run / "eval_video.mp4"))
    first = reader.get_data(0)
    reader.close()
    assert first.shape == (200, 200, 3)
    # top-down maze: bright walls and a dark floor, not a blank frame
    assert (first.mean(axis=2) > 180).mean() > 0.1 and (first.mean(axis=2) < 80).mean() > 0.2


def test_decoder_recovers_a_known_waypoint(hiql_run):
    agent, cfg = load_agent(hiql_run)
    w = load_waypoints(cfg["dataset_path"], 300, seed=1, obs_dim=2)
    assert w.shape == (300, 2)
    np.testing.assert_array_equal(w, load_waypoints(cfg["dataset_path"], 300, seed=1))  # seeded: same sample
    states = w[[5, 50, 120, 7]]
    # targets far from every other waypoint: two waypoints a few cm apart may embed alike under a 4-step φ, and which
    # one wins would then be decided by float noise (thread counts), not by the decoder
    gap = np.linalg.norm(w[:, None] - w[None], axis=-1) + np.diag(np.full(len(w), np.inf))
    targets = np.argsort(-gap.min(axis=1), kind="stable")[:3]
    with torch.no_grad():
        z = agent.encoder(torch.as_tensor(states[:3]), torch.as_tensor(w[targets])).numpy()
    dec = decode_subgoals(agent.encoder, states, z, w, every=1)
    assert list(dec["steps"]) == [0, 1, 2] and list(dec["index"]) == list(targets)
    np.testing.assert_allclose(dec["cosine"], 1.0, atol=1e-5)
    np.testing.assert_array_equal(dec["xy"], w[targets])


def test_bad_video_and_missing_decoding_dataset_are_one_line_errors(hiql_run, tiny_pointmaze, tmp_path, capsys):
    capsys.readouterr()
    assert main(["eval", str(hiql_run), "--episodes", "1", "--video", "-1", "--no-progress"]) == 2
    err = capsys.readouterr().err.strip()
    assert "argument --video" in err and "got -1" in err and "\n" not in err

    data = tmp_path / "data" / tiny_pointmaze.name
    data.parent.mkdir()
    shutil.copy(tiny_pointmaze, data)
    shutil.copy(val_path_for(tiny_pointmaze), val_path_for(data))
    run = train_tiny_hiql(data, tmp_path / "runs")
    data.unlink()
    capsys.readouterr()
    assert main(["eval", str(run), "--episodes", "1", "--tasks", "3", "--record", "--no-progress"]) == 2
    err = capsys.readouterr().err.strip()
    assert f"dataset for decoding subgoals not found: {data}" in err and "\n" not in err
    assert not (run / "eval.json").exists() and not (run / "eval.rrd").exists()  # checked before any episode
