#!/usr/bin/env bash
# U1 at its pre-registered budget (studies/u1-umap-seeds/preregistration.md): train the 4 encoders x 3 seeds, then
# probe umap over 3 training x 5 UMAP seeds. Run from the main checkout, in the background:
#   bash studies/u1-umap-seeds/run.sh        (resumable: finished runs are skipped, unfinished ones resume)
# The measurement's metrics.json and figures are copied to studies/u1-umap-seeds/ for committing, and read.py
# writes the reading (reading.txt) by the rule in rule.py.
set -euo pipefail
cd "$(dirname "$0")/../.."
mkdir -p runs/u1
.venv/bin/probe sweep studies/u1-umap-seeds/spec.toml --workers 2 >> runs/u1/sweep.log 2>&1
.venv/bin/probe umap --env pointmaze --out runs/u1 --umap-seeds 5 --run-seeds 0-2 --dest runs/u1/umap-b256 \
    --methods carl,single-action-carl,multi-action-idm,single-action-idm,random --no-progress >> runs/u1/umap.log 2>&1
mkdir -p studies/u1-umap-seeds
cp runs/u1/umap-b256/metrics.json runs/u1/umap-b256/umap.png studies/u1-umap-seeds/
cp runs/u1/umap.log studies/u1-umap-seeds/umap-stdout.txt
.venv/bin/python studies/u1-umap-seeds/read.py > studies/u1-umap-seeds/reading.txt
