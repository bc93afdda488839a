"""Embedding cache, replay files read back (.rrd, .viser, .mp4) and `probe neighbours`/`probe
replay` end to end on a tiny humanoid file (random controls in the real env)."""

from __future__ import annotations

import json

import mujoco
import numpy as np
import pytest
from test_neighbours_data import TINY_K

from probe.cli.main import main
from probe.core import io as pio
from probe.data import datasets
from probe.data.segments import SegmentIndex


@pytest.fixture(scope="module")
def qpos_window(humanoid_file):
    from probe.analysis.neighbours.replay import segment_qpos

    data = datasets.load_dataset(humanoid_file)
    return segment_qpos(data["qpos"], 5, 5 + TINY_K)


def _groups(qpos):
    from viz.rerun_humanoid import REFERENCE_COLOR, neighbour_color

    return [dict(name="carl", title="CARL", humanoids=[
                dict(slot="reference", qpos=qpos, color=REFERENCE_COLOR, info=dict(dataset_index=5, labels=["fall"])),
                dict(slot="n01", qpos=qpos[:-3], color=neighbour_color(0), info=dict(similarity=0.9, labels=[]))]),
            dict(name="random", title="random", humanoids=[
                dict(slot="reference", qpos=qpos, color=REFERENCE_COLOR),
                dict(slot="n01", qpos=qpos[:-6], color=neighbour_color(0), info=dict(similarity=0.1, labels=[]))])]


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
    from probe.analysis.neighbours.replay import replay_env
    from viz.rerun_humanoid import write_rrd

    model, dt = replay_env()
    path = tmp_path / "x.rrd"
    facts = write_rrd(path, _groups(qpos_window), dt, model, summary="# test")
    assert facts["frames"] == TINY_K + 1
    chunks, reader = _chunks(path)
    assert reader.blueprints(), "no blueprint in the recording"
    paths = {str(c.entity_path) for c in chunks}
    for view in ("overlay", "grid"):
        for ent in ("/carl/{v}/reference/capsules", "/carl/{v}/reference/spheres", "/carl/{v}/n01/capsules",
                    "/random/{v}/reference/spheres", "/carl/{v}/reference", "/carl/{v}/floor"):
            assert ent.format(v=view) in paths, (ent, sorted(paths))
    assert {"/summary", "/carl/grid/n01/label", "/carl/grid/n01/cell"} <= paths
    temporal = [c for c in chunks if str(c.entity_path) == "/carl/overlay/reference/capsules" and not c.is_static]
    frames = sorted(f for c in temporal for f in _column(c, "frame"))
    assert frames == list(range(TINY_K + 1))
    short = [c for c in chunks if str(c.entity_path) == "/carl/grid/n01/capsules" and not c.is_static]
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
    static = [c for c in chunks if str(c.entity_path) == "/carl/overlay/reference/capsules" and c.is_static][0]
    np.testing.assert_allclose(_column(static, "Capsules3D:lengths")[0], [2 * c[4] for c in caps], rtol=1e-6)
    sph_chunk = [c for c in chunks if str(c.entity_path) == "/carl/overlay/reference/spheres" and not c.is_static][0]
    centres = np.array(_column(sph_chunk, "Ellipsoids3D:centers")[_column(sph_chunk, "frame").index(f)])
    np.testing.assert_allclose(centres, [s[1] for s in sphs], atol=1e-5)
    info = [c for c in chunks if str(c.entity_path) == "/carl/overlay/reference" and c.is_static][0]
    assert _column(info, "dataset_index")[0] == [5] and _column(info, "labels")[0] == ["fall"]
    # the grid places each humanoid in its cell by a static transform of its entity
    cell = facts["cell_m"]["carl"]
    tr = [c for c in chunks if str(c.entity_path) == "/carl/grid/n01" and "Transform3D:translation" in
          c.to_record_batch().schema.names][0]
    np.testing.assert_allclose(_column(tr, "Transform3D:translation")[0][0], [cell, 0, 0], atol=1e-6)


def test_rrd_blueprint_opens_on_the_overlay_with_the_grid_a_tab_away(tmp_path, qpos_window):
    """Read the blueprint back: a Tabs container whose active tab holds the overlay view of each
    method (origin /<m>/overlay) and whose other tabs are the methods' grid views (/<m>/grid)."""
    from support.recordings import read_blueprint

    from probe.analysis.neighbours.replay import replay_env
    from viz.rerun_humanoid import write_rrd

    model, dt = replay_env()
    write_rrd(tmp_path / "x.rrd", _groups(qpos_window), dt, model, summary="# test")
    bp = read_blueprint(tmp_path / "x.rrd")
    tabs = [v for v in bp.values() if v["kind"] == "tabs"]
    assert len(tabs) == 1 and len(tabs[0]["contents"]) == 3
    overlay, *grids = (bp[c] for c in tabs[0]["contents"])
    assert tabs[0]["active_tab"] == tabs[0]["contents"][0]
    assert overlay["kind"] == "horizontal" and "overlay" in overlay["name"]
    assert [bp[v]["origin"] for v in overlay["contents"]] == ["/carl/overlay", "/random/overlay"]
    assert [g["kind"] for g in grids] == ["view", "view"]
    assert [g["name"].split(":")[0] for g in grids] == ["CARL", "random"] and all(": grid" in g["name"] for g in grids)
    assert [g["origin"] for g in grids] == ["/carl/grid", "/random/grid"]
    assert "reference + top 1" in bp[overlay["contents"][0]]["name"]
    assert any(v["kind"] == "view" and v["origin"] == "/summary" for v in bp.values())


def _spread_groups(data, n=7, steps=40):
    """One method with n humanoids from far-apart windows of the tiny file, centred at their starts."""
    from probe.analysis.neighbours.replay import segment_qpos
    from viz.rerun_humanoid import neighbour_color

    starts = np.linspace(0, len(data["qpos"]) - steps - 2, n).astype(int)
    return [dict(name="carl", humanoids=[dict(slot=f"n{i:02d}", qpos=segment_qpos(data["qpos"], int(t), int(t) + steps),
                                              color=neighbour_color(i), info=dict(role="neighbour", rank=i + 1,
                                              dataset_index=int(t), similarity=0.5, labels=[]))
                                         for i, t in enumerate(starts)])]


def test_viser_grid_keeps_every_humanoid_in_its_own_cell(tmp_path, humanoid_file):
    """Read the .viser file back: in the grid, every humanoid's root (torso) stays in its own cell at
    every frame, more than BODY_REACH inside its edges, so no two roots come within 2 x BODY_REACH +
    CELL_GAP of each other and no two bodies overlap; the overlay shares one start."""
    from support.recordings import node_property, read_viser

    from probe.analysis.neighbours.replay import replay_env
    from viz.rerun_humanoid import BODY_REACH, CELL_GAP
    from viz.viser_scene import scene_layout, write_viser

    groups = _spread_groups(datasets.load_dataset(humanoid_file))
    model, dt = replay_env()
    facts = write_viser(tmp_path / "g.viser", None, groups, dt, model)
    cell = facts["cell_m"]["carl"]
    centres = scene_layout(groups)[0]["grid"]
    header = read_viser(tmp_path / "g.viser")
    frames = node_property(header, "/carl/grid/geom00_torso")
    assert len(frames) == facts["frames"] and frames[0].shape == (7, 3)
    roots = np.stack(frames)  # (T, H, 3)
    inside = np.abs(roots[:, :, :2] - centres[None, :, :2]).max(axis=2)
    assert inside.max() <= cell / 2 - BODY_REACH + 1e-4
    gaps = np.linalg.norm(roots[:, :, None, :2] - roots[:, None, :, :2], axis=3)
    gaps[:, np.arange(7), np.arange(7)] = np.inf
    assert gaps.min() >= 2 * BODY_REACH + CELL_GAP - 1e-4
    cd = np.abs(centres[:, None, :2] - centres[None, :, :2]).max(axis=2) + np.eye(7) * 1e9
    assert cd.min() == pytest.approx(cell)  # neighbouring cells are one cell width apart
    overlay = node_property(header, "/carl/overlay/geom00_torso")[0]
    assert overlay.shape == (4, 3) and np.allclose(overlay[:, :2], overlay[0, :2], atol=1e-6)  # shared start


def test_viser_file_decodes_with_its_frames(tmp_path, qpos_window):
    from support.recordings import frame_times, read_viser

    from probe.analysis.neighbours.replay import replay_env
    from viz.viser_scene import write_viser

    model, dt = replay_env()
    facts = write_viser(tmp_path / "x.viser", tmp_path / "x.html", _groups(qpos_window), dt, model)
    assert facts["frames"] == TINY_K + 1
    header = read_viser(tmp_path / "x.viser")
    assert header["durationSeconds"] == pytest.approx((TINY_K + 1) * dt)
    times = frame_times(header)
    assert len(times) == TINY_K  # frame 0 is the scene as built; one pose update per later frame
    np.testing.assert_allclose(np.diff(times), dt, atol=1e-9)
    kinds = {m["type"] for _, m in header["messages"]}
    assert "BatchedMeshesMessage" in kinds
    meshes = [m for _, m in header["messages"] if m["type"] == "BatchedMeshesMessage"]
    assert len(meshes) == 4 * 19 and all(m["name"].startswith(("/carl/overlay/", "/carl/grid/", "/random/overlay/",
                                                                "/random/grid/")) for m in meshes)
    html = (tmp_path / "x.html").read_text()
    assert "__VISER_EMBED_DATA__" in html and html.rstrip().endswith("</html>")


@pytest.mark.slow
def test_mp4_frame_count(tmp_path, qpos_window):
    from support.recordings import count_frames

    from viz.render import write_mp4

    rows = [[dict(qpos=qpos_window, color=(150, 150, 150), caption="ref"),
             dict(qpos=qpos_window[:5], color=(31, 119, 180), caption="n1")]]
    facts = write_mp4(tmp_path / "x.mp4", rows, fps=40, tile=(160, 120), png_frame=3, png_path=tmp_path / "x.png")
    assert facts["frames"] == TINY_K + 1 and facts["size"] == [320, 120]
    assert count_frames(tmp_path / "x.mp4") == TINY_K + 1
    assert (tmp_path / "x.png").stat().st_size > 1000


def test_embedding_cache_is_keyed_by_checkpoint_and_k(tmp_path, humanoid_file, humanoid_runs):
    import shutil

    from probe.analysis import embed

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
    import torch

    from probe.training.runs import load_checkpoint, load_method, save_checkpoint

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


@pytest.mark.slow
def test_neighbours_end_to_end(tmp_path, humanoid_file, humanoid_runs, capsys):
    from support.recordings import count_frames, frame_times, read_viser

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
        assert a["references"] >= 1 and a["min"] <= a["mean"] <= a["max"]
        assert a["agreement"] is None or 0 <= a["agreement"] <= 1
        assert len(a["per_reference"]) == a["references"] == len(a["reference_indices"])
        defined = [v for v in a["per_reference"] if v is not None]
        assert abs(sum(defined) / len(defined) - a["mean"]) < 1e-3
        assert a["references_left_out"] == a["references"] - len(defined)
        assert len(a["precision_at_k"]) == 4 and a["precision_at_k"][-1] == pytest.approx(a["mean"], abs=1e-3)
        # leaked neighbours: the main reference's flagged ones are those of its trajectory
        traj = report["reference"]["trajectory"]
        traj_starts, _ = datasets.dataset_bounds(datasets.load_dataset(humanoid_file))
        for n in res["neighbours"]:
            assert n["excluded"] == (int(np.searchsorted(traj_starts, n["dataset_index"], side="right")) - 1 == traj)
        assert res["excluded_neighbours"] == sum(n["excluded"] for n in res["neighbours"])
        assert a["excluded"]["total"] == report["search"]["excluded_neighbours"][m]["fall"]
        assert a["ci95"][0] is None or a["ci95"][0] <= a["mean"] <= a["ci95"][1]
    assert [c["a"] + "-" + c["b"] for c in report["comparisons"]["fall"]] == ["carl-random"]
    assert "carl − random" in report["summary"] and "dataset: humanoidmaze-medium-navigate-v0" in report["summary"]
    assert report["methods"]["carl"]["run"]["k"] == TINY_K and report["methods"]["carl"]["run"]["step"] == 30
    header = read_viser(out_dir / "neighbours.viser")
    assert len(frame_times(header)) == TINY_K
    assert count_frames(out_dir / "neighbours.mp4") == TINY_K + 1
    chunks, _ = _chunks(out_dir / "neighbours.rrd")
    paths = {str(c.entity_path) for c in chunks}
    assert {"/carl/overlay/reference/capsules", "/carl/overlay/n03/capsules", "/carl/grid/n04/capsules",
            "/random/grid/n01/spheres"} <= paths
    assert "/carl/overlay/n04/capsules" not in paths  # the overlay holds the top three only
    for f in ("neighbours.html", "neighbours.png"):
        assert (out_dir / f).stat().st_size > 1000
    assert set(report["outputs"]) == {"rrd", "viser", "html", "mp4", "png", "precision_at_k"}
    # a second run reuses the cached embeddings; --no-video removes the first run's mp4 and png
    assert main(args + ["--no-video"]) == 0
    again = json.loads((out_dir / "neighbours.json").read_text())
    assert again["methods"]["carl"]["run"]["cached"] and again["methods"]["random"]["run"]["cached"]
    assert [n["row"] for n in again["methods"]["carl"]["neighbours"]] == \
        [n["row"] for n in report["methods"]["carl"]["neighbours"]]
    assert set(again["outputs"]) == {"rrd", "viser", "html", "precision_at_k"}
    assert not (out_dir / "neighbours.mp4").exists() and not (out_dir / "neighbours.png").exists()
    assert sorted(p.name for p in out_dir.iterdir()) == ["neighbours.html", "neighbours.json", "neighbours.rrd",
                                                          "neighbours.viser", "precision_at_k.png"]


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


@pytest.mark.slow
def test_replay_writes_one_segment(humanoid_file, tmp_path, capsys):
    from support.recordings import count_frames

    assert main(["replay", "index:3", "--dataset", str(humanoid_file), "--k", "8", "--out", str(tmp_path),
                 "--no-progress"]) == 0
    assert "segment index:3" in capsys.readouterr().out
    out_dir = tmp_path / "humanoidmaze-medium-navigate-v0" / "replay" / "index-3"
    assert count_frames(out_dir / "replay.mp4") == 9
    chunks, _ = _chunks(out_dir / "replay.rrd")
    paths = {str(c.entity_path) for c in chunks}
    assert "/segment/overlay/reference/capsules" in paths and not any("/grid" in p for p in paths)
    assert main(["replay", "fall", "--dataset", str(humanoid_file), "--out", str(tmp_path)]) == 2


def test_random_config_copies_the_runs_architecture():
    """The random baseline's config: the run's architecture, k, stride and temperature over the family defaults;
    nothing else of the run (its seed, lr, method) and the defaults alone when there is no run."""
    from probe.analysis.embed import random_config

    family = {"k": 100, "stride": 4, "temperature": 0.1, "rep_dim": 100, "phi_hidden": (512, 512), "lr": 3e-4}
    run = {"k": 16, "rep_dim": 8, "phi_hidden": [32], "layer_norm": False, "lr": 1.0, "seed": 7, "method": "carl"}
    assert random_config(family, run) == {"k": 16, "stride": 4, "temperature": 0.1, "rep_dim": 8, "phi_hidden": [32],
                                          "lr": 3e-4, "layer_norm": False}
    assert random_config(family, None) == family and random_config(family, None) is not family


def test_neighbours_random_baseline_has_the_trained_runs_architecture(tmp_path, humanoid_file):
    """A CARL run with a small φ (rep_dim 8, hidden 32): neighbours' random encoder embeds with the same
    widths (the family default rep_dim is 100), as probe umap's does."""
    from models import build_method
    from probe.analysis.neighbours import search as neighbours
    from probe.config import defaults as config
    from probe.data.segments import window_len
    from probe.training.runs import jsonable_config, save_checkpoint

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
    save_checkpoint(run / "checkpoint.pt", model.state_dict(), {}, np.random.default_rng(0).bit_generator.state, 0, cfg)
    (run / "config.json").write_text(json.dumps(jsonable_config(cfg)))
    ref = datasets.resolve_dataset(None, humanoid_file)
    per_method, _ = neighbours.method_embeddings(["carl", "random"], tmp_path, ref, data, sha, 0)
    assert per_method["carl"][0].shape[1] == per_method["random"][0].shape[1] == 8
    assert per_method["random"][1]["k"] == TINY_K


def test_truncated_windows_are_marked(humanoid_file):
    """A window that runs past its trajectory's end is marked in the facts, the mp4 caption and the
    grid label; a full one is not."""
    from probe.analysis.neighbours.replay import caption, window_qpos
    from probe.analysis.neighbours.search import window_facts
    from viz.rerun_humanoid import grid_label

    data = datasets.load_dataset(humanoid_file)
    index = SegmentIndex(data, TINY_K, 1)
    end = int(index.end_of[0])  # last state of the first trajectory
    late, early = end - 5, 3
    assert window_facts(index, early, TINY_K) == {"states": TINY_K + 1, "of": TINY_K + 1, "truncated": False}
    facts = window_facts(index, late, TINY_K)
    assert facts == {"states": 6, "of": TINY_K + 1, "truncated": True}
    assert len(window_qpos(data, index, late, TINY_K)) == facts["states"]
    info = dict(role="neighbour", rank=2, dataset_index=late, similarity=0.8, labels=["fall"], **facts)
    assert f"truncated: 6 of {TINY_K + 1} states" in caption("carl", info)
    assert f"TRUNCATED 6/{TINY_K + 1}" in grid_label(info) and "\n" not in grid_label(info)
    full = dict(info, **window_facts(index, early, TINY_K))
    assert "truncated" not in caption("carl", full).lower() and "TRUNCATED" not in grid_label(full)


def test_neighbours_json_marks_truncated_windows_and_full_windows_leaves_them_out(humanoid_file, humanoid_runs,
                                                                                   tmp_path):
    """Every neighbour in neighbours.json says whether its window is truncated (t + k past its
    trajectory's end) and how many states it holds; --full-windows matches full windows only
    (written to its own ``dest``)."""
    from probe.analysis.neighbours.find import find_neighbours
    from probe.analysis.neighbours.options import NeighbourOptions

    data = datasets.load_dataset(humanoid_file)
    index = SegmentIndex(data, TINY_K, 1)
    for full in (False, True):
        r = find_neighbours(NeighbourOptions("fall", dataset=humanoid_file, methods=["carl", "random"], top=12,
                                             bin_option=TINY_K, references=2, out=humanoid_runs, video=False,
                                             full_windows_only=full, dest=tmp_path / "full" if full else None))
        assert r["json"] == (tmp_path / "full" / "neighbours.json" if full else
                             humanoid_runs / "humanoidmaze-medium-navigate-v0" / "neighbours" / "fall"
                             / "neighbours.json")
        assert r["json"].exists() and r["report"]["reference"]["k"] == TINY_K
        neigh = r["report"]["methods"]["random"]["neighbours"]
        for n in neigh:
            t = n["dataset_index"]
            assert n["truncated"] == (t + TINY_K > index.end_of[t])
            assert n["states"] == min(t + TINY_K, index.end_of[t]) - t + 1
        count = r["report"]["search"]["truncated_neighbours"]["random"]
        assert count == sum(n["truncated"] for n in neigh)
        assert r["report"]["search"]["full_windows_only"] is full
        if full:
            assert count == 0
        summary = [g for g in r["groups"] if g["name"] == "random"][0]
        assert [h["info"]["truncated"] for h in summary["humanoids"][1:]] == [n["truncated"] for n in neigh]
