"""Does the IDM loss's reduction matter when an IDM is trained alone? (issue 26, item 5)

Trains Multi-Action IDM (trained alone, as train-ablations does) twice from one seed on one dataset, once with
``idm_reduction="mean"`` and once with ``"sum"`` (the paper's squared norm, ``window x action_dim`` times larger), and
compares them: the ratio of their training losses step by step (exactly ``window x action_dim`` while the two runs
stay together), the relative difference of their final parameters, and the cosine similarity of their φ on 2,000
dataset segments. Adam divides a constant loss factor out of its update up to its ε, so the two runs should stay
close; co-trained under (1 − λ)L_agent + λL_aux they would not (the factor changes the balance).

    .venv/bin/python bench/idm_reduction.py [--dataset FILE] [--steps 2000] [--out /tmp/idm_reduction]
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
import torch

from probe.analysis.embed import embed_pairs
from probe.config.defaults import config_for
from probe.core import io as pio
from probe.core.runtime import Runtime
from probe.data import datasets
from probe.data.generate import resolve_or_generate
from probe.data.segments import SegmentIndex
from probe.training.loop import train
from probe.training.runs import load_method


def main() -> None:
    """Train both reductions, compare them, print and write the comparison as JSON."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--dataset", default=None)
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--batch-size", type=int, default=256)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default="/tmp/idm_reduction")
    args = ap.parse_args()
    torch.set_num_threads(1)
    ref = resolve_or_generate("pointmaze", args.dataset)
    train_data, val = datasets.load_dataset(ref.train_path), datasets.load_dataset(ref.val_path)
    sha = pio.sha256_file(ref.train_path)
    base = dict(config_for("pointmaze"), steps=args.steps, batch_size=args.batch_size, seed=args.seed,
                dataset=ref.name, dataset_sha256=sha)
    out = Path(args.out)
    rows, walls = {}, {}
    for reduction in ("mean", "sum"):
        t0 = time.perf_counter()
        train([dict(base, idm_reduction=reduction, method="multi-action-idm")], [out / reduction], train_data, val,
              Runtime(progress=False))
        walls[reduction] = round(time.perf_counter() - t0, 1)
        rows[reduction] = [json.loads(line) for line in (out / reduction / "metrics.jsonl").read_text().splitlines()]
    models = {r: load_method(out / r)[0] for r in ("mean", "sum")}
    params = {r: torch.cat([p.detach().flatten() for p in m.parameters()]) for r, m in models.items()}
    rel = float((params["sum"] - params["mean"]).norm() / params["mean"].norm())
    index = SegmentIndex(train_data, base["k"], base["stride"])
    rng = np.random.default_rng(0)
    t = np.sort(rng.choice(index.starts, 2000, replace=False))
    obs = np.asarray(train_data["observations"])
    s, g = obs[t], obs[index.goal_indices(t, base["k"])]
    z = {r: embed_pairs(m, s, g) for r, m in models.items()}
    cos = np.sum(z["mean"] * z["sum"], 1) / (np.linalg.norm(z["mean"], axis=1) * np.linalg.norm(z["sum"], axis=1))
    factor = base["k"] * int(train_data["actions"].shape[1])
    ratios = [b["train_loss"] / a["train_loss"] for a, b in zip(rows["mean"], rows["sum"], strict=True)
              if "train_loss" in a and a["train_loss"]]
    result = {"dataset": ref.name, "dataset_sha256": sha, "steps": args.steps, "batch_size": args.batch_size,
              "seed": args.seed, "factor_window_x_action_dim": factor,
              "train_loss_ratio_sum_over_mean": {"first": ratios[0], "last": ratios[-1], "min": min(ratios),
                                                 "max": max(ratios)} if ratios else None,
              "final_params_relative_difference": rel,
              "phi_cosine_mean_sum": {"mean": float(cos.mean()), "min": float(cos.min())},
              "wall_s": walls, "machine": " ".join(Path("/proc/cpuinfo").read_text().split("model name")[1]
                                                   .split("\n")[0].strip(": \t").split())}
    pio.write_json_atomic(out / "idm_reduction.json", result)
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
