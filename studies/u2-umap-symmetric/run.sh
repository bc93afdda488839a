#!/usr/bin/env bash
# U2 at its pre-registered budget (studies/u2-umap-symmetric/preregistration.md): train the 4 encoders x 3 seeds
# into runs/u2, then probe umap over 3 training x 5 UMAP seeds. Run from the main checkout, in the background:
#   bash studies/u2-umap-symmetric/run.sh        (resumable: finished runs are skipped, unfinished ones resume)
# The measurement's metrics.json and figure are copied to studies/u2-umap-symmetric/ for committing, with the
# stdout, and read.py writes the reading (reading.txt) by the rule in rule.py.
set -euo pipefail
cd "$(dirname "$0")/../.."
mkdir -p runs/u2
.venv/bin/probe sweep studies/u2-umap-symmetric/spec.toml --workers 2 >> runs/u2/sweep.log 2>&1
.venv/bin/probe umap --env pointmaze --out runs/u2 --umap-seeds 5 --run-seeds 0-2 --dest runs/u2/umap \
    --methods carl,single-action-carl,multi-action-idm,single-action-idm,random --no-progress >> runs/u2/umap.log 2>&1
cp runs/u2/umap/metrics.json runs/u2/umap/umap.png studies/u2-umap-symmetric/
cp runs/u2/umap.log studies/u2-umap-symmetric/umap-stdout.txt
.venv/bin/python studies/u2-umap-symmetric/read.py > studies/u2-umap-symmetric/reading.txt
