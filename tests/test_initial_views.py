"""Each recording opens on a readable view: the viser page's initial camera and the rerun overlays'
cameras frame the overlay's humanoids (read back from the files), the views' names start with the
whole method name, and no metric prints as -0.00."""

from __future__ import annotations

import numpy as np
import pytest

from probe.data.datasets import SAMPLES_DIR

MOST = 1.5  # the framed extent may be at most this many times the humanoids' box
TALL = 0.6  # the viser overlays' humanoids fill at least this share of the view's height (issue 28: "most of it")


def _groups(names=("carl", "single-action-idm"), n=6, steps=101):
    """Per method, n real windows of the shipped humanoid sample (the README flow's data; the tiny
    test file's random controls fall and jump), each centred at its start."""
    from viz.rerun_humanoid import REFERENCE_COLOR, neighbour_color

    qpos = np.load(SAMPLES_DIR / "humanoidmaze-medium-navigate-v0.npz", allow_pickle=False)["qpos"]
    out = []
    for g, name in enumerate(names):
        humanoids = []
        for i, t in enumerate(np.linspace(500 + 40 * g, len(qpos) - steps - 1, n).astype(int)):
            q = qpos[t:t + steps].astype(np.float64)
            q[:, :2] -= q[0, :2]
            humanoids.append(dict(slot="reference" if i == 0 else f"n{i:02d}", qpos=q,
                                  color=REFERENCE_COLOR if i == 0 else neighbour_color(i - 1),
                                  info=dict(role="reference", labels=[]) if i == 0 else
                                  dict(role="neighbour", rank=i, similarity=-0.001, labels=[])))
        out.append(dict(name=name, title=name, humanoids=humanoids))
    return out


def _framing(position, target, lo, hi, points, fov_y: float, aspect: float) -> tuple[float, np.ndarray]:
    """How many times the humanoids' box (projected across the view) the view spans at the target,
    on its tighter side, and where ``points`` (the geoms' centres) fall in the view (x, y in [-1, 1]
    inside)."""
    position, target = np.asarray(position, np.float64), np.asarray(target, np.float64)
    ahead = (target - position) / np.linalg.norm(target - position)
    right = np.cross(ahead, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    up = np.cross(right, ahead)
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
    rel = corners - target
    tan_y = np.tan(fov_y / 2)
    span_y = 2 * np.linalg.norm(target - position) * tan_y
    ratio = min(span_y * aspect / np.ptp(rel @ right), span_y / np.ptp(rel @ up))
    q = np.asarray(points, np.float64).reshape(-1, 3) - position
    depth = q @ ahead
    screen = np.stack([(q @ right) / (depth * tan_y * aspect), (q @ up) / (depth * tan_y)], axis=1)
    return float(ratio), screen


def _height_fraction(position, target, lo, hi, fov_y: float) -> float:
    """The share of the view's height the humanoids' box's height (``hi[2] - lo[2]``, a vertical
    segment through the target) spans in the perspective view from ``position``."""
    position, target = np.asarray(position, np.float64), np.asarray(target, np.float64)
    ahead = (target - position) / np.linalg.norm(target - position)
    right = np.cross(ahead, [0.0, 0.0, 1.0])
    up = np.cross(right / np.linalg.norm(right), ahead)
    ends = target + np.array([[0.0, 0.0, -1.0], [0.0, 0.0, 1.0]]) * (hi[2] - lo[2]) / 2 - position
    y = (ends @ up) / ((ends @ ahead) * np.tan(fov_y / 2))
    return float(y[1] - y[0]) / 2


def _camera(header: dict) -> tuple[np.ndarray, np.ndarray]:
    msgs = {m["type"]: m for _, m in header["messages"] if m.get("initial")}
    return (np.array(msgs["SetCameraPositionMessage"]["position"]), np.array(msgs["SetCameraLookAtMessage"]["look_at"]),
            float(msgs["SetCameraFovMessage"]["fov"]))


def test_viser_page_opens_on_the_overlays_framed_tight(tmp_path):
    """The .viser file's initial camera looks at the centre of the box every overlay's humanoids
    stay in over the replay (read back: every geom at every frame), from in front, nearly level;
    the whole box is in a 1400 x 900 view, which spans at most 1.5 x the box on its tighter side;
    the humanoids' height spans at least TALL of the view's height; each overlay's title is above its
    humanoids, in view; the page carries the hint."""
    from support.recordings import node_property, read_viser

    from probe.analysis.neighbours.replay import replay_env
    from viz.rerun_humanoid import HumanoidKinematics
    from viz.viser_scene import VIEW_HINT, write_viser

    groups = _groups()
    model, dt = replay_env()
    kin = HumanoidKinematics(model)
    write_viser(tmp_path / "x.viser", tmp_path / "x.html", groups, dt, model)
    header = read_viser(tmp_path / "x.viser")
    boxes, points = [], []
    for g in groups:
        pos = np.stack([np.stack(node_property(header, f"/{g['name']}/overlay/geom{j:02d}_{name}"))
                        for j, name in enumerate(kin.names)], axis=2)  # (T, H, G, 3)
        boxes.append(kin.bounds(pos))
        points.append(pos.reshape(-1, 3))
    lo, hi = np.min([b[0] for b in boxes], axis=0), np.max([b[1] for b in boxes], axis=0)
    position, look, fov = _camera(header)
    np.testing.assert_allclose(look, (lo + hi) / 2, atol=1e-4)
    assert position[1] < lo[1] and 0 < position[2] - look[2] < 0.5 * np.linalg.norm(position - look)
    ratio, screen = _framing(position, look, lo, hi, np.concatenate(points), fov, 1400 / 900)
    assert 1.0 <= ratio <= MOST, ratio
    assert np.abs(screen).max() <= 1.0
    assert _height_fraction(position, look, lo, hi, fov) >= TALL, _height_fraction(position, look, lo, hi, fov)
    # the two overlays are side by side, apart, and both in front of every grid
    assert boxes[0][1][0] < boxes[1][0][0]
    grid_y = min(float(np.stack(node_property(header, f"/{g['name']}/grid/geom00_torso"))[:, :, 1].min())
                 for g in groups)
    assert hi[1] < grid_y
    titles = {m["name"]: m for _, m in header["messages"] if m.get("type") == "LabelMessage"}
    for g in groups:
        t = titles[f"/{g['name']}/overlay/title"]
        assert t["props"]["text"].startswith(f"{g['name']}: reference + top 3")
    html = (tmp_path / "x.html").read_text()
    assert VIEW_HINT in html and html.rstrip().endswith("</html>")


def _eyes(path) -> dict[str, dict]:
    """Per view name of an .rrd's blueprint: its origin and, where set, its eye's position and target."""
    import rerun as rr

    reader = rr.chunk.RrdReader(str(path))
    views, eyes = {}, {}
    for store in reader.blueprints():
        for chunk in reader.stream(store=store):
            ent, batch = str(chunk.entity_path), chunk.to_record_batch()
            col = lambda n, b=batch: b.column(n).to_pylist()[-1][0]  # noqa: E731
            if "ViewBlueprint:display_name" in batch.schema.names:
                views[ent] = dict(name=col("ViewBlueprint:display_name"), origin=col("ViewBlueprint:space_origin"))
            if "EyeControls3D:position" in batch.schema.names:
                eyes[ent.rsplit("/", 1)[0]] = (np.array(col("EyeControls3D:position")),
                                               np.array(col("EyeControls3D:look_target")))
    return {v["name"]: dict(v, eye=eyes.get(ent)) for ent, v in views.items()}


def test_rerun_overlay_cameras_frame_the_four_humanoids_side_on(tmp_path):
    """Each overlay view's camera looks at the centre of its four humanoids' box (every geom at
    every frame, from MuJoCo's kinematics), side-on from in front, the box in view and the view at
    most 1.5 x the box; the grids keep their top-down camera; every view's name starts with its
    method's name."""
    from probe.analysis.neighbours.replay import replay_env
    from viz.rerun_humanoid import (
        OVERLAY_VIEW_ASPECT,
        RERUN_FOV_Y,
        HumanoidKinematics,
        grid_cells,
        grid_eye,
        label_band,
        write_rrd,
    )

    groups = _groups()
    model, dt = replay_env()
    kin = HumanoidKinematics(model)
    write_rrd(tmp_path / "x.rrd", groups, dt, model, summary="# test")
    views = _eyes(tmp_path / "x.rrd")
    for g in groups:
        name = g["name"]
        points = np.concatenate([kin.poses(h["qpos"])[0] for h in g["humanoids"][:4]])
        lo, hi = kin.bounds(points)
        over = [v for v in views.values() if v["origin"] == f"/{name}/overlay"]
        assert len(over) == 1 and over[0]["name"].startswith(f"{name}: reference + top 3")
        position, target = over[0]["eye"]
        np.testing.assert_allclose(target, (lo + hi) / 2, atol=1e-4)
        assert position[1] < lo[1] and abs(position[0] - target[0]) < 1e-6  # in front, looking along +y
        ratio, screen = _framing(position, target, lo, hi, points, RERUN_FOV_Y, OVERLAY_VIEW_ASPECT)
        assert 1.0 <= ratio <= MOST, ratio
        assert np.abs(screen).max() <= 1.0
        grid = [v for v in views.values() if v["origin"] == f"/{name}/grid"]
        assert len(grid) == 1 and grid[0]["name"].startswith(f"{name}: grid")
        cell, centres = grid_cells(g["humanoids"])
        want = grid_eye(centres, cell, label_band(g["humanoids"]))
        np.testing.assert_allclose(grid[0]["eye"][0], want["position"], rtol=1e-5)
        np.testing.assert_allclose(grid[0]["eye"][1], want["look_target"], rtol=1e-5, atol=1e-5)


def _umap_panels(methods, probes, value):
    rng = np.random.default_rng(0)
    metrics = dict(kmeans_ari=value, hdbscan_ari=value, silhouette_embedding=0.4, silhouette_umap=0.3,
                   knn_accuracy=1.0, far_agreement=0.9)
    return {(p, m): dict(xy=rng.normal(size=(12, 2)), labels=np.arange(12) % 4, segment=np.arange(12),
                         start_xy=rng.normal(size=(12, 2)), metrics=metrics) for p in probes for m in methods}


def test_umap_views_start_with_the_whole_method_name(tmp_path):
    """Read the .rrd back: every UMAP view's name starts with its full method name, then the probe,
    and holds no metric (they are in the text panel, starred primary, -0.00 printed 0.00); the legend's
    names are beside their swatches, not on them."""
    from support.recordings import read_blueprint, read_umap_recording, record_batches

    from viz.rerun_humanoid import LABEL_BACKGROUND, contrast_ratio
    from viz.rerun_umap import LEGEND_SWATCH, write_umap_recording

    methods = ["single-action-idm", "multi-action-idm", "single-action-carl", "random"]
    probes = ["dataset", "fixed"]
    path = write_umap_recording(tmp_path / "u.rrd", _umap_panels(methods, probes, -0.001), methods, probes,
                                ("N", "E", "S", "W"), ((31, 119, 180), (255, 127, 14), (44, 160, 44), (214, 39, 40)),
                                title="t", caption="c", primary="kmeans_ari")
    bp = read_blueprint(path)
    panels = {v["origin"]: v["name"] for v in bp.values() if v["kind"] == "view" and v["origin"].startswith("umap/")}
    assert len(panels) == len(methods) * len(probes)
    for origin, name in panels.items():
        method = next(m for m in methods if origin.endswith("/" + m.replace("+", "\\+")))
        probe = origin.split("/")[1]
        assert name == f"{method} · {probe}", name
    text = [b.column("TextDocument:text").to_pylist()[0][0] for e, n, b in record_batches(path)
            if e == "/about" and "TextDocument:text" in n][0]
    assert "-0.00" not in text and "| single-action-idm | dataset | 0.00 | 0.00 | 0.40 |" in text
    assert "ARI\\*" in text
    rec = read_umap_recording(path)
    swatches = [p for e, n, b in record_batches(path) if e == "/legend" and "Points2D:positions" in n
                for p in b.column("Points2D:positions").to_pylist()[0]]
    names = [p for e, n, b in record_batches(path) if e == "/legend/names" and "Points2D:positions" in n
             for p in b.column("Points2D:positions").to_pylist()[0]]
    assert list(rec["/legend"]["class_ids"]) == [0, 1, 2, 3] and len(names) == 4
    for (sx, sy), (tx, ty) in zip(swatches, names):
        assert ty == pytest.approx(sy) and tx - sx > 3 * LEGEND_SWATCH  # a letter's half width clear of the swatch
    # the names are readable on rerun's dark label box, each in its direction's hue, and only they carry labels
    batch = {n: b.column(n).to_pylist()[0] for e, names_, b in record_batches(path) if e == "/legend/names"
             for n in names_ if n.startswith("Points2D")}
    rgb = [((c >> 24) & 255, (c >> 16) & 255, (c >> 8) & 255) for c in batch["Points2D:colors"]]
    assert all(contrast_ratio(c, LABEL_BACKGROUND) >= 4.5 for c in rgb)
    assert rgb[3][0] > rgb[3][1] and rgb[0][2] > rgb[0][0]  # W stays red, N blue
    swatch_flags = [b.column("Points2D:show_labels").to_pylist()[0] for e, n, b in record_batches(path)
                    if e == "/legend" and "Points2D:show_labels" in n]
    assert swatch_flags == [[False]] and batch["Points2D:show_labels"] == [True]


@pytest.mark.parametrize("value, text", [(-0.001, "0.00"), (-0.004999, "0.00"), (-0.005001, "-0.01"), (0.0, "0.00"),
                                         (-0.0, "0.00"), (0.456, "0.46")])
def test_negative_zero_prints_as_zero(value, text):
    from viz.figures import fixed, metric_text, panel_title

    assert fixed(value) == text
    assert metric_text("hdbscan_ari", value) == f"HDB ARI {text}"
    assert "-0.00" not in panel_title("carl", "dataset", dict(kmeans_ari=value, hdbscan_ari=value))


def test_umap_footer_names_one_primary_and_what_the_numbers_measure():
    """One seed of each reads "no spread" (not "mean ± sd over 1 ... seeds"); several keep mean ± sd;
    the abbreviations name one primary metric; the line on what the numbers measure is in the figure's
    caption and in the printed legend."""
    from probe.analysis.umap.captions import ABBREVIATIONS, COLUMNS_LEGEND, READING, seeds_note

    assert seeds_note(1, 1) == "1 training seed, 1 UMAP seed: no spread"
    assert seeds_note(3, 5) == "mean ± sd over 3 training seeds x 5 UMAP seeds"
    assert seeds_note(1, 5) == "mean ± sd over 1 training seed x 5 UMAP seeds"
    assert ABBREVIATIONS.count("primary") == 1 and "U1's primary" in ABBREVIATIONS
    assert READING in COLUMNS_LEGEND and "before any UMAP" in READING


def test_screenshot_tool_brings_a_named_view_forward():
    """viz.rerun_shot.select_tab makes the tab holding the named view the active tab of its Tabs container."""
    from viz.rerun_shot import select_tab

    bp = {"/container/t": {"ContainerBlueprint": {"container_kind": "Tabs", "active_tab": "container/o",
                                                  "contents": ["container/o", "view/g"]}},
          "/view/g": {"ViewBlueprint": {"display_name": "carl: grid, all 30 neighbours"}}}
    assert select_tab(bp, "carl: grid") and bp["/container/t"]["ContainerBlueprint"]["active_tab"] == "view/g"
    assert not select_tab(bp, "random: grid")


def test_html_shot_refuses_a_missing_page(tmp_path):
    """viz.html_shot names a missing page in one line, before starting any browser."""
    from probe.core.errors import ProbeError
    from viz.html_shot import html_screenshot

    with pytest.raises(ProbeError, match="no such file"):
        html_screenshot(tmp_path / "nope.html", tmp_path / "x.png")
    assert not (tmp_path / "x.png").exists()


@pytest.mark.slow
def test_html_shot_paints_a_page(tmp_path):
    """A real headless Chromium paints a page (a red square on white) into a PNG of the window's size."""
    from PIL import Image

    from viz.html_shot import chromium_binary, html_screenshot

    if chromium_binary() is None:
        pytest.skip("no chromium on PATH")
    page = tmp_path / "p.html"
    page.write_text('<html><body style="margin:0;background:#fff">'
                    '<div style="width:200px;height:200px;background:#f00"></div></body></html>')
    out = html_screenshot(page, tmp_path / "p.png", wait=1.0, size=(400, 300))
    im = Image.open(out["png"]).convert("RGB")
    assert im.size == (400, 300)
    assert im.getpixel((100, 100)) == (255, 0, 0) and im.getpixel((300, 250)) == (255, 255, 255)
