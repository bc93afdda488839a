"""Embedding cache, replay files read back (.rrd, .viser, .mp4) and `probe neighbours`/`probe
replay` end to end on a tiny humanoid file (random controls in the real env)."""

from __future__ import annotations

import json

import mujoco
import numpy as np
import pytest

from test_neighbours_data import TINY_K, tiny_humanoid_file, tiny_humanoid_runs

from probe import datasets
from probe.cli import main
from probe.segments import SegmentIndex
from probe import io as pio


@pytest.fixture(scope="module")
def humanoid_file(tmp_path_factory):
    return tiny_humanoid_file(tmp_path_factory)


@pytest.fixture(scope="module")
def humanoid_runs(tmp_path_factory):
    return tiny_humanoid_runs(tmp_path_factory)


@pytest.fixture(scope="module")
def qpos_window(humanoid_file):
    from probe.neighbours import segment_qpos

    data = datasets.load_dataset(humanoid_file)
    return segment_qpos(data["qpos"], 5, 5 + TINY_K)


def _groups(qpos):
    from viz.rerun_humanoid import REFERENCE_COLOR, neighbour_color

    return [dict(name="carl", title="CARL", humanoids=[
                dict(slot="reference", qpos=qpos, color=REFERENCE_COLOR, info=dict(dataset_index=5, labels=["fall"])),
                dict(slot="n01", qpos=qpos[:-3], color=neighbour_color(0), info=dict(similarity=0.9, labels=[]))]),
            dict(name="random", title="random", humanoids=[
                dict(slot="reference", qpos=qpos, color=REFERENCE_COLOR)])]


def _mujoco_geom_poses(qpos_row):
    """Geom poses of the humanoid for one qpos, straight from MuJoCo on the env's model."""
    import gymnasium

    import ogbench.locomaze  # noqa: F401

    env = gymnasium.make("humanoidmaze-medium-v0")
    m = env.unwrapped.model
    d = mujoco.MjData(m)
    d.qpos[:] = qpos_row
    mujoco.mj_kinematics(m, d)
    geoms = np.flatnonzero(m.geom_bodyid > 0)
    out = []
    for g in geoms:
        q = np.zeros(4)
        mujoco.mju_mat2Quat(q, d.geom_xmat[g])
        out.append((int(m.geom_type[g]), d.geom_xpos[g].copy(), q, d.geom_xmat[g].reshape(3, 3)[:, 2].copy(),
                    float(m.geom_size[g, 1])))
    env.close()
    return out


def _chunks(path):
    import rerun as rr

    reader = rr.chunk.RrdReader(str(path))
    return list(reader.stream()), reader


def _column(chunk, name):
    return chunk.to_record_batch().column(name).to_pylist()


def test_rrd_reads_back_with_mujoco_poses(tmp_path, qpos_window):
    from viz.rerun_humanoid import env_dt, write_rrd

    path = tmp_path / "x.rrd"
    facts = write_rrd(path, _groups(qpos_window), env_dt(), summary="# test")
    assert facts["frames"] == TINY_K + 1
    chunks, reader = _chunks(path)
    assert reader.blueprints(), "no blueprint in the recording"
    paths = {str(c.entity_path) for c in chunks}
    for ent in ("/carl/reference/capsules", "/carl/reference/spheres", "/carl/n01/capsules", "/random/reference/spheres",
                "/carl/reference", "/carl/floor", "/summary"):
        assert ent in paths, (ent, sorted(paths))
    temporal = [c for c in chunks if str(c.entity_path) == "/carl/reference/capsules" and not c.is_static]
    frames = sorted(f for c in temporal for f in _column(c, "frame"))
    assert frames == list(range(TINY_K + 1))
    short = [c for c in chunks if str(c.entity_path) == "/carl/n01/capsules" and not c.is_static]
    assert sum(c.num_rows for c in short) == TINY_K + 1 - 3

    f = 7
    want = _mujoco_geom_poses(qpos_window[f])
    caps = [w for w in want if w[0] == mujoco.mjtGeom.mjGEOM_CAPSULE]
    sphs = [w for w in want if w[0] == mujoco.mjtGeom.mjGEOM_SPHERE]
    chunk = temporal[0]
    row = _column(chunk, "frame").index(f)
    tr = np.array(_column(chunk, "Capsules3D:translations")[row])
    qs = np.array(_column(chunk, "Capsules3D:quaternions")[row])
    assert len(tr) == len(caps) == 16
    for (_, pos, q_wxyz, zaxis, half), t_got, q_got in zip(caps, tr, qs):
        np.testing.assert_allclose(t_got, pos - half * zaxis, atol=1e-5)  # rerun capsule origin at one end
        q_xyzw = np.r_[q_wxyz[1:], q_wxyz[:1]]
        assert min(np.abs(q_got - q_xyzw).max(), np.abs(q_got + q_xyzw).max()) < 1e-5
    static = [c for c in chunks if str(c.entity_path) == "/carl/reference/capsules" and c.is_static][0]
    np.testing.assert_allclose(_column(static, "Capsules3D:lengths")[0], [2 * c[4] for c in caps], rtol=1e-6)
    sph_chunk = [c for c in chunks if str(c.entity_path) == "/carl/reference/spheres" and not c.is_static][0]
    centres = np.array(_column(sph_chunk, "Ellipsoids3D:centers")[_column(sph_chunk, "frame").index(f)])
    np.testing.assert_allclose(centres, [s[1] for s in sphs], atol=1e-5)
    info = [c for c in chunks if str(c.entity_path) == "/carl/reference" and c.is_static][0]
    assert _column(info, "dataset_index")[0] == [5] and _column(info, "labels")[0] == ["fall"]


def test_viser_file_decodes_with_its_frames(tmp_path, qpos_window):
    from viz.rerun_humanoid import env_dt
    from viz.viser_scene import frame_times, read_viser, write_viser

    dt = env_dt()
    facts = write_viser(tmp_path / "x.viser", tmp_path / "x.html", _groups(qpos_window), dt)
    assert facts["frames"] == TINY_K + 1
    header = read_viser(tmp_path / "x.viser")
    assert header["durationSeconds"] == pytest.approx((TINY_K + 1) * dt)
    times = frame_times(header)
    assert len(times) == TINY_K  # frame 0 is the scene as built; one pose update per later frame
    np.testing.assert_allclose(np.diff(times), dt, atol=1e-9)
    kinds = {m["type"] for _, m in header["messages"]}
    assert "BatchedMeshesMessage" in kinds
    meshes = [m for _, m in header["messages"] if m["type"] == "BatchedMeshesMessage"]
    assert len(meshes) == 2 * 19 and all(m["name"].startswith(("/carl/", "/random/")) for m in meshes)
    html = (tmp_path / "x.html").read_text()
    assert "__VISER_EMBED_DATA__" in html and html.rstrip().endswith("</html>")


def test_mp4_frame_count(tmp_path, qpos_window):
    from viz.render import count_frames, write_mp4

    rows = [[dict(qpos=qpos_window, color=(150, 150, 150), caption="ref"),
             dict(qpos=qpos_window[:5], color=(31, 119, 180), caption="n1")]]
    facts = write_mp4(tmp_path / "x.mp4", rows, fps=40, tile=(160, 120), png_frame=3, png_path=tmp_path / "x.png")
    assert facts["frames"] == TINY_K + 1 and facts["size"] == [320, 120]
    assert count_frames(tmp_path / "x.mp4") == TINY_K + 1
    assert (tmp_path / "x.png").stat().st_size > 1000


def test_embedding_cache_is_keyed_by_checkpoint_and_k(tmp_path, humanoid_file, humanoid_runs):
    import shutil

    from probe import embed

    data = datasets.load_dataset(humanoid_file)
    sha = pio.sha256_file(humanoid_file)
    run = tmp_path / "run"
    shutil.copytree(humanoid_runs / "humanoidmaze-medium-navigate-v0" / "carl" / "seed0", run)
    for f in ("embeddings.npy", "embeddings.json"):
        (run / f).unlink(missing_ok=True)
    emb, info, index = embed.run_embeddings(run, data, sha, progress=False)
    assert not info["cached"] and emb.shape == (len(index), 100) and index.k == TINY_K
    emb2, info2, _ = embed.run_embeddings(run, data, sha, progress=False)
    assert info2["cached"] and np.array_equal(emb, emb2)
    # the embedding is phi(s_t, s_{t+k}) with the goal cut at trajectory ends
    from probe.runs import load_checkpoint, load_method, save_checkpoint
    import torch

    model, _ = load_method(run)
    rows = np.array([0, len(index) - 1])
    t = index.starts[rows]
    g = np.minimum(t + TINY_K, index.end_of[t])
    obs = torch.as_tensor(data["observations"])
    np.testing.assert_allclose(emb[rows], model.embed(obs[t], obs[g]).numpy(), atol=1e-5)
    # a changed checkpoint invalidates the cache
    ckpt = load_checkpoint(run / "checkpoint.pt")
    ckpt["model"] = {k: v + 0.01 if v.is_floating_point() else v for k, v in ckpt["model"].items()}
    save_checkpoint(run / "checkpoint.pt", ckpt["model"], ckpt["optimizer"], ckpt["rng"], ckpt["step"], ckpt["config"])
    emb3, info3, _ = embed.run_embeddings(run, data, sha, progress=False)
    assert not info3["cached"] and not np.allclose(emb3, emb)
    # k is part of the key
    model, cfg = load_method(run)
    idx8 = SegmentIndex(data, 8, 4)
    key = json.loads((run / "embeddings.json").read_text())
    _, info4 = embed.cached_embed(model, {k: v for k, v in key.items() if k not in ("format", "k", "segments")},
                                  run, data, idx8, progress=False)
    assert not info4["cached"]


def test_neighbours_end_to_end(tmp_path, humanoid_file, humanoid_runs, capsys):
    from viz.render import count_frames
    from viz.viser_scene import frame_times, read_viser

    args = ["neighbours", "--dataset", str(humanoid_file), "--reference", "fall", "--methods", "carl,random",
            "--top", "4", "--bin", "auto", "--references", "3", "--out", str(humanoid_runs), "--no-progress"]
    assert main(args) == 0
    printed = capsys.readouterr().out
    assert "reference fall: segment at dataset index" in printed and "base_rate" in printed
    out_dir = humanoid_runs / "humanoidmaze-medium-navigate-v0" / "neighbours" / "fall"
    report = json.loads((out_dir / "neighbours.json").read_text())
    search = report["search"]
    n_seg = report["search"]["segments"]
    assert search["bin_size"] == max(TINY_K, n_seg // 40) and search["bin_option"] == "auto"
    assert any("bins" in w for w in search["warnings"])  # a tiny file has far fewer than 10 x top bins
    assert report["reference"]["labels"] and "fall" in report["reference"]["labels"]
    for m in ("carl", "random"):
        res = report["methods"][m]
        assert len(res["neighbours"]) == 4
        sims = [n["similarity"] for n in res["neighbours"]]
        assert sims == sorted(sims, reverse=True)
        bins = {n["row"] // search["bin_size"] for n in res["neighbours"]}
        assert len(bins) == 4 and report["reference"]["row"] // search["bin_size"] not in bins
        a = res["label_agreement"]["fall"]
        assert a["base_rate"] == report["labels"]["base_rates"]["fall"] > 0
        assert 0 <= a["agreement"] <= 1 and a["references"] >= 1 and a["min"] <= a["mean"] <= a["max"]
        assert len(a["per_reference"]) == a["references"] == len(a["reference_indices"])
        assert abs(sum(a["per_reference"]) / a["references"] - a["mean"]) < 1e-3
    assert report["methods"]["carl"]["run"]["k"] == TINY_K and report["methods"]["carl"]["run"]["step"] == 30
    header = read_viser(out_dir / "neighbours.viser")
    assert len(frame_times(header)) == TINY_K
    assert count_frames(out_dir / "neighbours.mp4") == TINY_K + 1
    chunks, _ = _chunks(out_dir / "neighbours.rrd")
    paths = {str(c.entity_path) for c in chunks}
    assert {"/carl/reference/capsules", "/carl/n04/capsules", "/random/n01/spheres"} <= paths
    for f in ("neighbours.html", "neighbours.png"):
        assert (out_dir / f).stat().st_size > 1000
    # a second run reuses the cached embeddings
    assert main(args + ["--no-video"]) == 0
    again = json.loads((out_dir / "neighbours.json").read_text())
    assert again["methods"]["carl"]["run"]["cached"] and again["methods"]["random"]["run"]["cached"]
    assert [n["row"] for n in again["methods"]["carl"]["neighbours"]] == \
        [n["row"] for n in report["methods"]["carl"]["neighbours"]]


def test_neighbours_bad_input(humanoid_file, humanoid_runs, tmp_path, capsys):
    base = ["neighbours", "--dataset", str(humanoid_file), "--out", str(humanoid_runs), "--no-progress", "--no-video",
            "--methods", "random", "--top", "3"]
    assert main(base + ["--reference", "stand-up"]) == 2
    err = capsys.readouterr().err
    assert "no segment is labelled 'stand-up'" in err and "fall:" in err and len(err.strip().splitlines()) == 1
    assert main(base + ["--reference", "moonwalk"]) == 2
    assert main(base + ["--reference", "index:119"]) == 2  # the last state of the first trajectory
    assert "last state" in capsys.readouterr().err
    assert main(base + ["--reference", "index:5", "--bin", "many"]) == 2
    assert main(["neighbours", "--dataset", str(humanoid_file), "--out", str(tmp_path), "--reference", "fall",
                 "--no-progress"]) == 2
    assert "no trained 'carl' run" in capsys.readouterr().err


def test_replay_writes_one_segment(humanoid_file, tmp_path, capsys):
    from viz.render import count_frames

    assert main(["replay", "index:3", "--dataset", str(humanoid_file), "--k", "8", "--out", str(tmp_path),
                 "--no-progress"]) == 0
    assert "segment index:3" in capsys.readouterr().out
    out_dir = tmp_path / "humanoidmaze-medium-navigate-v0" / "replay" / "index-3"
    assert count_frames(out_dir / "replay.mp4") == 9
    chunks, _ = _chunks(out_dir / "replay.rrd")
    assert "/segment/reference/capsules" in {str(c.entity_path) for c in chunks}
    assert main(["replay", "fall", "--dataset", str(humanoid_file), "--out", str(tmp_path)]) == 2


def test_random_config_copies_the_runs_architecture():
    """The random baseline's config: the run's architecture, k, stride and τ over the family defaults;
    nothing else of the run (its seed, lr, method) and the defaults alone when there is no run."""
    from probe.embed import random_config

    family = {"k": 100, "stride": 4, "tau": 0.1, "rep_dim": 100, "phi_hidden": (512, 512), "lr": 3e-4}
    run = {"k": 16, "rep_dim": 8, "phi_hidden": [32], "layer_norm": False, "lr": 1.0, "seed": 7, "method": "carl"}
    assert random_config(family, run) == {"k": 16, "stride": 4, "tau": 0.1, "rep_dim": 8, "phi_hidden": [32],
                                          "lr": 3e-4, "layer_norm": False}
    assert random_config(family, None) == family and random_config(family, None) is not family


def test_neighbours_random_baseline_has_the_trained_runs_architecture(tmp_path, humanoid_file):
    """A CARL run with a small φ (rep_dim 8, hidden 32): neighbours' random encoder embeds with the same
    widths (the family default rep_dim is 100), as probe umap's does."""
    from models import build_method
    from probe import config, neighbours
    from probe.runs import jsonable_config, save_checkpoint
    from probe.segments import window_len

    data = datasets.load_dataset(humanoid_file)
    sha = pio.sha256_file(humanoid_file)
    family = config.config_for("humanoidmaze")
    obs_dim, action_dim = data["observations"].shape[1], data["actions"].shape[1]
    cfg = dict(family, method="carl", k=TINY_K, rep_dim=8, phi_hidden=(32,), psi_hidden=(32,), head_hidden=(32,),
               obs_dim=obs_dim, action_dim=action_dim, seed=0, dataset_sha256=sha)
    assert family["rep_dim"] != 8
    run = tmp_path / "humanoidmaze-medium-navigate-v0" / "carl" / "seed0"
    run.mkdir(parents=True)
    model = build_method("carl", obs_dim, action_dim, cfg, window_len=window_len(cfg["k"], cfg["stride"]))
    save_checkpoint(run / "checkpoint.pt", model.state_dict(), {}, {}, 0, cfg)
    (run / "config.json").write_text(json.dumps(jsonable_config(cfg)))
    ref = datasets.resolve_dataset(None, humanoid_file)
    per_method, _ = neighbours.method_embeddings(["carl", "random"], tmp_path, ref, data, sha, family, 0,
                                                 progress=False)
    assert per_method["carl"][0].shape[1] == per_method["random"][0].shape[1] == 8
    assert per_method["random"][1]["k"] == TINY_K
