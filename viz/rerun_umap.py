"""Rerun recording of `probe umap`: one 2-D view per method and probe (rerun-sdk 0.41).

Entities: ``umap/<probe>/<method>`` (Points2D with class ids coloured through the
annotation context at ``/``, plus hover data as AnyValues: segment index, start x/y,
direction), ``legend`` (one labelled point per direction, in its class colour), ``about``
(a markdown text: title, abbreviations, the metrics table) and ``figure`` (the PNG). The
blueprint shows a grid of Spatial2DViews, a row per probe, each named with its metrics,
beside the legend and the text; the figure is one tab away.

rerun's 2-D views draw +y downwards (image convention), matplotlib upwards: the points are
logged with y negated (``umap_y`` in the hover data keeps the UMAP's own value), so the
recording is oriented like ``umap.png``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from viz.figures import SHORT, fixed
from viz.rrd_file import atomic_recording


def entity_path(probe: str, method: str) -> str:
    """Entity path of one UMAP panel, each part escaped as rerun does (``hiql+carl`` -> ``hiql\\+carl``)."""
    # rerun (~0.3 s) only when a recording is written: this module is imported on paths that write none
    import rerun as rr

    return f"umap/{rr.escape_entity_path_part(probe)}/{rr.escape_entity_path_part(method)}"


def metrics_markdown(panels: dict, methods: list[str], probes: list[str], title: str = "", caption: str = "",
                     primary: str | None = None) -> str:
    """The recording's text panel: title, caption (abbreviations) and a metrics table, a row per
    panel (the panels' names hold only method and probe), ``primary``'s column starred."""
    keys = list(SHORT)
    lines = ([f"**{title}**", ""] if title else []) + ([caption, ""] if caption else [])  # a heading fills the panel
    lines += ["| method | probe | " + " | ".join(SHORT[k] + ("\\*" if k == primary else "") for k in keys) + " |",
              "|---|---|" + "---|" * len(keys)]
    for probe in probes:
        for method in methods:
            m = (panels.get((probe, method)) or {}).get("metrics") or {}
            cells = " | ".join("-" if m.get(k) is None else fixed(m[k]) for k in keys)
            lines.append(f"| {method} | {probe} | {cells} |")
    return "\n".join(lines)


def panel_name(method: str, probe: str) -> str:
    """A UMAP view's name: the method first and whole, then the probe (a viewer cuts a long name at
    its end; the metrics are in the text panel)."""
    return f"{method} · {probe}"


LEGEND_STEP = 1.0  # between two legend rows, in the legend view's units
LEGEND_SWATCH = 0.3  # a swatch's radius
LEGEND_TEXT_X = 1.4  # where a legend row's name is centred, right of its swatch (rerun centres a label on its point)


def log_legend(rec, directions: tuple[str, ...], colors: tuple[tuple[int, int, int], ...]):
    """Log the legend, a column of class-coloured swatches with each direction's name to its right,
    clear of the swatch, in the class colour lightened to WCAG's 4.5:1 on rerun's dark label box
    (:func:`viz.rerun_humanoid.label_color`); returns the view showing it, bounded to the column
    (rerun's auto-fit would zoom in on one swatch)."""
    # rerun (~0.3 s) only when a recording is written: this module is imported on paths that write none
    import rerun as rr
    import rerun.blueprint as rrb

    # MuJoCo (viz.rerun_humanoid) only for the legend's colours
    from viz.rerun_humanoid import label_color

    n = len(directions)
    rows = LEGEND_STEP * np.arange(n)  # rerun's 2-D views draw +y downwards: the first direction on top, as in the PNG
    # the swatches' class ids carry the annotation's label too, which rerun would draw over the swatch
    rec.log("legend", rr.Points2D(np.stack([np.zeros(n), rows], 1), radii=LEGEND_SWATCH, class_ids=np.arange(n),
                                  show_labels=False), static=True)
    # rerun draws a label in its point's colour on a dark box: a dark colour leaves the name unreadable
    rec.log("legend/names", rr.Points2D(np.stack([np.full(n, LEGEND_TEXT_X), rows], 1), radii=0.01,
                                        colors=[label_color(c) for c in colors[:n]], labels=list(directions),
                                        show_labels=True),
            static=True)
    bounds = rrb.VisualBounds2D(x_range=[-1.0, LEGEND_TEXT_X + 1.0], y_range=[-0.7, LEGEND_STEP * n - 0.3])
    return rrb.Spatial2DView(origin="legend", name="legend: direction of motion", visual_bounds=bounds)


def write_umap_recording(path: str | Path, panels: dict, methods: list[str], probes: list[str],
                         directions: tuple[str, ...], colors: tuple[tuple[int, int, int], ...],
                         figure_png: str | Path | None = None, application_id: str = "probe_umap",
                         title: str = "", caption: str = "", primary: str | None = None) -> Path:
    """Save an .rrd with a 2-D view per (probe, method) panel (named ``method · probe``,
    :func:`panel_name`), a legend and a text panel (``title``, ``caption``, metrics table); no
    viewer is started.

    ``primary``: the metric starred in the table (the caller's study primary).

    ``panels[(probe, method)]`` holds ``xy`` (n, 2), ``labels`` (n,), ``segment`` (n,)
    dataset index of each start, ``start_xy`` (n, 2) and optionally ``metrics``.
    """
    # rerun (~0.3 s) only when a recording is written: this module is imported on paths that write none
    import rerun as rr
    import rerun.blueprint as rrb

    path = Path(path)
    with atomic_recording(path, application_id) as rec:
        classes = [rr.AnnotationInfo(id=i, label=d, color=colors[i]) for i, d in enumerate(directions)]
        rec.log("/", rr.AnnotationContext(classes), static=True)
        legend = log_legend(rec, directions, colors)
        rec.log("about", rr.TextDocument(metrics_markdown(panels, methods, probes, title, caption, primary),
                                         media_type=rr.MediaType.MARKDOWN), static=True)
        grid_rows = []
        for probe in probes:
            views = []
            for method in methods:
                panel = panels.get((probe, method))
                if panel is None:
                    continue
                xy = np.asarray(panel["xy"], dtype=np.float32) * np.array([1.0, -1.0], np.float32)  # y up, as the PNG
                labels = np.asarray(panel["labels"], dtype=np.uint16)
                start = np.asarray(panel["start_xy"], dtype=np.float64)
                ent = entity_path(probe, method)
                extras = dict(segment=np.asarray(panel["segment"], dtype=np.int64), start_x=start[:, 0],
                              start_y=start[:, 1],
                              direction=[directions[i] for i in labels], umap_y=-xy[:, 1])
                metrics = {f"metric_{k}": float(v) for k, v in (panel.get("metrics") or {}).items() if v is not None}
                span = float(np.ptp(xy, axis=0).max()) if len(xy) else 1.0
                rec.log(ent, rr.Points2D(xy, class_ids=labels, radii=0.004 * span), rr.AnyValues(**extras), static=True)
                if metrics:
                    rec.log(f"{ent}/metrics", rr.AnyValues(**{k: [v] for k, v in metrics.items()}), static=True)
                views.append(rrb.Spatial2DView(origin=ent, name=panel_name(method, probe)))
            if views:
                grid_rows.append(rrb.Horizontal(*views))
        side = rrb.Vertical(legend, rrb.TextDocumentView(origin="about", name="metrics and abbreviations"),
                            row_shares=[1, 2])
        contents = [rrb.Horizontal(rrb.Vertical(*grid_rows), side, column_shares=[4, 1], name="UMAP panels")] \
            if grid_rows else []
        if figure_png is not None and Path(figure_png).exists():
            rec.log("figure", rr.EncodedImage(path=str(figure_png)), static=True)
            contents.append(rrb.Spatial2DView(origin="figure", name="umap.png"))
        if not contents:
            contents = [rrb.TextDocumentView(origin="about", name="metrics and abbreviations")]
        root = rrb.Tabs(*contents) if len(contents) > 1 else contents[0]
        rec.send_blueprint(rrb.Blueprint(root, collapse_panels=True))
    return path
