"""U3's floor validation (``preregistration.md``, ``rule.py``): the random encoder x 3 seeds and the hand-made
oracles on U2's dataset probe, every criterion C1-C7 computed with probe's own metric functions, read by the
pre-registered margins. No trained method is loaded or scored here.

    .venv/bin/python studies/u3-instrument-floors/floors.py

Writes ``floors.json`` and ``floors.txt`` beside this file.
"""

from __future__ import annotations

import json
import runpy
import time
from pathlib import Path

import numpy as np

from probe.analysis.encoders.inputs import umap_pairs
from probe.analysis.encoders.random_init import RandomEncoder
from probe.analysis.umap import metrics as M
from probe.analysis.umap.models import family_config
from probe.analysis.umap.study import build_probe_sets
from probe.core import io as pio
from probe.data import datasets

HERE = Path(__file__).resolve().parent
R = runpy.run_path(str(HERE / "rule.py"))
U2 = json.loads((HERE.parent / "u2-umap-symmetric" / "metrics.json").read_text())


def oracle_direction(s: np.ndarray, g: np.ndarray) -> np.ndarray:
    d = g[:, :2].astype(np.float64) - s[:, :2].astype(np.float64)
    return d / np.linalg.norm(d, axis=1, keepdims=True)


def oracle_onehot(s: np.ndarray, g: np.ndarray) -> np.ndarray:
    from probe.analysis.umap.probe_sets import direction_of
    d = direction_of(g[:, :2].astype(np.float64) - s[:, :2].astype(np.float64), max_angle_deg=180.0)
    return np.eye(4)[d]


def criteria(emb: np.ndarray, probe, maze) -> dict:
    """C1-C7 (and the reported balanced accuracies) of one embedding."""
    labels, start_xy = probe.labels, probe.start_xy
    cells = maze.cell_id(start_xy)
    folds = M.held_out_cell_folds(cells)
    fold_of = np.empty(len(labels), dtype=np.int64)
    for i, (_train, test) in enumerate(folds):
        fold_of[test] = i
    other_fold = fold_of[:, None] != fold_of[None, :]
    c3, bacc3 = M.disjoint_probe(emb, labels, cells)
    out = {"C1": M.silhouette(emb, labels, "cosine"), "C3": c3, "C3_bacc": bacc3,
           "C5": M.knn_vote_accuracy(emb, labels, R["KNN_K"], other_fold)}
    for cid, cells_away in R["FAR_CELLS"].items():
        out[cid] = M.knn_vote_accuracy(emb, labels, R["KNN_K"], M.far_mask(start_xy, cells_away * maze.unit))
    c2, c4, b4 = [], [], []
    for u in R["UMAP_SEEDS"]:
        xy = M.fit_umap(emb, u)
        c2.append(M.silhouette(xy, labels, "euclidean"))
        loss, bacc = M.disjoint_probe(xy, labels, cells)
        c4.append(loss)
        b4.append(bacc)
    out.update(C2=float(np.mean(c2)), C2_per_umap_seed=c2, C4=float(np.mean(c4)), C4_per_umap_seed=c4,
               C4_bacc=float(np.mean(b4)))
    return out


def n1_provisional() -> dict:
    """C8 from N1's committed n1.json (to validate: not a validation)."""
    block = json.loads((HERE.parent / "n1-neighbours" / "n1.json").read_text())["ablations val-best"]
    base = block["base_rate"]
    ag = block["agreement"]
    rnd = ag["random"]["per_seed"]
    orc = ag["oracle"]["pooled"]["estimate"] if "pooled" in ag["oracle"] else ag["oracle"]["per_seed"][0]
    q_r = [R["headroom"](a, base, 1.0) for a in rnd]
    q_o = R["headroom"](orc, base, 1.0)
    return {"status": "to validate (provisional, from studies/n1-neighbours/n1.json 'ablations val-best')",
            "base_rate": base, "random_per_seed": rnd, "oracle": orc, "random_q": q_r, "oracle_q": q_o,
            "provisional_reading": R["floor_reading"](q_r, q_o)["reading"]}


def main() -> int:
    t0 = time.perf_counter()
    ref = datasets.resolve_dataset("pointmaze", None)
    sha = pio.sha256_file(ref.train_path)
    if ref.name != R["DATASET"] or sha != R["DATASET_SHA256"]:
        raise SystemExit(f"dataset {ref.name} sha256 {sha} is not U2's ({R['DATASET_SHA256']})")
    sets, maze = build_probe_sets(ref, R["K"], R["PER_DIRECTION"], R["PROBE_SEED"], [R["PROBE"]])
    probe = sets[R["PROBE"]]
    pairs = umap_pairs(sets)[R["PROBE"]]
    headers = datasets.npz_headers(ref.train_path)
    obs_dim, action_dim = int(headers["observations"][0][1]), int(headers["actions"][0][1])
    embeddings = {}
    for seed in R["RANDOM_SEEDS"]:
        embeddings[f"random/seed{seed}"] = RandomEncoder(dict(family_config(ref)), obs_dim, action_dim,
                                                         seed).embed_pairs(pairs, "cpu")
    embeddings["oracle/direction"] = oracle_direction(probe.s, probe.g)
    embeddings["oracle/onehot"] = oracle_onehot(probe.s, probe.g)
    values = {}
    for name, emb in embeddings.items():
        values[name] = criteria(np.asarray(emb, dtype=np.float64), probe, maze)
        print(name, {k: round(v, 4) for k, v in values[name].items() if not isinstance(v, list)}, flush=True)

    # check: the random encoder and probe set are U2's (its committed per-seed φ-space metrics)
    u2 = U2["summary"]["dataset"]["random"]
    check = {}
    for cid, key in (("C1", "silhouette_embedding"), ("C3", "disjoint_neg_logloss_embedding"),
                     ("C6", "far_agreement"), ("C2", "silhouette_umap"), ("C4", "disjoint_neg_logloss_umap")):
        for seed in R["RANDOM_SEEDS"]:
            theirs = u2[key]["per_seed"][str(seed)]
            ours = values[f"random/seed{seed}"][cid]
            check[f"{cid}/{key}/seed{seed}"] = {"u2": theirs, "u3": ours, "abs_diff": abs(theirs - ours)}
    check_ok = all(c["abs_diff"] <= 1e-6 for c in check.values())

    readings = {}
    for cid, (name, chance, best) in R["CRITERIA"].items():
        q_r = [R["headroom"](values[f"random/seed{s}"][cid], chance, best) for s in R["RANDOM_SEEDS"]]
        q_o = R["headroom"](values["oracle/" + R["DECIDING_ORACLE"]][cid], chance, best)
        q_oh = R["headroom"](values["oracle/onehot"][cid], chance, best)
        readings[cid] = dict(name=name, chance=chance, best=best,
                             random=[values[f"random/seed{s}"][cid] for s in R["RANDOM_SEEDS"]], random_q=q_r,
                             oracle=values["oracle/" + R["DECIDING_ORACLE"]][cid], oracle_q=q_o,
                             onehot=values["oracle/onehot"][cid], onehot_q=q_oh,
                             **R["floor_reading"](q_r, q_o))
    repl = R["replacement"]({c: r["valid"] for c, r in readings.items()})
    record = {"study": "u3-instrument-floors", "dataset": {"name": ref.name, "path": str(ref.train_path),
              "sha256": sha}, "probe": dict(probe.info, name=R["PROBE"], seed=R["PROBE_SEED"]),
              "margins": {"random_max_q": R["RANDOM_MAX_Q"], "oracle_min_q": R["ORACLE_MIN_Q"]},
              "random_seeds": list(R["RANDOM_SEEDS"]), "umap_seeds": list(R["UMAP_SEEDS"]),
              "values": values, "criteria": readings, "replacement_for_C3": repl,
              "C8": n1_provisional(), "u2_reproduction_check": {"all_within_1e-6": check_ok, "cells": check},
              "wall_s": round(time.perf_counter() - t0, 1)}
    pio.write_json_atomic(HERE / "floors.json", record)

    lines = [f"U3 floors on U2's dataset probe ({probe.info['per_direction']} per direction, k {R['K']}, seed "
             f"{R['PROBE_SEED']}; {ref.name} sha256 {sha[:12]}...): q = (m - chance)/(best - chance); "
             f"random fails at q <= {R['RANDOM_MAX_Q']} on all of seeds {list(R['RANDOM_SEEDS'])}, the direction "
             f"oracle passes at q >= {R['ORACLE_MIN_Q']}"]
    for cid, r in readings.items():
        lines.append(f"{cid} {r['name']}")
        randoms = ", ".join(f"{v:+.3f}" for v in r["random"])
        lines.append(f"   random {randoms} (q {', '.join(f'{q:.3f}' for q in r['random_q'])})"
                     f"; oracle {r['oracle']:+.3f} (q {r['oracle_q']:.3f}); onehot, reported {r['onehot']:+.3f} "
                     f"(q {r['onehot_q']:.3f}) -> {r['reading']}")
    for cid in ("C3", "C4"):
        lines.append(f"   reported: {cid} balanced accuracy random "
                     + ", ".join(f"{values[f'random/seed{s}'][cid + '_bacc']:.3f}" for s in R["RANDOM_SEEDS"])
                     + f"; oracle {values['oracle/direction'][cid + '_bacc']:.3f}")
    c8 = record["C8"]
    lines.append(f"C8 N1 agreement: {c8['status']}: random {c8['random_per_seed']} over base rate {c8['base_rate']} "
                 f"(q {', '.join(f'{q:.3f}' for q in c8['random_q'])}); oracle {c8['oracle']:.3f} (q "
                 f"{c8['oracle_q']:.3f}); would read: {c8['provisional_reading']}")
    valid = [c for c, r in readings.items() if r["valid"]]
    lines.append(f"valid (may decide): {', '.join(valid) or 'none'}; not valid: "
                 f"{', '.join(c for c in readings if c not in valid) or 'none'}")
    lines.append(f"replacement for U2's φ-space disjoint (C3): {repl or 'none valid: no φ-space disjoint verdict'}")
    lines.append(f"U2 reproduction check (random's per-seed metrics against U2's metrics.json): "
                 f"{'all within 1e-6' if check_ok else 'DIFFERENCES, see floors.json'}; "
                 f"max |diff| {max(c['abs_diff'] for c in check.values()):.2e}")
    (HERE / "floors.txt").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
