#!/usr/bin/env bash
# U1's batch-1024 arm (studies/u1-umap-seeds.md, secondary): CARL at batch 1024 (studies/u1-umap-carl-b1024.toml),
# then U1's four b256 methods again on this machine's dataset (studies/u1-umap-seeds.toml: the committed U1 numbers
# came from another machine, whose pointmaze file differs), then probe umap over 3 training x 5 UMAP seeds with
# carl-b1024 as the reference. Run from the main checkout, in the background:
#   bash studies/run_u1_b1024.sh      (resumable: finished runs are skipped, unfinished ones resume)
# UMAP_METHODS narrows the measurement to the methods whose runs exist (default: all six).
# The measurement's metrics.json, figure and stdout are copied to studies/u1-umap-carl-b1024/ for committing.
set -euo pipefail
cd "$(dirname "$0")/.."
mkdir -p runs/u1
if [ -z "${SKIP_TRAIN:-}" ]; then
    .venv/bin/probe sweep studies/u1-umap-carl-b1024.toml --workers 2 >> runs/u1/sweep-b1024.log 2>&1
    .venv/bin/probe sweep studies/u1-umap-seeds.toml --workers 2 >> runs/u1/sweep-b256.log 2>&1
fi
METHODS="${UMAP_METHODS:-carl-b1024,carl,single-action-carl,multi-action-idm,single-action-idm,random}"
.venv/bin/probe umap --env pointmaze --out runs/u1 --umap-seeds 5 --run-seeds 0-2 --dest runs/u1/umap-b1024 \
    --reference carl-b1024 --methods "$METHODS" --no-progress > runs/u1/umap-b1024.log 2>&1
mkdir -p studies/u1-umap-carl-b1024
cp runs/u1/umap-b1024/metrics.json runs/u1/umap-b1024/umap.png studies/u1-umap-carl-b1024/
cp runs/u1/umap-b1024.log studies/u1-umap-carl-b1024/umap-stdout.txt
