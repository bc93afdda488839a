"""The frames of a visual dataset's segments in the neighbours viewers, on synthetic frames (each state's frame
one flat colour, so a frame shown at the wrong time is seen): the .rrd read back (static panel geometry once,
one image per frame, its blueprint's frame views) and the mp4's frames extracted by ffmpeg; and the bad inputs of
the visual - state pairing."""

from __future__ import annotations

import numpy as np
import pytest
from support.recordings import read_blueprint, record_batches
from test_visual_neighbours import mp4_frame

from probe.core.errors import ProbeError

T = 6  # states per replay


def _frames(seed: int, n: int = T) -> np.ndarray:
    """uint8 [n, 64, 64, 3]: state i one flat colour of its own."""
    colours = np.random.default_rng(seed).integers(0, 256, (n, 3), dtype=np.uint8)
    return np.broadcast_to(colours[:, None, None, :], (n, 64, 64, 3)).copy()


def _qpos(n: int = T) -> np.ndarray:
    q = np.zeros((n, 28))
    q[:, 0] = np.linspace(0, 0.2, n)
    q[:, 2] = 1.3
    q[:, 3] = 1.0
    return q


def _groups() -> list[dict]:
    from viz.rerun_humanoid import REFERENCE_COLOR, neighbour_color

    hs = [dict(slot="reference", qpos=_qpos(), frames=_frames(0), color=REFERENCE_COLOR,
               info=dict(role="reference", dataset_index=3, labels=["backward-walk"]))]
    hs += [dict(slot=f"n{i:02d}", qpos=_qpos(T - i), frames=_frames(i, T - i), color=neighbour_color(i - 1),
                info=dict(role="neighbour", rank=i, similarity=0.9 - i / 10, dataset_index=10 * i, labels=[]))
           for i in (1, 2, 3, 4, 5)]
    return [dict(name="cnn", title="cnn", humanoids=hs)]


def test_rrd_holds_every_segments_frames(tmp_path):
    from probe.analysis.neighbours.replay import replay_env
    from viz.rerun_humanoid import write_rrd

    model, dt = replay_env()
    groups = _groups()
    facts = write_rrd(tmp_path / "v.rrd", groups, dt, model, summary="# visual")
    assert facts["images"] == [f"/cnn/frames/{h['slot']}/image" for h in groups[0]["humanoids"]]
    static, per_frame = {}, {}
    for entity, names, batch in record_batches(tmp_path / "v.rrd"):
        if "Image:format" in names:
            static[entity] = batch.column("Image:format").to_pylist()[-1][0]
        if "Image:buffer" in names:
            assert "frame" in names and "time" in names  # on the replay's own timelines
            per_frame.setdefault(entity, []).extend(
                zip(batch.column("frame").to_pylist(), [np.asarray(b[0], np.uint8) for b in
                                                         batch.column("Image:buffer").to_pylist()]))
        if entity.endswith(("/border", "/caption")) or entity.count("/") == 3 and "Transform3D:translation" in names:
            assert "frame" not in names  # the panel's geometry: static
    for h in groups[0]["humanoids"]:
        ent = f"/cnn/frames/{h['slot']}/image"
        assert static[ent]["width"] == 64 and static[ent]["height"] == 64
        frames = sorted(per_frame[ent], key=lambda fb: fb[0])
        assert [f for f, _ in frames] == list(range(len(h["frames"])))
        assert np.array_equal(np.stack([b for _, b in frames]).reshape(h["frames"].shape), h["frames"])
    views = {v["name"]: v for v in read_blueprint(tmp_path / "v.rrd").values() if v["kind"] == "view"}
    assert views["cnn: frames s_t .. s_t+k"]["origin"] == "/cnn/frames"
    assert views["cnn: frames, reference + all 5 neighbours"]["origin"] == "/cnn/frames"


def test_panel_first_row_holds_the_overlays_four():
    from viz.rerun_frames import panel_columns, panel_positions

    for n in (2, 4, 6, 31, 101):
        cols = panel_columns(n, (64, 64))
        assert cols >= min(4, n)
        pos = panel_positions(n, (64, 64), cols)
        assert (pos[:min(4, n), 1] == 0).all() and len({tuple(p) for p in pos}) == n


@pytest.mark.slow
def test_mp4_tiles_carry_their_states_frame(tmp_path):
    from viz.render import FRAME_SCALE, TILE, write_mp4

    hs = _groups()[0]["humanoids"][:3]
    rows = [[dict(qpos=h["qpos"], color=h["color"], caption=h["slot"], frames=h["frames"]) for h in hs]]
    facts = write_mp4(tmp_path / "v.mp4", rows, fps=10, tile=TILE)
    side = 64 * FRAME_SCALE
    assert facts["frame_panel"] == [side, side] and facts["size"] == [3 * (TILE[0] + side), TILE[1]]
    for n in range(T):
        img = mp4_frame(tmp_path / "v.mp4", n, tmp_path / f"{n}.png").astype(np.float64)
        for c, h in enumerate(hs):
            x0, y0 = c * (TILE[0] + side) + TILE[0], (TILE[1] - side) // 2
            inner = img[y0 + 8:y0 + side - 8, x0 + 8:x0 + side - 8]  # away from the codec's blur at the edges
            want = h["frames"][min(n, len(h["frames"]) - 1), 0, 0].astype(np.float64)  # held past its window
            assert np.abs(inner.mean(axis=(0, 1)) - want).max() < 12, (n, c)


def test_pairing_refuses_segments_that_do_not_align():
    from probe.analysis.neighbours.pairing import check_aligned, state_env, state_pairs

    base = dict(observations=np.zeros((10, 4)), terminals=np.r_[np.zeros(9, bool), True], qpos=np.zeros((10, 28)))
    check_aligned(base, dict(base), "twin")
    with pytest.raises(ProbeError, match="9 steps"):
        check_aligned(base, {k: v[:9] for k, v in base.items()}, "twin")
    with pytest.raises(ProbeError, match="trajectory ends differ"):
        check_aligned(base, dict(base, terminals=np.r_[np.zeros(4, bool), True, np.zeros(4, bool), True]), "twin")
    with pytest.raises(ProbeError, match="qpos differs"):
        check_aligned(base, dict(base, qpos=np.full((10, 28), 0.01)), "twin")
    assert state_env("visual-humanoidmaze-medium-navigate-v0", None) == "humanoidmaze-medium-navigate-v0"
    with pytest.raises(ProbeError, match="not visual"):
        state_env("humanoidmaze-medium-navigate-v0", None)
    assert state_pairs({"carl": {}, "state-carl": {"state_of": "carl"}, "state-x": {"state_of": "x"}}) == [
        ("carl", "state-carl")]


def test_state_options_refused_in_one_line():
    from probe.analysis.neighbours.options import NeighbourOptions
    from probe.analysis.neighbours.replay import humanoid_env_for
    from probe.cli.commands.neighbours import state_run
    from probe.cli.main import main

    assert state_run("runs/x/carl/seed0") == ("carl", "runs/x/carl/seed0")
    assert state_run("cnn=a=b") == ("cnn", "a=b")
    with pytest.raises(ValueError):
        state_run("=dir")
    with pytest.raises(ProbeError, match="--state-dataset"):
        NeighbourOptions("backward-walk", state_dataset="x.npz")
    assert main(["neighbours", "--reference", "backward-walk", "--state-run", "a", "--state-run", "carl=b"]) == 2
    assert humanoid_env_for("visual-humanoidmaze-medium-navigate-v0") == "humanoidmaze-medium-v0"


def test_replay_of_a_visual_segment_shows_its_frames(tmp_path, capsys):
    """`probe replay index:T` on a visual dataset: the recording holds the segment's own frames beside the body."""
    from test_visual_data import visual_arrays, write

    from probe.cli.main import main

    name = "visual-humanoidmaze-medium-navigate-v0"
    arrays = visual_arrays(40)
    arrays["qpos"] = np.load("probe/data/samples/humanoidmaze-medium-navigate-v0.npz")["qpos"][:40]
    path = write(tmp_path / "data", name, arrays)
    assert main(["replay", "index:3", "--dataset", str(path), "--env", "visual-humanoidmaze", "--k", "8", "--out",
                 str(tmp_path), "--no-video", "--no-progress"]) == 0
    rrd = tmp_path / name / "replay" / "index-3" / "replay.rrd"
    shown = []
    for entity, names, batch in record_batches(rrd):
        if entity.endswith("/image") and "Image:buffer" in names:
            shown += zip(batch.column("frame").to_pylist(),
                         [np.asarray(b[0], np.uint8) for b in batch.column("Image:buffer").to_pylist()])
    shown.sort(key=lambda fb: fb[0])
    assert [f for f, _ in shown] == list(range(9))  # s_3 .. s_11, one image per replayed state
    assert np.array_equal(np.stack([b for _, b in shown]).reshape(9, 64, 64, 3), arrays["observations"][3:12])
