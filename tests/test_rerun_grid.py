"""The rerun grid read back from the .rrd: the reference and all 30 neighbours have a cell, the
label boxes (the logged positions seen through the blueprint's camera, at the text sizes rerun
draws) do not overlap, every label colour passes WCAG's 4.5:1 against rerun's label box, and a
neighbour with no label reads "no label" in the rrd and in the png's caption."""

from __future__ import annotations

import numpy as np
import pytest

from probe.data.datasets import SAMPLES_DIR
from viz.rerun_humanoid import (
    GRID_VIEW_ASPECT,
    GRID_VIEW_PX,
    LABEL_BACKGROUND,
    LABEL_CONTRAST,
    LABEL_TEXT_PX,
    REFERENCE_COLOR,
    RERUN_FOV_Y,
    contrast_ratio,
    label_color,
    neighbour_color,
)

TOP = 30
LONGEST = ["backward-walk", "forward-walk"]  # the longest label lines; a window carries at most two (a walk and a turn)


def _groups(steps=101):
    """carl: the reference and 30 neighbours, real windows of the shipped humanoid sample, with
    labels of every length (none, one, the three longest) and truncated windows among them."""
    qpos = np.load(SAMPLES_DIR / "humanoidmaze-medium-navigate-v0.npz", allow_pickle=False)["qpos"]
    humanoids = []
    for r, t in enumerate(np.linspace(300, len(qpos) - steps - 1, TOP + 1).astype(int)):
        q = qpos[t:t + steps].astype(np.float64)
        q[:, :2] -= q[0, :2]
        labels = LONGEST[: r % 3]
        info = (dict(role="reference", labels=["backward-walk"]) if r == 0 else
                dict(role="neighbour", rank=r, similarity=0.7 - r / 100, labels=labels, truncated=r % 7 == 0,
                     states=72, of=101))
        humanoids.append(dict(slot="reference" if r == 0 else f"n{r:02d}", qpos=q,
                              color=REFERENCE_COLOR if r == 0 else neighbour_color(r - 1), info=info))
    return [dict(name="carl", title="carl", humanoids=humanoids)]


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    """The grid's cells and labels and its camera, read back from a real .rrd."""
    import rerun as rr
    from support.recordings import record_batches

    from probe.analysis.neighbours.replay import replay_env
    from viz.rerun_humanoid import write_rrd

    model, dt = replay_env()
    path = tmp_path_factory.mktemp("grid") / "neighbours.rrd"
    write_rrd(path, _groups(), dt, model, summary="# grid")
    cells, labels = {}, {}
    for entity, names, batch in record_batches(path):
        parts = entity.strip("/").split("/")
        if parts[:2] != ["carl", "grid"] or len(parts) < 3:
            continue
        if len(parts) == 3 and "Transform3D:translation" in names:
            cells[parts[2]] = np.asarray(batch.column("Transform3D:translation").to_pylist()[0][0], np.float64)
        if len(parts) == 4 and parts[3] == "label" and "Points3D:labels" in names:
            labels[parts[2]] = dict(text=batch.column("Points3D:labels").to_pylist()[0],
                                    at=np.asarray(batch.column("Points3D:positions").to_pylist()[0], np.float64),
                                    colors=batch.column("Points3D:colors").to_pylist()[0])
    reader = rr.chunk.RrdReader(str(path))
    eye = None
    for store in reader.blueprints():
        for chunk in reader.stream(store=store):
            batch = chunk.to_record_batch()
            if "EyeControls3D:position" in batch.schema.names:
                views = [str(c.entity_path) for c in reader.stream(store=store)
                         if "ViewBlueprint:space_origin" in c.to_record_batch().schema.names
                         and c.to_record_batch().column("ViewBlueprint:space_origin").to_pylist()[-1][0]
                         == "/carl/grid"]
                if views and str(chunk.entity_path).startswith(views[0]):
                    eye = (np.array(batch.column("EyeControls3D:position").to_pylist()[-1][0]),
                           np.array(batch.column("EyeControls3D:look_target").to_pylist()[-1][0]))
    return dict(cells=cells, labels=labels, eye=eye)


def test_every_neighbour_has_a_cell(recording):
    """31 cells (the reference and 30 neighbours), 30 distinct ranks 1..30 read from their labels."""
    cells, labels = recording["cells"], recording["labels"]
    assert len(cells) == TOP + 1 and set(labels) == set(cells)
    ranks = [int(v["text"][0].split()[0][1:]) for k, v in labels.items() if k != "reference"]
    assert sorted(ranks) == list(range(1, TOP + 1))
    assert labels["reference"]["text"][0] == "reference"
    assert len({tuple(c) for c in cells.values()}) == TOP + 1  # each in its own place


def _project(points, position, target, view=GRID_VIEW_PX, fov_y=RERUN_FOV_Y):
    """Pixel (x, y) of world points in a perspective view of ``view`` px looking from ``position`` at
    ``target``, z up, rerun's vertical field of view (y grows downwards)."""
    position, target = np.asarray(position, np.float64), np.asarray(target, np.float64)
    ahead = (target - position) / np.linalg.norm(target - position)
    right = np.cross(ahead, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    up = np.cross(right, ahead)
    q = np.asarray(points, np.float64) - position
    depth = q @ ahead
    f = view[1] / 2 / np.tan(fov_y / 2)  # px per unit of (offset / depth)
    return np.stack([view[0] / 2 + f * (q @ right) / depth, view[1] / 2 - f * (q @ up) / depth], axis=1)


def test_label_boxes_do_not_overlap_and_stay_in_view(recording):
    """Every label line's box (its text's width and height at rerun's label size, centred on its
    logged point, seen through the grid view's camera) overlaps no other box and lies in the view."""
    assert GRID_VIEW_PX[0] / GRID_VIEW_PX[1] == GRID_VIEW_ASPECT
    position, target = recording["eye"]
    boxes = []
    for slot, lab in recording["labels"].items():
        px = _project(lab["at"] + recording["cells"][slot], position, target)
        for (x, y), text in zip(px, lab["text"]):
            half_w = (LABEL_TEXT_PX["char"] * len(text) + LABEL_TEXT_PX["pad"]) / 2
            boxes.append((x - half_w, y - LABEL_TEXT_PX["height"] / 2, x + half_w, y + LABEL_TEXT_PX["height"] / 2,
                          f"{slot}:{text}"))
    b = np.array([bx[:4] for bx in boxes])
    assert (b[:, :2] >= 0).all() and (b[:, 2] <= GRID_VIEW_PX[0]).all() and (b[:, 3] <= GRID_VIEW_PX[1]).all()
    overlap = (b[:, None, 0] < b[None, :, 2]) & (b[None, :, 0] < b[:, None, 2]) \
        & (b[:, None, 1] < b[None, :, 3]) & (b[None, :, 1] < b[:, None, 3])
    np.fill_diagonal(overlap, False)
    pairs = [(boxes[i][4], boxes[j][4]) for i, j in zip(*np.nonzero(np.triu(overlap)))]
    assert not pairs, pairs[:5]


def test_label_colours_pass_the_contrast_rule(recording):
    """Every logged label colour has WCAG contrast >= 4.5 against rerun's label box and keeps its
    humanoid's hue; the rule's ratio is WCAG's (21 for black on white, 1 for a colour on itself)."""
    import colorsys

    assert contrast_ratio((0, 0, 0), (255, 255, 255)) == pytest.approx(21.0)
    assert contrast_ratio((52, 55, 62), (52, 55, 62)) == pytest.approx(1.0)
    assert contrast_ratio(REFERENCE_COLOR, LABEL_BACKGROUND) < LABEL_CONTRAST  # the humanoid's own grey would fail
    for slot, lab in recording["labels"].items():
        rank = 0 if slot == "reference" else int(slot[1:])
        own = REFERENCE_COLOR if rank == 0 else neighbour_color(rank - 1)
        for packed in lab["colors"]:
            rgb = tuple(int(packed) >> s & 0xFF for s in (24, 16, 8))
            assert contrast_ratio(rgb, LABEL_BACKGROUND) >= LABEL_CONTRAST, (slot, rgb)
            assert rgb == label_color(own)
            if max(own) - min(own) > 20:  # a coloured humanoid: its label has the same hue
                h_own = colorsys.rgb_to_hsv(*(c / 255 for c in own))[0]
                h_lab = colorsys.rgb_to_hsv(*(c / 255 for c in rgb))[0]
                assert min(abs(h_own - h_lab), 1 - abs(h_own - h_lab)) < 0.02
    assert label_color((235, 190, 30)) == (235, 190, 30)  # yellow already passes: unchanged


def test_no_label_reads_the_same_in_the_rrd_and_the_png(recording):
    """A neighbour without a behaviour label says "no label" in its grid cell and in its mp4/png caption."""
    from probe.analysis.neighbours.replay import caption

    unlabelled = [v["text"] for k, v in recording["labels"].items() if k in ("n03", "n06")]
    assert unlabelled and all(text[1] == "no label" for text in unlabelled)
    info = dict(role="neighbour", rank=4, dataset_index=12, similarity=0.5, labels=[])
    assert caption("carl", info).splitlines()[1] == "no label"
    assert caption("carl", dict(info, labels=["fall", "stand-up"])).splitlines()[1] == "fall,stand-up"
