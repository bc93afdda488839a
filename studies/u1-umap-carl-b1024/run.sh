#!/usr/bin/env bash
# U1's batch-1024 arm (studies/u1-umap-seeds/preregistration.md, secondary): CARL at batch 1024 (studies/u1-umap-carl-b1024/spec.toml),
# then U1's four b256 methods again on this machine's dataset (studies/u1-umap-seeds/spec.toml: the committed U1 numbers
# came from another machine, whose pointmaze file differs), CARL first, then probe umap over 3 training x 5 UMAP
# seeds with carl-b1024 as the reference. Run from the main checkout, in the background:
#   bash studies/u1-umap-carl-b1024/run.sh      (resumable: finished runs are skipped, unfinished ones resume)
# PARTIAL=1 stops after CARL's b256 runs and measures carl-b1024, carl and random only (batch 1024 against 256,
# no verdict: the rule needs the ablations). The measurement's metrics.json, figure and stdout are copied to
# studies/u1-umap-carl-b1024/ (partial: studies/u1-umap-carl-b1024/partial/) for committing.
set -euo pipefail
cd "$(dirname "$0")/../.."
mkdir -p runs/u1
.venv/bin/probe sweep studies/u1-umap-carl-b1024/spec.toml --workers 2 >> runs/u1/sweep-b1024.log 2>&1
.venv/bin/probe sweep studies/u1-umap-seeds/spec.toml --arms carl --workers 2 >> runs/u1/sweep-b256.log 2>&1
if [ -n "${PARTIAL:-}" ]; then
    METHODS=carl-b1024,carl,random DEST=runs/u1/umap-b1024-partial KEEP=studies/u1-umap-carl-b1024/partial
else
    .venv/bin/probe sweep studies/u1-umap-seeds/spec.toml --workers 2 >> runs/u1/sweep-b256.log 2>&1
    METHODS=carl-b1024,carl,single-action-carl,multi-action-idm,single-action-idm,random
    DEST=runs/u1/umap-b1024 KEEP=studies/u1-umap-carl-b1024
fi
.venv/bin/probe umap --env pointmaze --out runs/u1 --umap-seeds 5 --run-seeds 0-2 --dest "$DEST" \
    --reference carl-b1024 --methods "$METHODS" --no-progress > "$DEST.log" 2>&1
mkdir -p "$KEEP"
cp "$DEST/metrics.json" "$DEST/umap.png" "$KEEP/"
cp "$DEST.log" "$KEEP/umap-stdout.txt"
.venv/bin/python studies/u1-umap-seeds/read.py "$KEEP/metrics.json" carl-b1024 > "$KEEP/reading.txt"
