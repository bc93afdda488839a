"""``probe neighbours``: nearest-neighbour segments of a reference behaviour, per method, as
centred humanoid replays (rerun, viser, mp4) and label agreement (paper Q4; DESIGN §6)."""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

from probe import datasets
from probe.commands._common import add_data_options, add_run_options, parse_list, print_table
from probe.errors import ProbeError
from probe import io as pio

NAME = "neighbours"
HELP = "nearest neighbours of a reference segment (backward-walk, stand-up, ... or index:T): replays + label agreement"
VIDEO_NEIGHBOURS = 3  # neighbours beside the reference in the mp4 (the paper's figure shows three)


def configure(p) -> None:
    """Options of neighbours."""
    from probe.labels import LABELS

    add_data_options(p, default_env="humanoidmaze")
    p.add_argument("--reference", required=True, metavar="NAME|index:T",
                   help=f"a behaviour ({', '.join(LABELS)}): the segment that fits it best; or index:T, the "
                        "segment starting at dataset index T")
    p.add_argument("--methods", default="carl,random",
                   help="comma-separated methods: trained runs under --out (carl, single-action-carl, ...) and random")
    p.add_argument("--top", type=int, default=30, help="neighbours kept across bins")
    p.add_argument("--bin", default="500", metavar="N|auto",
                   help="segments per bin (the paper's 500); auto: the largest bin (<= 500, >= k) leaving "
                        "10 x top bins")
    p.add_argument("--references", type=int, default=20, metavar="N",
                   help="also average label agreement over the N best-fitting references of the label "
                        "(at most one per bin)")
    p.add_argument("--seed", type=int, default=0, help="seed of the trained runs to use, and of the random encoder")
    p.add_argument("--no-video", action="store_true", help="skip the mp4 render")
    add_run_options(p)


# --- shared with `probe replay` -----------------------------------------------------------

def load_humanoid_dataset(args) -> tuple[datasets.DatasetRef, dict, str]:
    """Resolve and load the dataset of ``--env``/``--dataset``; check it has humanoid qpos."""
    ref = datasets.resolve_dataset(args.env, args.dataset)
    data = datasets.load_dataset(ref.train_path)
    if "qpos" not in data or data["qpos"].shape[1] != 28:
        shape = None if "qpos" not in data else data["qpos"].shape
        raise ProbeError(f"{ref.train_path}: replays need humanoid qpos (T, 28), got {shape}")
    return ref, data, pio.sha256_file(ref.train_path)


def parse_reference(text: str) -> tuple[str, int | None]:
    """``index:T`` -> ("index", T); a behaviour name -> (name, None)."""
    from probe.labels import LABELS

    if text.startswith("index:"):
        try:
            t = int(text.split(":", 1)[1])
        except ValueError:
            raise ProbeError(f"--reference index:T needs an integer T, got {text!r}") from None
        return "index", t
    if text not in LABELS:
        raise ProbeError(f"unknown reference {text!r}: use one of {', '.join(LABELS)} or index:T")
    return text, None


def row_of_index(index, t: int) -> int:
    """Row of the segment that starts at dataset index t (ProbeError when none does)."""
    n = len(index.end_of)
    if not 0 <= t < n:
        raise ProbeError(f"index:{t} is outside the dataset (0..{n - 1})")
    row = int(np.searchsorted(index.starts, t))
    if row >= len(index.starts) or index.starts[row] != t:
        raise ProbeError(f"index:{t} is the last state of its trajectory: no segment starts there")
    return row


def where(data: dict, index, t: int) -> dict:
    """Where dataset index t lies: trajectory number, step in it, start (x, y)."""
    starts, _ = datasets.dataset_bounds(data)
    traj = int(np.searchsorted(starts, t, side="right") - 1)
    xy = data["qpos"][t, :2]
    return {"dataset_index": int(t), "trajectory": traj, "step_in_trajectory": int(t - starts[traj]),
            "start_xy": [round(float(xy[0]), 3), round(float(xy[1]), 3)]}


def window_qpos(data: dict, index, t: int, k: int) -> np.ndarray:
    """Centred qpos of the k-step segment at t (states t .. min(t + k, trajectory end))."""
    from probe.neighbours import segment_qpos

    return segment_qpos(data["qpos"], int(t), int(min(t + k, index.end_of[t])))


def write_replays(out_dir: Path, stem: str, groups: list[dict], video_rows: list[list[dict]] | None,
                  env_name: str, summary: str | None, timings: dict) -> dict:
    """Write ``<stem>.rrd``, ``.viser``, ``.html`` and (unless ``video_rows`` is None) ``.mp4``
    plus a PNG of its middle frame; fills ``timings`` (seconds per output)."""
    from viz import render, rerun_humanoid, viser_scene

    dt = rerun_humanoid.env_dt(env_name)
    written = {}
    t0 = time.perf_counter()
    written["rrd"] = rerun_humanoid.write_rrd(out_dir / f"{stem}.rrd", groups, dt, summary=summary, env_name=env_name)
    timings["rrd_s"] = round(time.perf_counter() - t0, 2)
    t0 = time.perf_counter()
    written["viser"] = viser_scene.write_viser(out_dir / f"{stem}.viser", out_dir / f"{stem}.html", groups, dt,
                                               env_name=env_name)
    written["html"] = {"path": str(out_dir / f"{stem}.html")}
    timings["viser_s"] = round(time.perf_counter() - t0, 2)
    if video_rows is not None:
        t0 = time.perf_counter()
        T = max(len(c["qpos"]) for row in video_rows for c in row)
        written["mp4"] = render.write_mp4(out_dir / f"{stem}.mp4", video_rows, fps=1.0 / dt, png_frame=T // 2,
                                          png_path=out_dir / f"{stem}.png")
        written["png"] = {"path": str(out_dir / f"{stem}.png"), "frame": T // 2}
        timings["mp4_s"] = round(time.perf_counter() - t0, 2)
    return written


# --- the command ---------------------------------------------------------------------------

def _method_embeddings(methods, out: Path, ref, data, sha, family_cfg, seed, progress, device):
    from probe import embed
    from probe.runs import find_runs

    runs = find_runs(out, ref.name)
    result, timings = {}, {}
    trained = [m for m in methods if m != "random"]
    for m in trained:
        dirs = [d for d in runs.get(m, []) if d.name == f"seed{seed}"]
        if not dirs:
            have = ", ".join(f"{k} ({', '.join(d.name for d in v)})" for k, v in runs.items()) or "none"
            raise ProbeError(f"no trained {m!r} run (seed {seed}) for {ref.name} under {out} (runs there: {have}); "
                             f"train one with `probe train-ablations --dataset {ref.train_path} --methods {m} "
                             f"--out {out}`, or pick --methods")
        cfg = json.loads((dirs[0] / "config.json").read_text()) if (dirs[0] / "config.json").exists() else {}
        if cfg.get("dataset_sha256") not in (None, sha):
            raise ProbeError(f"the {m} run in {dirs[0]} was trained on another file than {ref.train_path} "
                             "(sha256 differs); retrain it or pass the file it was trained on with --dataset")
        emb, info, index = embed.run_embeddings(dirs[0], data, sha, progress=progress, device=device)
        result[m] = (emb, info, index)
        timings[f"embed_{m}_s"] = info["seconds"]
    if "random" in methods:
        k = result[trained[0]][1]["k"] if trained else family_cfg["k"]
        emb, info, index = embed.random_embeddings(out / ref.name / "random" / f"seed{seed}", family_cfg, data, k, sha,
                                                   seed=seed, progress=progress, device=device)
        result["random"] = (emb, info, index)
        timings["embed_random_s"] = info["seconds"]
    return {m: result[m] for m in methods}, timings


def run(args) -> int:
    """Embed, label, search, write replays and agreement; print the agreement table."""
    from models import METHODS
    from probe import config, labels as labelling, neighbours as nb
    from probe.segments import SegmentIndex
    from viz import rerun_humanoid

    t_start = time.perf_counter()
    timings: dict = {}
    methods = parse_list(args.methods, "method")
    unknown = [m for m in methods if m not in METHODS]
    if unknown:
        raise ProbeError(f"unknown method {unknown[0]!r}: choose from {', '.join(METHODS)}")
    if len(set(methods)) != len(methods):
        raise ProbeError(f"--methods lists a method twice: {args.methods}")
    if args.top < 1:
        raise ProbeError(f"--top must be at least 1, got {args.top}")
    if args.references < 1:
        raise ProbeError(f"--references must be at least 1, got {args.references}")
    kind, t_ref = parse_reference(args.reference)
    out = Path(args.out)
    progress = not args.no_progress

    t0 = time.perf_counter()
    ref, data, sha = load_humanoid_dataset(args)
    family = datasets.env_family(ref.name)
    family_cfg = config.config_for(family if family in config.FAMILIES else "humanoidmaze")
    timings["load_s"] = round(time.perf_counter() - t0, 2)
    print(f"dataset {ref.name} ({ref.source}): {len(data['observations'])} steps from {ref.train_path}")

    per_method, emb_t = _method_embeddings(methods, out, ref, data, sha, family_cfg, args.seed, progress, args.device)
    timings.update(emb_t)
    ks = {m: v[1]["k"] for m, v in per_method.items()}
    k = ks[methods[0]]
    if len(set(ks.values())) > 1:
        print(f"warning: methods use different k ({ks}); labels and bins use k = {k} (of {methods[0]}), "
              "each replay its method's own k")
    index = next(v[2] for v in per_method.values() if v[1]["k"] == k)
    n_seg = len(index)

    t0 = time.perf_counter()
    seg = labelling.label_segments(data, index)
    timings["labels_s"] = round(time.perf_counter() - t0, 2)
    if kind == "index":
        ref_row = row_of_index(index, t_ref)
        target_labels = seg.names_at(ref_row)
        ref_name = f"index-{t_ref}"
    else:
        ref_row = labelling.best_of_label(seg, kind)
        target_labels = [kind]
        ref_name = kind
    t_ref = int(index.starts[ref_row])
    loc = where(data, index, t_ref)
    print(f"reference {args.reference}: segment at dataset index {t_ref} (trajectory {loc['trajectory']}, "
          f"step {loc['step_in_trajectory']}, start (x, y) = {tuple(loc['start_xy'])}), k = {k}")
    print(f"  labels: {', '.join(seg.names_at(ref_row)) or 'none'}; scores: {seg.scores_at(ref_row)}")

    if args.bin == "auto":
        bin_size = nb.auto_bin(n_seg, args.top, k)
    else:
        try:
            bin_size = int(args.bin)
        except ValueError:
            raise ProbeError(f"--bin must be an integer or auto, got {args.bin!r}") from None
        if bin_size < 1:
            raise ProbeError(f"--bin must be at least 1, got {bin_size}")
    bins = nb.n_bins(n_seg, bin_size)
    warnings = []
    if bins < nb.MIN_BINS_PER_TOP * args.top:
        warnings.append(f"only {bins} bins of {bin_size} segments for a top {args.top} (fewer than "
                        f"{nb.MIN_BINS_PER_TOP} x top): the top {args.top} takes a large share of all bins, so label "
                        "agreement drifts towards the base rate by construction; "
                        + ("bins are never shorter than k: more data is the remedy" if args.bin == "auto"
                           else "try --bin auto or more data"))
    if bin_size < k:
        warnings.append(f"bin size {bin_size} is shorter than k = {k}: neighbouring bins hold overlapping segments")
    if bins - 1 < args.top:
        warnings.append(f"only {bins - 1} bins besides the reference's: fewer than {args.top} neighbours")
    for w in warnings:
        print(f"warning: {w}")
    print(f"bins: {bins} of {bin_size} segments ({n_seg} segments)")

    t0 = time.perf_counter()
    base = seg.base_rates()
    results, table = {}, []
    for m, (emb, info, _) in per_method.items():
        unit = nb.normalise(emb)
        sims = nb.cosine_to(unit, ref_row)
        rows, vals = nb.bin_search(sims, ref_row, bin_size, args.top)
        over = nb.overlaps(seg.starts, seg.goals, ref_row, rows)
        neigh = [dict(rank=r + 1, row=int(row), dataset_index=int(index.starts[row]), similarity=round(float(v), 5),
                      labels=seg.names_at(int(row)), overlaps_reference=bool(o),
                      start_xy=[round(float(x), 3) for x in data["qpos"][index.starts[row], :2]])
                 for r, (row, v, o) in enumerate(zip(rows, vals, over))]
        agree = {}
        for lab in target_labels:
            j = seg.column(lab)
            refs = nb.pick_references(seg.scores[:, j], seg.labels[:, j], args.references, bin_size)
            scores = [nb.agreement(seg.labels, nb.bin_search(nb.cosine_to(unit, int(r)), int(r), bin_size, args.top)[0], j)
                      for r in refs]
            agree[lab] = dict(agreement=nb.agreement(seg.labels, rows, j), base_rate=base[lab],
                              references=len(refs), mean=float(np.mean(scores)), std=float(np.std(scores)),
                              min=float(np.min(scores)), max=float(np.max(scores)),
                              reference_indices=[int(index.starts[r]) for r in refs],
                              per_reference=[round(float(x), 4) for x in scores])
            table.append({"method": m, "label": lab, "agreement": agree[lab]["agreement"],
                          "references": len(refs), "mean_agreement": agree[lab]["mean"], "std": agree[lab]["std"],
                          "base_rate": base[lab]})
        results[m] = dict(run=info, neighbours=neigh, label_agreement=agree,
                          overlapping_neighbours=int(over.sum()))
    timings["search_s"] = round(time.perf_counter() - t0, 2)

    env_name = rerun_humanoid.humanoid_env_for(ref.name)
    groups, video_rows = [], []
    for m, res in results.items():
        km = per_method[m][1]["k"]
        ref_q = window_qpos(data, index, t_ref, km)
        humans = [dict(slot="reference", qpos=ref_q, color=rerun_humanoid.REFERENCE_COLOR,
                       info=dict(role="reference", dataset_index=t_ref, labels=seg.names_at(ref_row),
                                 start_xy=loc["start_xy"]))]
        for n in res["neighbours"]:
            humans.append(dict(slot=f"n{n['rank']:02d}", qpos=window_qpos(data, index, n["dataset_index"], km),
                               color=rerun_humanoid.neighbour_color(n["rank"] - 1),
                               info=dict(role="neighbour", rank=n["rank"], dataset_index=n["dataset_index"],
                                         similarity=n["similarity"], labels=n["labels"], start_xy=n["start_xy"])))
        groups.append(dict(name=m, title=m, humanoids=humans))
        video_rows.append([dict(qpos=h["qpos"], color=h["color"],
                                caption=(f"{m} reference {t_ref}" if i == 0 else
                                         f"#{i} idx {h['info']['dataset_index']} sim {h['info']['similarity']:.3f}")
                                + ("\n" + ",".join(h["info"]["labels"]) if h["info"]["labels"] else ""))
                           for i, h in enumerate(humans[:1 + VIDEO_NEIGHBOURS])])
    summary = _summary_markdown(args.reference, t_ref, loc, seg.names_at(ref_row), bin_size, results, base)
    out_dir = out / ref.name / "neighbours" / ref_name
    written = write_replays(out_dir, "neighbours", groups, None if args.no_video else video_rows, env_name, summary,
                            timings)

    timings["total_s"] = round(time.perf_counter() - t_start, 2)
    report = dict(
        dataset=dict(name=ref.name, path=str(ref.train_path), source=ref.source, sha256=sha,
                     steps=int(len(data["observations"]))),
        reference=dict(spec=args.reference, row=ref_row, k=k, labels=seg.names_at(ref_row),
                       scores=seg.scores_at(ref_row), **loc),
        search=dict(segments=n_seg, bin_size=bin_size, bin_option=args.bin, bins=bins, top=args.top,
                    references=args.references, rule="cosine; best per bin of consecutive segments, the reference's "
                    "bin excluded; top across bins", warnings=warnings),
        labels=dict(names=list(labelling.LABELS), thresholds=labelling.THRESHOLDS, counts=seg.counts(),
                    base_rates=base),
        methods=results, outputs={k2: v["path"] for k2, v in written.items()}, timings_s=timings,
    )
    pio.write_json_atomic(out_dir / "neighbours.json", report)
    print("\nwrote:")
    for v in list(written.values()) + [{"path": str(out_dir / "neighbours.json")}]:
        print(f"  {v['path']}")
    print()
    if table:
        print_table(table, list(table[0].keys()))
    else:
        print(f"the reference carries no label: no agreement to report (labels: {seg.counts()})")
    print("\ntimings (s): " + ", ".join(f"{k2} {v}" for k2, v in timings.items()))
    return 0


def _summary_markdown(spec, t_ref, loc, ref_labels, bin_size, results, base) -> str:
    lines = [f"# neighbours of {spec}",
             f"reference: dataset index {t_ref} (trajectory {loc['trajectory']}, step {loc['step_in_trajectory']}), "
             f"labels: {', '.join(ref_labels) or 'none'}; bins of {bin_size}; every replay centred at its own start.",
             "", "| method | label | agreement | mean over references | base rate |", "|---|---|---|---|---|"]
    for m, res in results.items():
        for lab, a in res["label_agreement"].items():
            lines.append(f"| {m} | {lab} | {a['agreement']:.2f} | {a['mean']:.2f} ± {a['std']:.2f} "
                         f"({a['references']}) | {base[lab]:.2f} |")
    return "\n".join(lines)
