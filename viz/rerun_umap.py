"""Rerun recording of `probe umap`: one 2-D view per method and probe (rerun-sdk 0.41).

Entities: ``umap/<probe>/<method>`` (Points2D with class ids coloured through the
annotation context at ``/``, plus hover data as AnyValues: segment index, start x/y,
direction) and ``figure`` (the PNG). The blueprint shows a grid of Spatial2DViews,
a row per probe, and the figure.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from viz.rrd_file import atomic_recording, record_batches


def entity_path(probe: str, method: str) -> str:
    """Entity path of one UMAP panel, each part escaped as rerun does (``hiql+carl`` -> ``hiql\\+carl``)."""
    import rerun as rr

    return f"umap/{rr.escape_entity_path_part(probe)}/{rr.escape_entity_path_part(method)}"


def write_umap_recording(path: str | Path, panels: dict, methods: list[str], probes: list[str],
                         directions: tuple[str, ...], colors: tuple[tuple[int, int, int], ...],
                         figure_png: str | Path | None = None, application_id: str = "probe_umap") -> Path:
    """Save an .rrd with a 2-D view per (probe, method) panel; no viewer is started.

    ``panels[(probe, method)]`` holds ``xy`` (n, 2), ``labels`` (n,), ``segment`` (n,)
    dataset index of each start, ``start_xy`` (n, 2) and optionally ``metrics``.
    """
    import rerun as rr
    import rerun.blueprint as rrb

    path = Path(path)
    with atomic_recording(path, application_id) as rec:
        rec.log("/", rr.AnnotationContext([rr.AnnotationInfo(id=i, label=d, color=colors[i]) for i, d in enumerate(directions)]),
                static=True)
        grid_rows = []
        for probe in probes:
            views = []
            for method in methods:
                panel = panels.get((probe, method))
                if panel is None:
                    continue
                xy = np.asarray(panel["xy"], dtype=np.float32)
                labels = np.asarray(panel["labels"], dtype=np.uint16)
                start = np.asarray(panel["start_xy"], dtype=np.float64)
                ent = entity_path(probe, method)
                extras = dict(segment=np.asarray(panel["segment"], dtype=np.int64), start_x=start[:, 0], start_y=start[:, 1],
                              direction=[directions[i] for i in labels])
                metrics = {f"metric_{k}": float(v) for k, v in (panel.get("metrics") or {}).items() if v is not None}
                span = float(np.ptp(xy, axis=0).max()) if len(xy) else 1.0
                rec.log(ent, rr.Points2D(xy, class_ids=labels, radii=0.004 * span), rr.AnyValues(**extras), static=True)
                if metrics:
                    rec.log(f"{ent}/metrics", rr.AnyValues(**{k: [v] for k, v in metrics.items()}), static=True)
                views.append(rrb.Spatial2DView(origin=ent, name=f"{method} · {probe}"))
            if views:
                grid_rows.append(rrb.Horizontal(*views))
        contents = [rrb.Vertical(*grid_rows)] if grid_rows else []
        if figure_png is not None and Path(figure_png).exists():
            rec.log("figure", rr.EncodedImage(path=str(figure_png)), static=True)
            contents.append(rrb.Spatial2DView(origin="figure", name="umap.png"))
        rec.send_blueprint(rrb.Blueprint(rrb.Tabs(*contents) if len(contents) > 1 else contents[0], collapse_panels=True))
    return path


def read_umap_recording(path: str | Path) -> dict[str, dict]:
    """Read an .rrd back: for each entity with points, its point count, class ids and hover columns."""
    out: dict[str, dict] = {}
    for entity, names, batch in record_batches(path):
        entry = out.setdefault(entity, {"columns": set()})
        entry["columns"].update(names)
        if "Points2D:class_ids" in names:
            entry["class_ids"] = np.concatenate([np.asarray(v) for v in batch.column("Points2D:class_ids").to_pylist()])
        if "Points2D:positions" in names:
            entry["n_points"] = sum(len(v) for v in batch.column("Points2D:positions").to_pylist())
        for name in ("segment", "start_x", "start_y", "direction"):
            if name in names:
                entry[name] = [x for v in batch.column(name).to_pylist() for x in v]
        if "EncodedImage:blob" in names:
            entry["image"] = True
    return out
