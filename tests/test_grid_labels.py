"""Neighbour grid layout: one label per line inside its own cell's label band, above the square
its humanoid never leaves; replays centred on their paths; the viser overlay in front of its grid."""

import numpy as np

from probe.data.datasets import SAMPLES_DIR
from viz.rerun_humanoid import (
    BODY_REACH,
    LABEL_LINE,
    cell_bounds,
    cell_label_lines,
    grid_cells,
    grid_columns,
    grid_shift,
    label_band,
    label_offsets,
    neighbour_color,
)
from viz.viser_scene import scene_layout


def _humanoids(n=31, steps=101):
    """n real windows of the shipped sample, centred at their starts, with labels of every kind."""
    qpos = np.load(SAMPLES_DIR / "humanoidmaze-medium-navigate-v0.npz", allow_pickle=False)["qpos"]
    starts = np.linspace(0, len(qpos) - steps - 1, n).astype(int)
    out = []
    for r, t in enumerate(starts):
        q = qpos[t:t + steps].astype(np.float64)
        q[:, :2] -= q[0, :2]
        info = (dict(role="reference", labels=["backward-walk"]) if r == 0 else
                dict(role="neighbour", rank=r, similarity=0.9, labels=["backward-walk", "turn-left"][: r % 3],
                     truncated=r % 5 == 0, states=13, of=101))
        out.append(dict(slot=f"n{r:02d}", qpos=q, color=neighbour_color(r), info=info))
    return out


def test_label_lines_name_rank_similarity_labels_and_truncation():
    assert cell_label_lines(dict(role="neighbour", rank=3, similarity=0.8765, labels=["fall", "stand-up"],
                                 truncated=True, states=6, of=11)) == ["#3 sim 0.88", "fall", "stand-up", "trunc. 6/11"]
    assert cell_label_lines(dict(role="reference", labels=[])) == ["reference", "no label"]


def test_label_lines_sit_in_their_own_cells_band_above_the_square():
    hs = _humanoids()
    cell, centres = grid_cells(hs)
    band = label_band(hs)
    lo, hi = cell_bounds(cell, band)
    for h, _c in zip(hs, centres):
        at = label_offsets(len(cell_label_lines(h["info"])), cell)
        assert (at[:, 1] > cell / 2).all() and (at[:, 1] + LABEL_LINE * cell / 2 <= hi[1] + 1e-9).all()
        assert np.allclose(at[:, 0], 0) and (np.diff(at[:, 1]) < -0.99 * LABEL_LINE * cell).all()  # one line apart
    # rows leave room for the band: no cell's band reaches the square of the cell above it
    rows = np.unique(centres[:, 1])
    assert len(rows) > 1 and np.allclose(np.diff(rows), cell * (1 + band))
    cols = np.unique(centres[:, 0])
    assert np.allclose(np.diff(cols), cell) and len(cols) == grid_columns(len(hs), 1 + band)


def test_replays_are_centred_on_their_paths_and_stay_in_their_squares():
    hs = _humanoids()
    cell, _ = grid_cells(hs)
    for h in hs:
        xy = h["qpos"][:, :2] + grid_shift(h["qpos"])[:2]
        assert np.allclose(xy.min(axis=0), -xy.max(axis=0))  # centred on the path's bounding box
        assert np.abs(xy).max() <= cell / 2 - BODY_REACH + 1e-9


def test_viser_overlays_are_one_row_in_front_of_the_grids():
    """The overlays sit side by side, apart, in one row in front of (-y) every grid, each on a floor
    holding its root paths; the initial camera's framing is checked in test_initial_views.py."""
    from viz.viser_scene import OVERLAY_PAD

    groups = [dict(name="carl", humanoids=_humanoids()), dict(name="random", humanoids=_humanoids(31, 60))]
    lays = scene_layout(groups)
    front = min(float(lay["grid"][:, 1].min()) - lay["cell"] for lay in lays)
    for lay, group in zip(lays, groups):
        lo, hi = lay["floor"]
        assert hi[1] < front
        roots = np.concatenate([h["qpos"][:, :2] for h in group["humanoids"][:4]]) + lay["overlay"][:2]
        assert (roots >= lo + OVERLAY_PAD - 1e-9).all() and (roots <= hi - OVERLAY_PAD + 1e-9).all()
    assert lays[0]["floor"][1][0] < lays[1]["floor"][0][0]
    assert lays[0]["floor"][1][1] == lays[1]["floor"][1][1]  # one row: both back edges on the front line
