#!/usr/bin/env bash
# U1's co-trained arm (studies/u1-umap-seeds/preregistration.md, secondary): train hiql+carl and the three hiql+<ablation>
# agents x 3 seeds (studies/u1-umap-cotrained/spec.toml), then probe umap over 3 training x 5 UMAP seeds with each
# agent's phi, hiql+carl as the reference. Run from the main checkout, in the background:
#   bash studies/u1-umap-cotrained/run.sh      (resumable: finished runs are skipped, unfinished ones resume)
# The measurement's metrics.json, figure and stdout are copied to studies/u1-umap-cotrained/ for committing.
set -euo pipefail
cd "$(dirname "$0")/../.."
mkdir -p runs/u1
.venv/bin/probe sweep studies/u1-umap-cotrained/spec.toml --workers 2 >> runs/u1/sweep-cotrained.log 2>&1
.venv/bin/probe umap --env pointmaze --out runs/u1 --umap-seeds 5 --run-seeds 0-2 --dest runs/u1/umap-cotrained \
    --reference hiql+carl \
    --methods hiql+carl,hiql+single-action-carl,hiql+multi-action-idm,hiql+single-action-idm,random \
    --no-progress > runs/u1/umap-cotrained.log 2>&1
mkdir -p studies/u1-umap-cotrained
cp runs/u1/umap-cotrained/metrics.json runs/u1/umap-cotrained/umap.png studies/u1-umap-cotrained/
cp runs/u1/umap-cotrained.log studies/u1-umap-cotrained/umap-stdout.txt
.venv/bin/python studies/u1-umap-seeds/read.py studies/u1-umap-cotrained/metrics.json hiql+carl \
    > studies/u1-umap-cotrained/reading.txt
