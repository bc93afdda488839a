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

from viz.rrd_file import atomic_recording


def entity_path(probe: str, method: str) -> str:
    """Entity path of one UMAP panel, each part escaped as rerun does (``hiql+carl`` -> ``hiql\\+carl``)."""
    import rerun as rr

    return f"umap/{rr.escape_entity_path_part(probe)}/{rr.escape_entity_path_part(method)}"


def metrics_markdown(panels: dict, methods: list[str], probes: list[str], title: str = "", caption: str = "") -> str:
    """The recording's text panel: title, caption (abbreviations) and a metrics table."""
    from viz.figures import SHORT

    keys = list(SHORT)
    lines = ([f"# {title}"] if title else []) + ([caption, ""] if caption else [])
    lines += ["| probe | method | " + " | ".join(SHORT[k] for k in keys) + " |", "|---|---|" + "---|" * len(keys)]
    for probe in probes:
        for method in methods:
            m = (panels.get((probe, method)) or {}).get("metrics") or {}
            cells = " | ".join("-" if m.get(k) is None else f"{m[k]:.2f}" for k in keys)
            lines.append(f"| {probe} | {method} | {cells} |")
    return "\n".join(lines)


def write_umap_recording(path: str | Path, panels: dict, methods: list[str], probes: list[str],
                         directions: tuple[str, ...], colors: tuple[tuple[int, int, int], ...],
                         figure_png: str | Path | None = None, application_id: str = "probe_umap",
                         title: str = "", caption: str = "", primary: str | None = None) -> Path:
    """Save an .rrd with a 2-D view per (probe, method) panel (named with its metrics), a legend
    and a text panel (``title``, ``caption``, metrics table); no viewer is started.

    ``primary``: the metric each view's name leads with, starred (the caller's study primary), beside
    ``hdbscan_ari``.

    ``panels[(probe, method)]`` holds ``xy`` (n, 2), ``labels`` (n,), ``segment`` (n,)
    dataset index of each start, ``start_xy`` (n, 2) and optionally ``metrics``.
    """
    import rerun as rr
    import rerun.blueprint as rrb

    from viz.figures import metric_text

    path = Path(path)
    with atomic_recording(path, application_id) as rec:
        classes = [rr.AnnotationInfo(id=i, label=d, color=colors[i]) for i, d in enumerate(directions)]
        rec.log("/", rr.AnnotationContext(classes), static=True)
        rec.log("legend", rr.Points2D([[2.0 * i, 0.0] for i in range(len(directions))], radii=0.3,
                                      class_ids=np.arange(len(directions)), labels=list(directions), show_labels=True),
                static=True)
        rec.log("about", rr.TextDocument(metrics_markdown(panels, methods, probes, title, caption),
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
                shown = panel.get("metrics") or {}
                named = "  ".join(metric_text(k, shown[k], primary) for k in dict.fromkeys((primary, "hdbscan_ari"))
                                  if k in shown)
                views.append(rrb.Spatial2DView(origin=ent, name=f"{method} · {probe} · {named}" if named
                                               else f"{method} · {probe}"))
            if views:
                grid_rows.append(rrb.Horizontal(*views))
        # fixed bounds: left to the viewer's auto-fit, the four points zoom in until only one shows
        legend_bounds = rrb.VisualBounds2D(x_range=[-1.0, 2.0 * len(directions)], y_range=[-1.5, 1.5])
        side = rrb.Vertical(rrb.Spatial2DView(origin="legend", name="legend: direction of motion",
                                              visual_bounds=legend_bounds),
                            rrb.TextDocumentView(origin="about", name="metrics and abbreviations"), row_shares=[1, 3])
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
